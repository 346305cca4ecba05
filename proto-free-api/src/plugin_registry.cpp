#include "mozard/plugin_registry.h"

#include <dlfcn.h>

#include <mutex>
#include <sstream>

namespace mozard::plugin {
namespace {

std::vector<const PluginDescriptor*>& Builtins() {
  static std::vector<const PluginDescriptor*> list;
  return list;
}

std::vector<std::string> SplitFingerprint(const std::string& fp) {
  std::vector<std::string> parts;
  std::stringstream ss(fp);
  std::string part;
  while (std::getline(ss, part, ';')) parts.push_back(part);
  return parts;
}

void NoDelete(ModalityPlugin*) {}

}  // namespace

BuiltinRegistration::BuiltinRegistration(const PluginDescriptor* (*descriptor)()) {
  Builtins().push_back(descriptor());
}

std::vector<const PluginDescriptor*> BuiltinPlugins() { return Builtins(); }

bool CheckCompatible(const PluginDescriptor& d, std::string* error) {
  const std::string name = d.name ? d.name : "?";
  if (d.abi_version != kAbiVersion) {
    if (error)
      *error = "plugin '" + name + "' has ABI version " + std::to_string(d.abi_version) +
               ", the host " + std::to_string(kAbiVersion) + ": rebuild the plugin against this MOZARD";
    return false;
  }
  if (d.api_version != kApiVersion) {
    if (error)
      *error = "plugin '" + name + "' has API version " + std::to_string(d.api_version) +
               ", the host " + std::to_string(kApiVersion) + ": rebuild the plugin against this MOZARD";
    return false;
  }
  const std::string host = MOZARD_BUILD_FINGERPRINT;
  const std::string theirs = d.fingerprint ? d.fingerprint : "";
  if (theirs != host) {
    const auto a = SplitFingerprint(theirs), b = SplitFingerprint(host);
    std::string diff;
    for (size_t i = 0; i < std::max(a.size(), b.size()); ++i) {
      const std::string x = i < a.size() ? a[i] : "(none)", y = i < b.size() ? b[i] : "(none)";
      if (x != y) diff += (diff.empty() ? "" : "; ") + std::string("plugin ") + x + " vs host " + y;
    }
    if (error) *error = "plugin '" + name + "' was built differently from the host: " + diff;
    return false;
  }
  return true;
}

const PluginDescriptor* LoadSharedPlugin(const std::string& path, std::string* error) {
  static std::mutex mutex;
  std::lock_guard<std::mutex> lock(mutex);
  void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) {
    if (error) *error = "cannot load plugin " + path + ": " + dlerror();
    return nullptr;
  }
  using Entry = const PluginDescriptor* (*)();
  auto entry = reinterpret_cast<Entry>(dlsym(handle, "mozard_plugin_descriptor"));
  if (!entry) {
    if (error) *error = path + " is not a MOZARD plugin: no symbol 'mozard_plugin_descriptor'";
    return nullptr;  // never dlclose: see the header
  }
  const PluginDescriptor* d = entry();
  if (!d) {
    if (error) *error = path + ": mozard_plugin_descriptor() returned null";
    return nullptr;
  }
  if (!CheckCompatible(*d, error)) return nullptr;
  return d;
}

PluginHandle CreatePlugin(const std::string& name, const std::string& search_dir, std::string* error) {
  for (const PluginDescriptor* d : Builtins()) {
    if (d->name && name == d->name) {
      if (!CheckCompatible(*d, error)) return PluginHandle(nullptr, &NoDelete);
      return PluginHandle(d->create(), d->destroy);
    }
  }
  if (!search_dir.empty()) {
    const std::string path = search_dir + "/libmozard_" + name + ".so";
    std::string load_error;
    if (const PluginDescriptor* d = LoadSharedPlugin(path, &load_error)) {
      return PluginHandle(d->create(), d->destroy);
    }
    if (error) *error = load_error;
    return PluginHandle(nullptr, &NoDelete);
  }
  if (error) {
    std::string known;
    for (const PluginDescriptor* d : Builtins()) known += std::string(known.empty() ? "" : ", ") + d->name;
    *error = "unknown plugin '" + name + "' (built-in: " + (known.empty() ? "none" : known) + ")";
  }
  return PluginHandle(nullptr, &NoDelete);
}

}  // namespace mozard::plugin
