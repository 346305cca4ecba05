// AddSessionToMap: a session directory and its poses -> vertices and layers, in one transaction.
#include "mozard/mapdb/add_session.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <unordered_map>

#include "mozard/geodesy.h"

namespace mozard::mapdb {
namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

struct VoxelKeyHash {
  std::size_t operator()(const Eigen::Vector3i& k) const {
    return static_cast<std::size_t>(k.x()) * 73856093u ^
           static_cast<std::size_t>(k.y()) * 19349663u ^
           static_cast<std::size_t>(k.z()) * 83492791u;
  }
};

struct VoxelKeyEqual {
  bool operator()(const Eigen::Vector3i& a, const Eigen::Vector3i& b) const { return a == b; }
};

/// Index of the vertex nearest in time to `stamp` (vertices sorted by stamp, not empty).
std::size_t NearestInTime(const std::vector<MapVertex>& vertices, Stamp stamp) {
  auto it = std::lower_bound(vertices.begin(), vertices.end(), stamp,
                             [](const MapVertex& v, Stamp s) { return v.stamp < s; });
  if (it == vertices.end()) return vertices.size() - 1;
  const std::size_t i = static_cast<std::size_t>(it - vertices.begin());
  if (i == 0) return 0;
  return (stamp - vertices[i - 1].stamp).ns <= (it->stamp - stamp).ns ? i - 1 : i;
}

}  // namespace

bool AddSessionOptions::IsValid(std::string* error) const {
  if (!(voxel_size_m > 0)) return SetError(error, "voxel_size_m: must be > 0");
  if (!(max_pose_gap_s >= 0)) return SetError(error, "max_pose_gap_s: must be >= 0");
  if (!(min_vertex_spacing_m >= 0)) return SetError(error, "min_vertex_spacing_m: must be >= 0");
  return true;
}

std::string AddSessionSummary::BriefReport() const {
  char buf[320];
  std::string b;
  for (const auto& n : builders) b += (b.empty() ? "" : ",") + n;
  std::snprintf(buf, sizeof(buf),
                "session %lld: %lld vertices, %lld elements (%s), curb observations %lld used / "
                "%lld skipped, %lld raw curb points, %.2f s",
                static_cast<long long>(session.value), static_cast<long long>(vertices),
                static_cast<long long>(elements), b.empty() ? "raw curb points" : b.c_str(),
                static_cast<long long>(curb_observations_used),
                static_cast<long long>(curb_observations_skipped),
                static_cast<long long>(curb_points_stored), seconds);
  std::string text = buf;
  for (size_t i = 0; i < builders.size() && i < builder_reports.size(); ++i) {
    if (!builder_reports[i].empty()) text += "\n  " + builders[i] + ": " + builder_reports[i];
  }
  if (adopted_geo_reference) text += "\n  the map took the session's geo-reference (it had none)";
  if (!note.empty()) text += "\n  note: " + note;
  return text;
}

std::vector<Eigen::Vector3f> VoxelizePoints(const std::vector<Eigen::Vector3f>& points,
                                            double voxel_size) {
  struct Cell {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    int n = 0;
    std::size_t first = 0;
  };
  std::unordered_map<Eigen::Vector3i, Cell, VoxelKeyHash, VoxelKeyEqual> cells;
  cells.reserve(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3f& p = points[i];
    if (!p.allFinite()) continue;
    const Eigen::Vector3i key((p.cast<double>() / voxel_size).array().floor().cast<int>());
    auto [it, inserted] = cells.try_emplace(key);
    if (inserted) it->second.first = i;
    it->second.sum += p.cast<double>();
    it->second.n++;
  }
  // Deterministic order: by the first point of each voxel.
  std::vector<const Cell*> order;
  order.reserve(cells.size());
  for (const auto& kv : cells) order.push_back(&kv.second);
  std::sort(order.begin(), order.end(),
            [](const Cell* a, const Cell* b) { return a->first < b->first; });
  std::vector<Eigen::Vector3f> out;
  out.reserve(order.size());
  for (const Cell* c : order) out.push_back((c->sum / c->n).cast<float>());
  return out;
}

