#include "pipeline.h"

#include <spdlog/spdlog.h>

#include "mozard/core/config.h"
#include "mozard/mapdb/add_session.h"
#include "mozard/mapdb/map_store.h"

namespace mozard::demo {

bool LoadConfig(const std::string& path, const std::vector<std::string>& plugins,
                server::LocalizerConfig* config, std::string* error) {
  if (path.empty()) return server::ParseLocalizerConfig("", "<defaults>", plugins, config, error);
  return server::LoadLocalizerConfig(path, plugins, config, error);
}

bool MakeBuilders(const server::LocalizerConfig& config, const SensorRig& rig,
                  std::vector<plugin::PluginHandle>* builders, std::string* error) {
  builders->clear();
  for (const auto& entry : config.plugins) {
    plugin::PluginHandle p = plugin::CreatePlugin(entry.name, config.plugin_dir, error);
    if (!p) return false;
    config::Section empty;
    config::Section& options = entry.options ? *entry.options : empty;
    if (!p->Configure(options, error)) return false;
    if (!p->SetRig(rig, error)) return false;
    builders->push_back(std::move(p));
  }
  return true;
}

bool AddToMap(const std::string& map_path, const session::SessionReader& session,
              const std::vector<session::StampedPose>& poses,
              const std::vector<plugin::PluginHandle>& builders, std::string* error) {
  mapdb::MapStore store;
  if (!store.Open(map_path, mapdb::OpenMode::kReadWrite, error)) return false;
  std::vector<plugin::ModalityPlugin*> raw;
  for (const auto& b : builders) raw.push_back(b.get());
  mapdb::AddSessionSummary summary;
  if (!mapdb::AddSessionToMap(store, session, poses, raw, {}, &summary, error)) return false;
  spdlog::info("demo: map += {}: {}", session.info().name, summary.BriefReport());
  return true;
}

}  // namespace mozard::demo
