// mozard-map: the admin tool of MOZARD map files (docs/mapdb.md).
//
// Exit codes: 0 ok, 1 failed (or `check` found problems), 2 bad arguments, 3 a missing or bad input
// file (session directory, trajectory, map path), 4 not a MOZARD map, 5 a map of a newer schema,
// 6 the map is locked by another writer, 7 the map to create exists already.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "export.h"
#include "map_web.h"
#include "mozard/core/config.h"
#include "mozard/core/console_log.h"
#include "mozard/core/progress.h"
#include "mozard/core/session.h"
#include "mozard/mapdb/add_session.h"
#include "mozard/mapdb/extract.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/occupancy/occupancy_layer.h"
#include "mozard/plugin_registry.h"

namespace mozard::mapdb {
namespace {

constexpr int kOk = 0, kFailed = 1, kUsage = 2, kBadInput = 3, kNotAMap = 4, kNewerSchema = 5,
              kLocked = 6, kExists = 7;

int Fail(int code, const std::string& message) {
  std::fprintf(stderr, "mozard-map: %s\n", message.c_str());
  return code;
}

int ExitCodeOf(OpenStatus s) {
  switch (s) {
    case OpenStatus::kOk:
      return kOk;
    case OpenStatus::kMissingFile:
      return kBadInput;
    case OpenStatus::kNotAMap:
      return kNotAMap;
    case OpenStatus::kNewerSchema:
      return kNewerSchema;
    case OpenStatus::kLocked:
      return kLocked;
    case OpenStatus::kExists:
      return kExists;
    case OpenStatus::kFailed:
      return kFailed;
  }
  return kFailed;
}

/// A failure of an operation on an open store: locked / not a map get their own codes.
int StoreFail(const MapStore& store, const std::string& message) {
  const int code = ExitCodeOf(store.status());
  return Fail(code == kOk ? kFailed : code, message);
}

struct Common {
  std::string map;
  int busy_timeout_ms = 5000;
  bool json = false;
};

int OpenMap(const Common& c, OpenMode mode, MapStore* store) {
  ConnectionOptions conn;
  conn.busy_timeout_ms = c.busy_timeout_ms;
  std::string error;
  if (!store->Open(c.map, mode, &error, conn)) return Fail(ExitCodeOf(store->status()), error);
  return kOk;
}

std::string Join(const std::vector<std::string>& v, const char* sep = ",") {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : sep) + x;
  return s;
}

std::vector<std::string> Split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

/// Session names -> ids; false (exit code in *code) when one is unknown.
bool ResolveSessions(const MapStore& store, const std::vector<std::string>& names,
                     std::vector<SessionId>* ids, int* code) {
  std::string error;
  for (const auto& n : names) {
    SessionRecord r;
    if (!store.FindSession(n, &r, &error)) {
      *code = error.empty() ? Fail(kBadInput, "no session '" + n + "' in " + store.path())
                            : StoreFail(store, error);
      return false;
    }
    ids->push_back(r.id);
  }
  return true;
}

/// The occupancy layer's blobs (plugins/occupancy) of the given sessions (none: all).
bool OccupancyElements(const MapStore& store, std::vector<SessionId> ids, std::vector<GenericElement>* out,
                       std::string* error) {
  if (ids.empty()) {
    std::vector<SessionRecord> sessions;
    if (!store.Sessions(&sessions, error)) return false;
    for (const auto& r : sessions) ids.push_back(r.id);
  }
  for (SessionId id : ids) {
    QueryResult r;
    if (!store.SessionElements(id, {occupancy::kOccupancyLayer}, &r, error)) return false;
    out->insert(out->end(), r.generic.begin(), r.generic.end());
  }
  return true;
}

// ---- commands ---------------------------------------------------------------------------------

struct CreateArgs {
  double tile_size = 100.0, origin_x = 0, origin_y = 0;
  std::vector<double> geo;
  std::string name;
};

int RunCreate(const Common& c, const CreateArgs& a) {
  MapCreateOptions o;
  o.tile_size_m = a.tile_size;
  o.origin_x = a.origin_x;
  o.origin_y = a.origin_y;
  o.name = a.name;
  if (!a.geo.empty()) {
    if (a.geo.size() != 3) return Fail(kUsage, "--geo needs LAT LON ALT");
    o.geo_reference = GeoReference{a.geo[0], a.geo[1], a.geo[2]};
  }
  std::string error;
  if (!o.IsValid(&error)) return Fail(kUsage, error);
  MapStore store;
  ConnectionOptions conn;
  conn.busy_timeout_ms = c.busy_timeout_ms;
  if (!store.Create(c.map, o, &error, conn)) return Fail(ExitCodeOf(store.status()), error);
  std::printf("created %s (tile size %g m, schema version %d)\n", PrintableLocation(c.map).c_str(), o.tile_size_m,
              kSchemaVersion);
  return kOk;
}

int RunSessions(const Common& c) {
  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadOnly, &store)) return code;
  std::vector<SessionRecord> sessions;
  std::string error;
  if (!store.Sessions(&sessions, &error)) return StoreFail(store, error);
  if (c.json) {
    nlohmann::json j = nlohmann::json::array();
    for (const auto& s : sessions) {
      j.push_back({{"id", s.id.value},
                   {"name", s.name},
                   {"date", s.date},
                   {"conditions", s.conditions},
                   {"added", s.added},
                   {"vertices", s.vertex_count},
                   {"elements", s.element_count}});
    }
    std::cout << j.dump(2) << "\n";
    return kOk;
  }
  std::printf("%4s  %-24s %-10s %-20s %9s %9s  %s\n", "id", "name", "date", "added", "vertices",
              "elements", "conditions");
  for (const auto& s : sessions) {
    std::printf("%4lld  %-24s %-10s %-20s %9lld %9lld  %s\n", static_cast<long long>(s.id.value),
                s.name.c_str(), s.date.c_str(), s.added.c_str(),
                static_cast<long long>(s.vertex_count), static_cast<long long>(s.element_count),
                Join(s.conditions).c_str());
  }
  return kOk;
}

