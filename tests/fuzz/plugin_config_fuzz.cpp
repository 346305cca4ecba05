// The plugins' config blocks: each built-in plugin's Configure, as the host calls it, on the
// block under its name in `plugins:` (config/localizer.yaml) or on the whole text (a plugin's own
// file: config/curbstones.yaml, config/visual_keypoints.yaml).
#include "fuzz_target.h"
#include "mozard/core/config.h"
#include "mozard/plugin_registry.h"

MOZARD_FUZZ_TARGET(plugin_config) {
  using namespace mozard;
  const std::string text = fuzz::Text(data, size);
  for (const plugin::PluginDescriptor* d : plugin::BuiltinPlugins()) {
    config::Section root;
    std::string error;
    if (!config::Section::LoadString(text, "plugin.yaml", &root, &error)) {
      MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "plugin.yaml"));
      return 0;
    }
    plugin::PluginHandle p(d->create(), d->destroy);
    // config/localizer.yaml's layout (plugins: {<name>: block}) or a plugin's own file (the block).
    config::Section block = root.Has("plugins") ? root.Child("plugins").Child(d->name) : root;
    const bool configured = p->Configure(block, &error);
    // The host's test (server::Localizer): Configure, then no unknown key in the block. A refusal
    // Configure does not explain itself is in the section's messages, which name the file.
    std::string unknown;
    const bool finished = block.Finish(&unknown);
    if (!finished) MOZARD_FUZZ_CHECK(fuzz::StartsWith(unknown, "plugin.yaml"));
    MOZARD_FUZZ_CHECK(configured || !error.empty() || !finished);
  }
  return 0;
}