bool AddSessionToMap(MapStore& store, const session::SessionReader& session,
                     const std::vector<session::StampedPose>& poses_in,
                     const std::vector<plugin::ModalityPlugin*>& builders,
                     const AddSessionOptions& options, AddSessionSummary* summary,
                     std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  AddSessionSummary local;
  AddSessionSummary& s = summary ? *summary : local;
  s = AddSessionSummary();
  std::string why;
  if (!options.IsValid(&why)) return SetError(error, why);
  if (poses_in.empty()) {
    return SetError(error,
                    session.directory() + ": no poses (give a trajectory or ground_truth.tum)");
  }
  // The session's poses are in the ENU frame of its geo-reference: one that differs from the
  // map's would put them in the wrong place (a map without one accepts any session).
  const std::optional<GeoReference>& map_geo = store.info().geo_reference;
  const std::optional<GeoReference>& session_geo = session.info().geo_reference;
  if (map_geo && session_geo) {
    const Eigen::Vector3d d = GeodeticToEnu(*map_geo, session_geo->latitude_deg,
                                            session_geo->longitude_deg, session_geo->altitude_m);
    if (d.norm() > 0.01) {
      char text[400];
      std::snprintf(text, sizeof(text),
                    "/session.yaml: geo_reference (%.7f, %.7f, %.2f m) is %.2f m from the map's "
                    "(%.7f, %.7f, %.2f m): the session's poses are in another frame; transform "
                    "them into the map's frame first",
                    session_geo->latitude_deg, session_geo->longitude_deg,
                    session_geo->altitude_m, d.norm(), map_geo->latitude_deg,
                    map_geo->longitude_deg, map_geo->altitude_m);
      return SetError(error, session.directory() + text);
    }
  }
  // Vertices: sorted by stamp, unique stamps, optionally thinned.
  std::vector<session::StampedPose> poses = poses_in;
  std::stable_sort(poses.begin(), poses.end(),
                   [](const auto& a, const auto& b) { return a.stamp < b.stamp; });
  std::vector<MapVertex> vertices;
  vertices.reserve(poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    if (i > 0 && poses[i].stamp == poses[i - 1].stamp) {
      return SetError(error, "poses: stamp " + ToString(poses[i].stamp) + " appears twice");
    }
    if (options.min_vertex_spacing_m > 0 && !vertices.empty() &&
        (poses[i].pose.translation() - vertices.back().T_MB.translation()).norm() <
            options.min_vertex_spacing_m &&
        i + 1 < poses.size()) {
      continue;
    }
    MapVertex v;
    v.stamp = poses[i].stamp;
    v.T_MB = poses[i].pose;
    vertices.push_back(v);
  }
  SessionRecord record;
  record.name = options.name.empty() ? session.info().name : options.name;
  if (record.name.empty()) {
    return SetError(error, session.directory() + ": the session has no name (give one)");
  }
  record.date = session.info().date;
  record.conditions = session.info().conditions;

  SessionWriter writer(&store);
  std::vector<VertexId> ids;
  if (!writer.AddSession(record, vertices, &s.session, &ids, error)) return false;
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    vertices[i].id = ids[i];
    vertices[i].session = s.session;
  }
  s.vertices = static_cast<std::int64_t>(vertices.size());
  // A map without a geo-reference cannot place GNSS fixes, so the localizer could never
  // initialize in it: an empty one takes the first session's.
  if (!map_geo && session_geo && !writer.AdoptGeoReference(*session_geo, &s.adopted_geo_reference, error))
    return false;
  if (!map_geo && !s.adopted_geo_reference) {
    char text[300];
    if (session_geo)
      std::snprintf(text, sizeof(text),
                    "the map has no geo-reference and other sessions, so it did not take this "
                    "session's: GNSS fixes cannot be placed in it and the localizer cannot initialize; "
                    "create the map with --geo %.7f %.7f %.2f",
                    session_geo->latitude_deg, session_geo->longitude_deg, session_geo->altitude_m);
    else
      std::snprintf(text, sizeof(text),
                    "neither the map nor the session has a geo-reference: GNSS fixes cannot be "
                    "placed in the map and the localizer cannot initialize; create the map with "
                    "--geo LAT LON ALT");
    s.note = text;
  }
  const auto step = [&options](const std::string& name) {
    if (options.on_step) options.on_step(name);
  };

  if (builders.empty()) {
    step("raw curb points");
    // The paper's fallback layer: raw curb points, one element per observation.
    const std::int64_t max_gap =
        static_cast<std::int64_t>(std::llround(options.max_pose_gap_s * 1e9));
    for (Stamp stamp : session.curb_stamps()) {
      const MapVertex& v = vertices[NearestInTime(vertices, stamp)];
      if (std::llabs((stamp - v.stamp).ns) > max_gap) {
        s.curb_observations_skipped++;
        continue;
      }
      CurbObservation obs;
      if (!session.ReadCurbs(stamp, &obs, &why)) return SetError(error, why);
      CurbPoints element;
      element.source_vertex = v.id;
      element.points.reserve(obs.points_B.size());
      for (const auto& p : obs.points_B) {
        element.points.push_back((v.T_MB * p.cast<double>()).cast<float>());
      }
      element.points = VoxelizePoints(element.points, options.voxel_size_m);
      if (element.points.empty()) {
        s.curb_observations_skipped++;
        continue;
      }
      writer.AddCurbPoints(element);
      if (!writer.ok()) return SetError(error, writer.error());
      s.curb_observations_used++;
      s.curb_points_stored += static_cast<std::int64_t>(element.points.size());
    }
  } else {
    StoreMapAccess existing(&store, s.session);
    plugin::MapBuildInput input;
    input.session = &session;
    input.vertices = vertices;
    input.session_id = s.session;
    input.existing = &existing;
    for (plugin::ModalityPlugin* builder : builders) {
      if (!builder) return SetError(error, "a map builder is null");
      step(builder->name());
      if (!builder->BuildMapLayers(input, &writer, &why)) {
        return SetError(error,
                        "plugin '" + builder->name() + "' failed to build its layers: " + why);
      }
      if (!writer.ok()) {
        return SetError(error,
                        "plugin '" + builder->name() + "' wrote a bad element: " + writer.error());
      }
      s.builders.push_back(builder->name());
      s.builder_reports.push_back(builder->MapBuildReport());
    }
  }
  s.elements = writer.elements_written();
  step("commit");
  if (!writer.Commit(error)) return false;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return true;
}

}  // namespace mozard::mapdb
