#pragma once
/// \file The steps the demo and the robustness sweep share: configuration, map builders, adding a
/// session to a map.

#include <string>
#include <vector>

#include "mozard/core/session.h"
#include "mozard/plugin_registry.h"
#include "mozard/rig.h"
#include "mozard/server/localizer.h"

namespace mozard::demo {

/// The localizer config at `path` with `plugins` enabled ("" = built-in defaults).
bool LoadConfig(const std::string& path, const std::vector<std::string>& plugins,
                server::LocalizerConfig* config, std::string* error);

/// The modality plugins that build map layers, configured like the localizer's.
bool MakeBuilders(const server::LocalizerConfig& config, const SensorRig& rig,
                  std::vector<plugin::PluginHandle>* builders, std::string* error);

/// Adds `session` with `poses` to the map at `map_path` through `builders`.
bool AddToMap(const std::string& map_path, const session::SessionReader& session,
              const std::vector<session::StampedPose>& poses,
              const std::vector<plugin::PluginHandle>& builders, std::string* error);

}  // namespace mozard::demo