/// The default localizer config: $MOZARD_LOCALIZER_CONFIG when set, else config/localizer.yaml of
/// the source tree this was built from. `add-session` without --plugins and --config builds the
/// layers of the plugins it localizes with (its `plugins:` block, with their blocks), so that the
/// first map a user builds is one it can localize in, and a modality added to the default config
/// needs no change here.
std::string DefaultLocalizerConfig() {
  const char* env = std::getenv("MOZARD_LOCALIZER_CONFIG");
  if (env && *env) return env;
  return MOZARD_DEFAULT_LOCALIZER_CONFIG;
}

// Loads the default localizer config; false with what is wrong and what to do instead.
bool LoadDefaultLocalizerConfig(config::Section* root, std::string* error) {
  const std::string path = DefaultLocalizerConfig();
  const std::string instead = "; give --plugins or --config, or point MOZARD_LOCALIZER_CONFIG at a localizer config";
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    *error = "the default localizer config " + path + " (where the default plugin list comes from) is missing" +
             instead;
    return false;
  }
  if (!config::Section::LoadFile(path, root, error)) {
    *error += " (the default localizer config" + instead + ")";
    return false;
  }
  if (!root->Has("plugins") || root->Child("plugins").Keys().empty()) {
    *error = path + ": no plugins: block naming the plugins (the default plugin list of add-session)" + instead;
    return false;
  }
  return true;
}
/// --plugins raw: no plugin; raw curb points (the paper's fallback layer).
constexpr const char* kRawCurbs = "raw";

struct AddArgs {
  std::string session_dir, poses, name, plugins, plugin_dir, config;
  double voxel = 0.10, max_gap = 0.2, spacing = 0.0;
};

