#pragma once
// The poles plugin through its exported descriptor, as the host sees it (destroyed by its library).
#include <string>

#include "mozard/core/config.h"
#include "mozard/plugin.h"

extern "C" const mozard::plugin::PluginDescriptor* mozard_plugin_descriptor_poles();

namespace mozard::poles::testing {

struct PluginPtr {
  const plugin::PluginDescriptor* d = mozard_plugin_descriptor_poles();
  plugin::ModalityPlugin* p = d->create();
  ~PluginPtr() { d->destroy(p); }
  PluginPtr() = default;
  PluginPtr(const PluginPtr&) = delete;
  PluginPtr& operator=(const PluginPtr&) = delete;
  /// Configures from YAML text (the plugin's block); false with the message in `error`.
  bool Configure(const std::string& yaml, std::string* error) {
    config::Section root;
    if (!config::Section::LoadString(yaml.empty() ? "{}" : yaml, "poles.yaml", &root, error)) return false;
    // As the host does: every key of the block must have been read.
    return p->Configure(root, error) && root.Finish(error);
  }
};

}  // namespace mozard::poles::testing
