#pragma once
/// \file Replay: a recorded session through exactly the code the daemon runs (a Localizer fed by
/// its collator), as fast as possible or at recorded speed. Writes the trajectory (TUM) and one
/// JSON line per frame (FRAMES.jsonl, schema in docs/formats.md).
///
///   server::ReplayOptions o;
///   o.session_dir = "out/sim/s2";  o.plugins = {"curbstones", "visual_keypoints"};
///   o.tum_path = "est.tum";  o.frames_path = "frames.jsonl";
///   server::ReplaySummary summary;
///   if (!server::RunReplay(o, map /* plugin::MapAccess, e.g. mapdb::TileCache */, &summary, &error))
///     ...
///   std::puts(summary.BriefReport().c_str());

#include <functional>
#include <string>
#include <vector>

#include "mozard/plugin.h"
#include "mozard/server/localizer.h"

namespace mozard::server {

struct ReplayOptions {
  std::string session_dir;            ///< a session directory (docs/formats.md)
  std::string config_path;            ///< localizer config; "" = defaults (no file)
  std::vector<std::string> plugins;   ///< selects/orders the config's plugins; empty = as listed
  std::string tum_path;               ///< "" = do not write
  std::string frames_path;            ///< "" = do not write
  bool realtime = false;              ///< sleep so that sensor time runs at `speed` x wall time
  double speed = 1.0;                 ///< > 0, with realtime
  bool feed_lidar = true;             ///< read scans when a plugin consumes them
  bool feed_images = true;            ///< decode images of cameras without keypoint files

  bool IsValid(std::string* error) const;
};

struct ReplaySummary {
  LocalizerSummary localizer;
  std::int64_t measurements = 0;  ///< fed to the localizer
  std::int64_t frames = 0;        ///< reports (lines in FRAMES.jsonl)
  std::int64_t poses = 0;         ///< lines in the TUM file
  double wall_s = 0.0;            ///< the whole replay, file reading included
  double processing_s = 0.0;      ///< time inside the Localizer
  double frames_per_s() const { return wall_s > 0 ? static_cast<double>(frames) / wall_s : 0.0; }
  std::string BriefReport() const;
};

/// Called for every frame report while the replay runs (e.g. by the demo to draw it).
using FrameCallback = std::function<void(const FrameReport&)>;

/// Runs a session. False with a message when the session, the config, a plugin or an output
/// file cannot be used (the message names which and where).
bool RunReplay(const ReplayOptions& options, const plugin::MapAccess& map, ReplaySummary* summary,
               std::string* error, const FrameCallback& on_frame = {});

/// The same with a config already loaded (the demo builds it in-process).
bool RunReplay(const ReplayOptions& options, const LocalizerConfig& config,
               const plugin::MapAccess& map, ReplaySummary* summary, std::string* error,
               const FrameCallback& on_frame = {});

/// One FRAMES.jsonl line (no newline) for a report.
std::string FrameToJson(const FrameReport& report);

}  // namespace mozard::server