int RunAddSession(const Common& c, const AddArgs& a) {
  session::SessionReader reader;
  std::string error;
  if (!reader.Open(a.session_dir, &error)) return Fail(kBadInput, error);
  std::vector<session::StampedPose> poses;
  if (!a.poses.empty()) {
    if (!session::ReadTum(a.poses, &poses, &error)) return Fail(kBadInput, error);
  } else if (reader.has_ground_truth()) {
    poses = reader.ground_truth();
  } else {
    return Fail(
        kBadInput,
        a.session_dir + ": no ground_truth.tum; give the localized poses with --poses FILE.tum");
  }
  if (poses.empty()) return Fail(kBadInput, "the trajectory has no poses");
  AddSessionOptions o;
  o.name = a.name;
  o.voxel_size_m = a.voxel;
  o.max_pose_gap_s = a.max_gap;
  o.min_vertex_spacing_m = a.spacing;
  if (!o.IsValid(&error)) return Fail(kUsage, error);

  // Plugins: created, configured from --config (their block by name) and given the session's rig.
  std::vector<plugin::PluginHandle> handles;
  std::vector<plugin::ModalityPlugin*> builders;
  // Neither --plugins nor --config: the default localizer config's plugins, with their blocks.
  config::Section root;
  const bool default_config = a.config.empty() && a.plugins.empty();
  if (default_config) {
    if (!LoadDefaultLocalizerConfig(&root, &error)) return Fail(kBadInput, "add-session: " + error);
  } else if (!a.config.empty()) {
    if (!config::Section::LoadFile(a.config, &root, &error)) return Fail(kBadInput, error);
  } else if (!config::Section::LoadString("{}", "<no config>", &root, &error)) {
    return Fail(kFailed, error);
  }
  // The plugins' blocks: under `plugins:` in the layout of config/localizer.yaml (so add-session
  // and `mozard replay` can share one file; its `localizer:` block is not used here), else a block
  // per plugin name at the top level.
  const bool localizer_layout = root.Has("plugins");
  config::Section blocks = localizer_layout ? root.Child("plugins") : root;
  // Which: --plugins; else those of the config's plugins: block; else the default config's.
  std::string default_names;
  if (a.plugins.empty() && !localizer_layout) {
    config::Section defaults;
    if (!LoadDefaultLocalizerConfig(&defaults, &error)) return Fail(kBadInput, "add-session: " + error);
    default_names = Join(defaults.Child("plugins").Keys());
  }
  std::vector<std::string> names = Split(!a.plugins.empty() ? a.plugins
                                         : localizer_layout ? Join(blocks.Keys())
                                                            : default_names);
  if (names == std::vector<std::string>{kRawCurbs}) names.clear();
  std::vector<std::string> skipped;  // default plugins the session cannot feed
  for (const auto& n : names) {
    plugin::PluginHandle h = plugin::CreatePlugin(n, a.plugin_dir, &error);
    if (!h) return Fail(kUsage, "--plugins: " + error);
    config::Section block = blocks.Child(n);
    if (!h->Configure(block, &error)) return Fail(kBadInput, "plugin '" + n + "': " + error);
    if (!h->SetRig(reader.info().rig, &error)) {
      // A plugin the user named must fit the session; a default one that does not (no cameras
      // for visual_keypoints) is left out, and the output says so.
      if (!a.plugins.empty()) return Fail(kBadInput, "plugin '" + n + "': " + error);
      skipped.push_back(n + " (" + error + ")");
      continue;
    }
    builders.push_back(h.get());
    handles.push_back(std::move(h));
  }
  if (!a.config.empty() || default_config) {
    for (const auto& k : blocks.Keys()) {
      if (std::find(names.begin(), names.end(), k) == names.end()) blocks.Skip(k);
    }
    if (localizer_layout && root.Has("localizer")) root.Skip("localizer");
    if (!root.Finish(&error)) return Fail(kBadInput, error);
  }

  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadWrite, &store)) return code;
  AddSessionSummary summary;
  bool added = false;
  {
    // A live line per step on a terminal (on standard error with --json), else a line per step;
    // the builders' info logs stay off the console.
    cli::Progress progress(c.json ? std::cerr : std::cout,
                           cli::ConsoleProgressOptions("mozard-map add-session", "steps", c.json ? 2 : 1));
    cli::ScopedConsoleLog log;
    if (!log.Open("", false, &progress, &error)) return Fail(kFailed, error);
    o.on_step = [&](const std::string& step) { progress.Stage(step, reader.info().name); };
    added = AddSessionToMap(store, reader, poses, builders, o, &summary, &error);
  }
  if (!added) {
    if (store.status() != OpenStatus::kOk) return StoreFail(store, error);
    return Fail(error.find("already in the map") != std::string::npos ? kBadInput : kFailed, error);
  }
  if (c.json) {
    std::cout << nlohmann::json{{"session", summary.session.value},
                                {"vertices", summary.vertices},
                                {"elements", summary.elements},
                                {"curb_observations_used", summary.curb_observations_used},
                                {"curb_observations_skipped", summary.curb_observations_skipped},
                                {"curb_points", summary.curb_points_stored},
                                {"builders", summary.builders},
                                {"builder_reports", summary.builder_reports},
                                {"adopted_geo_reference", summary.adopted_geo_reference},
                                {"skipped_plugins", skipped},
                                {"note", summary.note},
                                {"seconds", summary.seconds}}
                     .dump(2)
              << "\n";
  } else {
    std::printf("added %s\n", summary.BriefReport().c_str());
  }
  if (!summary.note.empty() && c.json) std::fprintf(stderr, "mozard-map: note: %s\n", summary.note.c_str());
  for (const auto& k : skipped)
    std::fprintf(c.json ? stderr : stdout, "  not built (the session lacks its sensors): %s\n", k.c_str());
  return kOk;
}

