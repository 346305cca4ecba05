#pragma once
/// \file Finding plugins: built-in ones (linked statically, registered at start-up) and shared
/// libraries loaded at run time with checks of ABI/API version and build fingerprint.

#include <memory>
#include <string>
#include <vector>

#include "mozard/plugin.h"

namespace mozard::plugin {

/// Registers a statically linked plugin; used by generated code (mozard_link_builtin_plugins).
struct BuiltinRegistration {
  explicit BuiltinRegistration(const PluginDescriptor* (*descriptor)());
};

/// Descriptors of all built-in plugins, in registration order.
std::vector<const PluginDescriptor*> BuiltinPlugins();

/// Checks a descriptor against this build: ABI and API version and fingerprint. On a mismatch
/// writes which part differs ("plugin 'x' was built with eigen=3.3.9, the host with eigen=3.4.0").
bool CheckCompatible(const PluginDescriptor& descriptor, std::string* error);

/// Loads a plugin shared library (RTLD_NOW | RTLD_LOCAL, never unloaded) and checks it.
/// Returns null and fills `error` when the file cannot be loaded, has no entry point or is
/// incompatible.
const PluginDescriptor* LoadSharedPlugin(const std::string& path, std::string* error);

/// A plugin instance that is destroyed by the library that created it.
using PluginHandle = std::unique_ptr<ModalityPlugin, void (*)(ModalityPlugin*)>;

/// Creates a plugin by name: a built-in one, or else `<search_dir>/libmozard_<name>.so` when a
/// search directory is given. Null with a message listing the known plugins when not found.
PluginHandle CreatePlugin(const std::string& name, const std::string& search_dir, std::string* error);

}  // namespace mozard::plugin