int RunRemoveSession(const Common& c, const std::string& name) {
  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadWrite, &store)) return code;
  std::vector<SessionId> ids;
  int code = kOk;
  if (!ResolveSessions(store, {name}, &ids, &code)) return code;
  std::string error;
  if (!store.RemoveSession(ids[0], &error)) return StoreFail(store, error);
  std::printf("removed session '%s'\n", name.c_str());
  return kOk;
}

nlohmann::json LayersJson(const std::vector<LayerStats>& layers, double km) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& l : layers) {
    j[l.layer] = {{"elements", l.elements},
                  {"bytes", l.bytes},
                  {"payload_bytes", l.payload_bytes},
                  {"bytes_per_km", km > 0 ? static_cast<double>(l.bytes) / km : 0.0}};
  }
  return j;
}

int RunStats(const Common& c) {
  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadOnly, &store)) return code;
  MapStats st;
  std::string error;
  if (!store.Stats(&st, &error)) return StoreFail(store, error);
  if (c.json) {
    nlohmann::json sessions = nlohmann::json::array();
    for (const auto& s : st.sessions) {
      sessions.push_back({{"id", s.session.id.value},
                          {"name", s.session.name},
                          {"vertices", s.vertices},
                          {"trajectory_km", s.trajectory_km},
                          {"road_km", s.road_km},
                          {"bytes", s.bytes},
                          {"layers", LayersJson(s.layers, s.trajectory_km)}});
    }
    nlohmann::json j = {{"map", PrintableLocation(c.map)},
                        {"name", st.info.name},
                        {"schema_version", st.info.schema_version},
                        {"tile_size_m", st.info.tile_size_m},
                        {"tiles", st.tiles},
                        {"vertices", st.vertices},
                        {"trajectory_km", st.trajectory_km},
                        {"road_km", st.road_km},
                        {"file_bytes", st.file_bytes},
                        {"bytes_measured", st.bytes_measured},
                        {"layers", LayersJson(st.layers, st.road_km)},
                        {"sessions", sessions}};
    std::cout << j.dump(2) << "\n";
    return kOk;
  }
  std::printf("map %s  '%s'  schema %d  tile %g m  %lld tiles  %.1f MiB\n", PrintableLocation(c.map).c_str(),
              st.info.name.c_str(), st.info.schema_version, st.info.tile_size_m,
              static_cast<long long>(st.tiles), static_cast<double>(st.file_bytes) / (1 << 20));
  std::printf("%lld sessions, %lld vertices, %.3f km driven, %.3f km of road\n\n",
              static_cast<long long>(st.sessions.size()), static_cast<long long>(st.vertices),
              st.trajectory_km, st.road_km);
  std::printf("bytes: payload plus each row's share of the file (%s)\n\n",
              st.bytes_measured ? "measured from the pages" : "estimated");
  std::printf("%-24s %-16s %10s %12s %12s %12s\n", "session", "layer", "elements", "bytes",
              "payload", "bytes/km");
  auto row = [](const std::string& who, const LayerStats& l, double km) {
    std::printf("%-24s %-16s %10lld %12lld %12lld %12.0f\n", who.c_str(), l.layer.c_str(),
                static_cast<long long>(l.elements), static_cast<long long>(l.bytes),
                static_cast<long long>(l.payload_bytes),
                km > 0 ? static_cast<double>(l.bytes) / km : 0.0);
  };
  for (const auto& s : st.sessions) {
    std::printf("%-24s %-16s %10lld %12s %12s %12s  (%.3f km driven, %.3f km of road)\n",
                s.session.name.c_str(), "vertices", static_cast<long long>(s.vertices), "", "",
                "", s.trajectory_km, s.road_km);
    for (const auto& l : s.layers) row(s.session.name, l, s.trajectory_km);
  }
  for (const auto& l : st.layers) row("(all, per km of road)", l, st.road_km);
  return kOk;
}

struct QueryArgs {
  double x = 0, y = 0, radius = 0;
  std::vector<std::string> layers, sessions;
  bool vertices = false;
};

int RunQuery(const Common& c, const QueryArgs& a) {
  if (!(a.radius >= 0)) return Fail(kUsage, "--radius: must be >= 0");
  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadOnly, &store)) return code;
  ElementQuery q;
  q.disc = {a.x, a.y, a.radius};
  q.layers = a.layers;
  std::vector<std::string> known;
  std::string error;
  store.Layers(&known, &error);
  for (const auto& l : a.layers) {
    if (std::find(known.begin(), known.end(), l) == known.end()) {
      return Fail(kUsage, "--layer: no layer '" + l + "' (known: " + Join(known, ", ") + ")");
    }
  }
  int code = kOk;
  if (!ResolveSessions(store, a.sessions, &q.sessions, &code)) return code;
  QueryResult r;
  if (!store.Query(q, &r, &error)) return StoreFail(store, error);
  std::vector<MapVertex> vertices;
  if (a.vertices && !store.VerticesInDisc(q.disc, q.sessions, &vertices, &error)) {
    return StoreFail(store, error);
  }
  if (c.json) {
    nlohmann::json j = {{"disc", {{"x", a.x}, {"y", a.y}, {"radius", a.radius}}}};
    nlohmann::json& e = j["elements"] = nlohmann::json::array();
    auto v3 = [](const Eigen::Vector3d& p) { return nlohmann::json::array({p.x(), p.y(), p.z()}); };
    for (const auto& s : r.curb_splines) {
      nlohmann::json cps = nlohmann::json::array();
      for (const auto& p : s.control_points) cps.push_back(v3(p));
      e.push_back({{"layer", layers::kCurbSplines},
                   {"id", s.id.value},
                   {"session", s.session.value},
                   {"source_vertex", s.source_vertex.value},
                   {"degree", s.degree},
                   {"knots", s.knots},
                   {"control_points", cps}});
    }
    for (const auto& p : r.curb_points) {
      nlohmann::json pts = nlohmann::json::array();
      for (const auto& x : p.points) pts.push_back({x.x(), x.y(), x.z()});
      e.push_back({{"layer", layers::kCurbPoints},
                   {"id", p.id.value},
                   {"session", p.session.value},
                   {"source_vertex", p.source_vertex.value},
                   {"points", pts}});
    }
    for (const auto& l : r.landmarks) {
      e.push_back({{"layer", layers::kLandmarks},
                   {"id", l.id.value},
                   {"session", l.session.value},
                   {"source_vertex", l.source_vertex.value},
                   {"position", v3(l.position)},
                   {"observations", l.observation_count},
                   {"descriptors", l.descriptors.size() /
                                       static_cast<std::size_t>(std::max(1, l.descriptor_bytes))}});
    }
    for (const auto& g : r.generic) {
      e.push_back({{"layer", g.layer},
                   {"id", g.id.value},
                   {"session", g.session.value},
                   {"source_vertex", g.source_vertex.value},
                   {"box_min", v3(g.box_min)},
                   {"box_max", v3(g.box_max)},
                   {"bytes", g.data.size()}});
    }
    if (a.vertices) {
      nlohmann::json& vj = j["vertices"] = nlohmann::json::array();
      for (const auto& v : vertices) {
        vj.push_back({{"id", v.id.value},
                      {"session", v.session.value},
                      {"stamp_ns", v.stamp.ns},
                      {"position", v3(v.T_MB.translation())},
                      {"yaw", v.T_MB.yaw()}});
      }
    }
    std::cout << j.dump(2) << "\n";
    return kOk;
  }
  std::printf(
      "disc (%.3f, %.3f) r %.3f m: %zu curb splines, %zu curb point sets, %zu landmarks, "
      "%zu generic elements",
      a.x, a.y, a.radius, r.curb_splines.size(), r.curb_points.size(), r.landmarks.size(),
      r.generic.size());
  if (a.vertices) std::printf(", %zu vertices", vertices.size());
  std::printf("\n");
  for (const auto& s : r.curb_splines) {
    const auto& p = s.control_points.front();
    std::printf("  %-14s %8lld  session %lld  %zu control points from (%.2f, %.2f)\n",
                layers::kCurbSplines, static_cast<long long>(s.id.value),
                static_cast<long long>(s.session.value), s.control_points.size(), p.x(), p.y());
  }
  for (const auto& c2 : r.curb_points) {
    std::printf("  %-14s %8lld  session %lld  %zu points\n", layers::kCurbPoints,
                static_cast<long long>(c2.id.value), static_cast<long long>(c2.session.value),
                c2.points.size());
  }
  for (const auto& l : r.landmarks) {
    std::printf("  %-14s %8lld  session %lld  at (%.2f, %.2f, %.2f), %d observations\n",
                layers::kLandmarks, static_cast<long long>(l.id.value),
                static_cast<long long>(l.session.value), l.position.x(), l.position.y(),
                l.position.z(), l.observation_count);
  }
  for (const auto& g : r.generic) {
    std::printf("  %-14s %8lld  session %lld  %zu bytes\n", g.layer.c_str(),
                static_cast<long long>(g.id.value), static_cast<long long>(g.session.value),
                g.data.size());
  }
  return kOk;
}

struct ExportArgs {
  std::string format, out;
  std::vector<std::string> sessions, layers;
  double step = 0.5;
  bool no_vertices = false;
};

int RunExport(const Common& c, const ExportArgs& a) {
  if (!(a.step > 0)) return Fail(kUsage, "--spline-step: must be > 0");
  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadOnly, &store)) return code;
  ExportOptions o;
  o.sessions = a.sessions;
  o.layers = a.layers;
  o.spline_step_m = a.step;
  o.with_vertices = !a.no_vertices;
  std::vector<std::string> known;
  std::string error;
  store.Layers(&known, &error);
  for (const auto& l : a.layers) {
    if (std::find(known.begin(), known.end(), l) == known.end()) {
      return Fail(kUsage, "--layer: no layer '" + l + "' (known: " + Join(known, ", ") + ")");
    }
  }
  std::vector<SessionId> ids;
  int code = kOk;
  if (!ResolveSessions(store, a.sessions, &ids, &code)) return code;
  if (a.format == "bt" || a.format == "voxels") {
    std::vector<GenericElement> blobs;
    if (!OccupancyElements(store, ids, &blobs, &error)) return StoreFail(store, error);
    if (blobs.empty()) return Fail(kBadInput, PrintableLocation(c.map) + ": no occupancy layer to export (mozard-map add-session --plugins occupancy)");
    occupancy::OccupancyExportSummary s;
    std::vector<std::string> problems;
    if (!occupancy::ExportOccupancy(blobs, a.out, a.format == "bt", &s, &problems, &error))
      return Fail(kFailed, PrintableLocation(c.map) + ": " + error);
    for (const auto& p : problems) std::fprintf(stderr, "mozard-map: %s: skipped: %s\n", PrintableLocation(c.map).c_str(), p.c_str());
    std::printf("%s: occupancy of %zu tiles, %zu occupied voxels%s%s\n", a.out.c_str(), s.tiles, s.occupied_voxels,
                s.skipped_blobs ? ", corrupt blobs skipped: " : "",
                s.skipped_blobs ? std::to_string(s.skipped_blobs).c_str() : "");
    return kOk;
  }
  ExportSummary summary;
  const bool ok = a.format == "geojson" ? ExportGeoJson(store, o, a.out, &summary, &error)
                                        : ExportPly(store, o, a.out, &summary, &error);
  if (!ok)
    return Fail(store.status() == OpenStatus::kOk ? kFailed : ExitCodeOf(store.status()), error);
  std::printf("%s: %s\n", a.out.c_str(), summary.BriefReport().c_str());
  return kOk;
}

int RunCheck(const Common& c) {
  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadOnly, &store)) return code;
  CheckReport report;
  std::string error;
  if (!store.Check(&report, &error)) return StoreFail(store, error);
  // The occupancy layer's blobs decode (plugins/occupancy): a corrupt one is named, readers skip it.
  std::vector<GenericElement> blobs;
  if (!OccupancyElements(store, {}, &blobs, &error)) return StoreFail(store, error);
  if (!blobs.empty()) {
    std::size_t bad = 0, bytes = 0;
    for (const GenericElement& e : blobs) {
      std::string why;
      bytes += e.data.size();
      if (!occupancy::InspectBlob(e, nullptr, &why)) ++bad, report.problems.push_back(why + " (readers skip it)");
    }
    if (bad > 0) report.ok = false;
    report.notes.push_back("occupancy: " + std::to_string(blobs.size()) + " blobs (" + std::to_string(bytes) +
                           " B), " + std::to_string(bad) + " corrupt");
  }
  if (c.json) {
    std::cout << nlohmann::json{{"ok", report.ok},
                                {"problems", report.problems},
                                {"notes", report.notes}}
                     .dump(2)
              << "\n";
  } else {
    for (const auto& n : report.notes) std::printf("  %s\n", n.c_str());
    for (const auto& p : report.problems) std::printf("PROBLEM: %s\n", p.c_str());
    std::printf("%s: %s\n", PrintableLocation(c.map).c_str(), report.ok ? "ok" : "PROBLEMS FOUND");
  }
  return report.ok ? kOk : kFailed;
}

int RunVacuum(const Common& c) {
  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadWrite, &store)) return code;
  MapStats before;
  std::string error;
  store.Stats(&before, &error);
  if (!store.Vacuum(&error)) return StoreFail(store, error);
  MapStats after;
  store.Stats(&after, &error);
  std::printf("vacuumed %s: %.2f MiB -> %.2f MiB\n", PrintableLocation(c.map).c_str(),
              static_cast<double>(before.file_bytes) / (1 << 20),
              static_cast<double>(after.file_bytes) / (1 << 20));
  return kOk;
}

struct ExtractArgs {
  std::string output;
  std::vector<double> box, route;
  double corridor = 20.0;
};

int RunExtract(const Common& c, const ExtractArgs& a) {
  std::string error;
  if (a.box.empty() == a.route.empty()) return Fail(kUsage, "extract: give --box or --route");
  ExtractBox box;
  ExtractRoute route;
  if (!a.box.empty()) {
    box = {a.box[0], a.box[1], a.box[2], a.box[3]};
    if (!box.IsValid(&error)) return Fail(kUsage, "--box: " + error);
  } else {
    if (a.route.size() % 2) return Fail(kUsage, "--route: needs X Y pairs");
    for (std::size_t i = 0; i + 1 < a.route.size(); i += 2) {
      route.points.push_back({a.route[i], a.route[i + 1]});
    }
    route.corridor_m = a.corridor;
    if (!route.IsValid(&error)) return Fail(kUsage, "--route/--corridor: " + error);
  }
  MapStore store;
  if (int code = OpenMap(c, OpenMode::kReadOnly, &store)) return code;
  ExtractSummary summary;
  OpenStatus status = OpenStatus::kOk;
  const bool ok = a.box.empty() ? ExtractMap(store, route, a.output, &summary, &status, &error)
                                : ExtractMap(store, box, a.output, &summary, &status, &error);
  if (!ok) {
    return Fail(status == OpenStatus::kOk ? kFailed : ExitCodeOf(status), error);
  }
  if (c.json) {
    std::cout << nlohmann::json{{"extract", a.output},
                                {"sessions", summary.sessions},
                                {"vertices", summary.vertices},
                                {"elements", summary.elements}}
              << "\n";
  } else {
    std::printf("extracted %lld sessions, %lld vertices, %lld elements of %s into %s\n",
                static_cast<long long>(summary.sessions), static_cast<long long>(summary.vertices),
                static_cast<long long>(summary.elements), PrintableLocation(c.map).c_str(),
                a.output.c_str());
  }
  return kOk;
}

int RunView(const Common& c, web::ViewOptions view) {
  view.map = c.map;
  OpenStatus status = OpenStatus::kOk;
  std::string error;
  if (web::ServeMapView(view, &status, &error) != 0) {
    return Fail(status == OpenStatus::kOk ? kFailed : ExitCodeOf(status), error);
  }
  return kOk;
}

int Main(int argc, char** argv) {
  CLI::App app{"mozard-map: create, inspect, query, export and maintain MOZARD map files"};
  app.require_subcommand(1);
  Common common;
  app.add_option("--busy-timeout", common.busy_timeout_ms,
                 "How long to wait for another writer's lock [ms]")
      ->check(CLI::NonNegativeNumber);
  auto add_map = [&](CLI::App* cmd) {
    cmd->add_option("map", common.map, "The map: an SQLite file, or a postgresql:// URL")->required();
  };
  auto add_json = [&](CLI::App* cmd) {
    cmd->add_flag("--json", common.json, "Print JSON instead of a table");
  };

  CreateArgs create;
  auto* c_create = app.add_subcommand("create", "Create an empty map");
  add_map(c_create);
  c_create->add_option("--tile-size", create.tile_size, "Tile edge [m]")
      ->check(CLI::PositiveNumber);
  c_create->add_option("--origin-x", create.origin_x, "Tile grid origin x in M [m]");
  c_create->add_option("--origin-y", create.origin_y, "Tile grid origin y in M [m]");
  c_create->add_option("--geo", create.geo, "WGS84 origin of M: LAT LON ALT")->expected(3);
  c_create->add_option("--name", create.name, "A name for the map");

  auto* c_sessions = app.add_subcommand("sessions", "List the sessions");
  add_map(c_sessions);
  add_json(c_sessions);

  AddArgs add;
  auto* c_add = app.add_subcommand("add-session", "Add a localized session directory");
  add_map(c_add);
  c_add->add_option("session", add.session_dir, "The session directory")->required();
  c_add->add_option("--poses", add.poses, "T_MB trajectory (TUM); default: ground_truth.tum");
  c_add->add_option("--name", add.name, "Name in the map (default: the session's name)");
  c_add->add_option("--plugins", add.plugins,
                    "Comma-separated modality plugins that build the layers (default: those of --config's "
                    "plugins: block, else those of the default localizer config: $MOZARD_LOCALIZER_CONFIG, else "
                    "config/localizer.yaml of the source tree; "
                    "'raw': raw curb points only)");
  c_add->add_option("--plugin-dir", add.plugin_dir, "Where to look for shared plugins");
  c_add->add_option("--config", add.config,
                    "YAML with a block per plugin name, at the top level or under plugins: (config/localizer.yaml)");
  c_add->add_option("--voxel", add.voxel, "Raw curb points: voxel size [m]")
      ->check(CLI::PositiveNumber);
  c_add->add_option("--max-pose-gap", add.max_gap, "Raw curb points: max time to a pose [s]")
      ->check(CLI::NonNegativeNumber);
  c_add->add_option("--vertex-spacing", add.spacing, "Keep a pose every this many metres")
      ->check(CLI::NonNegativeNumber);
  add_json(c_add);

  std::string remove_name;
  auto* c_remove = app.add_subcommand("remove-session", "Remove a session and all its elements");
  add_map(c_remove);
  c_remove->add_option("session", remove_name, "The session's name")->required();

  auto* c_stats = app.add_subcommand("stats", "Counts, bytes and kilometres per session and layer");
  add_map(c_stats);
  add_json(c_stats);

  QueryArgs query;
  auto* c_query = app.add_subcommand("query", "Elements whose bounding box meets a disc");
  add_map(c_query);
  c_query->add_option("--x", query.x, "Disc centre x in M [m]")->required();
  c_query->add_option("--y", query.y, "Disc centre y in M [m]")->required();
  c_query->add_option("--radius", query.radius, "Disc radius [m]")
      ->required()
      ->check(CLI::NonNegativeNumber);
  c_query->add_option("--layer", query.layers, "Only this layer (repeatable)");
  c_query->add_option("--session", query.sessions, "Only this session name (repeatable)");
  c_query->add_flag("--vertices", query.vertices, "Also list the vertices in the disc");
  add_json(c_query);

  ExportArgs exp;
  auto* c_export = app.add_subcommand("export", "GeoJSON of curbs and landmarks, or a PLY cloud");
  add_map(c_export);
  c_export->add_option("--format", exp.format,
                       "geojson, ply, or the occupancy layer as bt (OctoMap) or voxels (PLY of occupied voxels)")
      ->required()
      ->check(CLI::IsMember({"geojson", "ply", "bt", "voxels"}));
  c_export->add_option("--out", exp.out, "Output file")->required();
  c_export->add_option("--session", exp.sessions, "Only this session name (repeatable)");
  c_export->add_option("--layer", exp.layers, "Only this layer (repeatable)");
  c_export->add_option("--spline-step", exp.step, "Curb spline sampling [m]");
  c_export->add_flag("--no-vertices", exp.no_vertices, "Leave the trajectories out");

  auto* c_check = app.add_subcommand("check", "Integrity, R*Tree, orphans, completeness, schema");
  add_map(c_check);
  add_json(c_check);

  ExtractArgs extract;
  auto* c_extract = app.add_subcommand(
      "extract", "Copy a box or a route corridor of the map (either backend) into a new SQLite map");
  add_map(c_extract);
  c_extract->add_option("output", extract.output, "The new SQLite map file")->required();
  c_extract->add_option("--box", extract.box, "The region in M: MIN_X MIN_Y MAX_X MAX_Y [m]")
      ->expected(4);
  c_extract->add_option("--route", extract.route, "A route in M: X1 Y1 X2 Y2 ... [m]")
      ->expected(4, 2000);
  c_extract->add_option("--corridor", extract.corridor, "Corridor around --route [m]");
  add_json(c_extract);

  auto* c_vacuum = app.add_subcommand("vacuum", "Compact the file (and migrate an old schema)");
  add_map(c_vacuum);

  web::ViewOptions view;
  auto* c_view = app.add_subcommand("view", "Serve the map's web view (a page to pan and zoom)");
  add_map(c_view);
  c_view->add_option("--port", view.port, "Port (0: any free port, printed)")
      ->check(CLI::Range(0, 65535));
  c_view->add_option("--bind", view.bind, "Listen address (default loopback 127.0.0.1)");

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kUsage;
  }
  if (c_create->parsed()) return RunCreate(common, create);
  if (c_sessions->parsed()) return RunSessions(common);
  if (c_add->parsed()) return RunAddSession(common, add);
  if (c_remove->parsed()) return RunRemoveSession(common, remove_name);
  if (c_stats->parsed()) return RunStats(common);
  if (c_query->parsed()) return RunQuery(common, query);
  if (c_export->parsed()) return RunExport(common, exp);
  if (c_check->parsed()) return RunCheck(common);
  if (c_extract->parsed()) return RunExtract(common, extract);
  if (c_vacuum->parsed()) return RunVacuum(common);
  if (c_view->parsed()) return RunView(common, view);
  return Fail(kUsage, "no command (see --help)");
}

}  // namespace
}  // namespace mozard::mapdb

int main(int argc, char** argv) { return mozard::mapdb::Main(argc, argv); }
