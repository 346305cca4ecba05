// world.json: the ground truth of the city (format in docs/simulation.md).
#include <cmath>
#include <fstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "internal.h"
#include "mozard/sim/simulator.h"

namespace mozard::sim {
namespace {

using nlohmann::json;

double R4(double v) { return std::round(v * 1e4) / 1e4; }
json P2(const Eigen::Vector2d& p) { return json::array({R4(p.x()), R4(p.y())}); }
json P3(const Eigen::Vector3d& p) { return json::array({R4(p.x()), R4(p.y()), R4(p.z())}); }

std::string Hex(const std::uint8_t* d, std::size_t n) {
  static const char* digits = "0123456789abcdef";
  std::string s;
  s.reserve(2 * n);
  for (std::size_t i = 0; i < n; ++i) {
    s += digits[d[i] >> 4];
    s += digits[d[i] & 15];
  }
  return s;
}

json NoiseJson(const NoiseOptions& n) {
  json j;
  NoiseOptions copy = n;
  for (auto [key, value] : internal::NoiseFields(&copy)) j[key] = *value;
  if (n.lidar) {
    // The same keys as a sensor file's lidar: block.
    LidarOptions lidar = *n.lidar;
    json l = {{"preset", lidar.preset}, {"beams", lidar.beams}};
    for (auto [key, value] : internal::LidarFields(&lidar)) l[key] = *value;
    j["lidar"] = l;
  }
  return j;
}

/// Reads a world.json, refusing other files.
bool ParseWorldJson(const std::string& world_json, json* j, std::string* error) {
  std::ifstream in(world_json);
  if (!in) {
    if (error) *error = fmt::format("{}: cannot open", world_json);
    return false;
  }
  *j = json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (j->is_discarded() || !j->is_object() || j->value("format", "") != "mozard-sim-world") {
    if (error) *error = fmt::format("{}: not a mozard-sim-world JSON file", world_json);
    return false;
  }
  return true;
}

}  // namespace

bool ReadCityOptions(const std::string& world_json, CityOptions* options, std::string* error) {
  json j;
  if (!ParseWorldJson(world_json, &j, error)) return false;
  auto number = [&](const json& obj, const char* key, double* out) {
    auto it = obj.find(key);
    if (it == obj.end() || !it->is_number()) {
      if (error) *error = fmt::format("{}: \"{}\" missing or not a number", world_json, key);
      return false;
    }
    *out = it->get<double>();
    return true;
  };
  CityOptions o;
  double seed = 0, sessions = 0;
  if (!number(j, "seed", &seed) || !number(j, "km", &o.km) || !number(j, "session_count", &sessions))
    return false;
  o.seed = j["seed"].get<std::uint64_t>();
  o.sessions = static_cast<int>(sessions);
  // Absent in files written before the reversed and turnaround sessions: none.
  for (auto [key, out] : {std::pair<const char*, int*>{"reversed_sessions", &o.reversed_sessions},
                          {"turnaround_sessions", &o.turnaround_sessions}}) {
    if (!j.contains(key)) continue;
    double value = 0;
    if (!number(j, key, &value)) return false;
    *out = static_cast<int>(value);
  }
  auto noise = j.find("noise");
  if (noise == j.end() || !noise->is_object()) {
    if (error) *error = fmt::format("{}: \"noise\" missing", world_json);
    return false;
  }
  for (auto [key, value] : internal::NoiseFields(&o.noise)) {
    // Knobs added after version 1 was first written: absent in older files, whose sessions
    // were made with their default (the LiDAR azimuth model, no clutter beside curbs).
    const bool added_later = std::string(key) == "curb_points_per_m" ||
                             std::string(key) == "curb_clutter_near_curb";
    if (added_later && noise->find(key) == noise->end()) continue;
    if (!number(*noise, key, value)) return false;
  }
  // Absent in files written before the LiDAR scans (and in cities made without them).
  if (auto lidar = noise->find("lidar"); lidar != noise->end()) {
    LidarOptions l;
    double beams = 0;
    if (!lidar->is_object() || !number(*lidar, "beams", &beams)) return false;
    l.beams = static_cast<int>(beams);
    l.preset = lidar->value("preset", l.preset);
    for (auto [key, value] : internal::LidarFields(&l))
      if (!number(*lidar, key, value)) return false;
    o.noise.lidar = l;
  }
  if (auto curbs = j.find("curbs_written"); curbs != j.end() && curbs->is_boolean()) o.curbs = curbs->get<bool>();
  std::string why;
  if (!o.IsValid(&why)) {
    if (error) *error = fmt::format("{}: {}", world_json, why);
    return false;
  }
  *options = o;
  return true;
}

namespace {
/// [x, y, z] of a JSON array.
bool Point3(const json& j, Eigen::Vector3d* p) {
  if (!j.is_array() || j.size() != 3) return false;
  for (std::size_t i = 0; i < 3; ++i) {
    if (!j[i].is_number()) return false;
    (*p)[static_cast<Eigen::Index>(i)] = j[i].get<double>();
  }
  return true;
}
bool Points3(const json& j, std::vector<Eigen::Vector3d>* out) {
  if (!j.is_array()) return false;
  out->resize(j.size());
  for (std::size_t i = 0; i < j.size(); ++i)
    if (!Point3(j[i], &(*out)[i])) return false;
  return true;
}
}  // namespace

bool ReadWorldPolesAndMarkings(const std::string& world_json, std::vector<Pole>* poles,
                               std::vector<RoadMarking>* markings, std::string* error) {
  json j;
  if (!ParseWorldJson(world_json, &j, error)) return false;
  auto fail = [&](const char* list, std::size_t i, const char* what) {
    if (error) *error = fmt::format("{}: {}[{}]: {}", world_json, list, i, what);
    return false;
  };
  auto number = [](const json& o, const char* key, double* out) {
    auto it = o.find(key);
    if (it == o.end() || !it->is_number()) return false;
    *out = it->get<double>();
    return true;
  };
  std::vector<Pole> p;
  const json none = json::array();
  const json& pj = j.contains("poles") ? j["poles"] : none;
  for (std::size_t i = 0; i < pj.size(); ++i) {
    const json& e = pj[i];
    Pole pole;
    double id = 0;
    if (!e.is_object() || !number(e, "id", &id) || !e.contains("kind") || !e["kind"].is_string())
      return fail("poles", i, "needs an integer 'id' and a string 'kind'");
    pole.id = static_cast<int>(id);
    pole.kind = e["kind"].get<std::string>();
    if (!e.contains("base") || !Point3(e["base"], &pole.base)) return fail("poles", i, "'base' must be [x, y, z]");
    if (!number(e, "height", &pole.height) || !number(e, "radius", &pole.radius) || !(pole.height > 0) ||
        !(pole.radius > 0))
      return fail("poles", i, "'height' and 'radius' must be numbers > 0");
    p.push_back(pole);
  }
  std::vector<RoadMarking> m;
  const json& mj = j.contains("markings") ? j["markings"] : none;
  for (std::size_t i = 0; i < mj.size(); ++i) {
    const json& e = mj[i];
    RoadMarking marking;
    double id = 0;
    if (!e.is_object() || !number(e, "id", &id) || !e.contains("kind") || !e["kind"].is_string())
      return fail("markings", i, "needs an integer 'id' and a string 'kind'");
    marking.id = static_cast<int>(id);
    marking.kind = e["kind"].get<std::string>();
    if (!number(e, "width", &marking.width) || !(marking.width > 0))
      return fail("markings", i, "'width' must be a number > 0");
    if (!e.contains("polyline") || !Points3(e["polyline"], &marking.polyline) || marking.polyline.size() < 2)
      return fail("markings", i, "'polyline' must be at least 2 points [x, y, z]");
    if (e.contains("polygon") && (!Points3(e["polygon"], &marking.polygon) || marking.polygon.size() < 3))
      return fail("markings", i, "'polygon' must be at least 3 points [x, y, z]");
    m.push_back(marking);
  }
  *poles = std::move(p);
  *markings = std::move(m);
  return true;
}

bool WriteWorldJson(const City& city, const std::string& path, std::string* error) {
  const World& w = city.world;
  json j;
  j["format"] = "mozard-sim-world";
  j["version"] = 1;
  j["seed"] = w.seed;
  j["km"] = city.options.km;
  j["session_count"] = city.options.sessions;
  j["reversed_sessions"] = city.options.reversed_sessions;
  j["turnaround_sessions"] = city.options.turnaround_sessions;
  j["curbs_written"] = city.options.curbs;
  j["noise"] = NoiseJson(city.options.noise);
  j["frame"] = "M: local ENU [m] at geo_reference";
  j["geo_reference"] = {{"latitude_deg", w.geo_reference.latitude_deg},
                        {"longitude_deg", w.geo_reference.longitude_deg},
                        {"altitude_m", w.geo_reference.altitude_m}};
  j["terrain"] = {{"formula", "z = a*sin(x/lx + px) + b*sin(y/ly + py)"}, {"a", w.terrain.a},
                  {"lx", w.terrain.lx}, {"px", w.terrain.px}, {"b", w.terrain.b},
                  {"ly", w.terrain.ly}, {"py", w.terrain.py}};
  json trunk = json::array();
  for (std::size_t i = 0; i < w.trunk.points.size(); i += 4) trunk.push_back(P2(w.trunk.points[i]));
  j["trunk"] = {{"length_m", R4(w.trunk.length())}, {"points_every_2m", trunk}};
  json zones = json::array();
  for (const Zone& z : w.zones)
    zones.push_back({{"s_begin", R4(z.s_begin)}, {"s_end", R4(z.s_end)}, {"type", ToString(z.type)},
                     {"building_side", z.building_side}});
  j["zones"] = zones;
  const Roundabout& rb = w.roundabout;
  j["roundabout"] = {{"s", R4(rb.s)}, {"center", P2(rb.center)}, {"axis", P2(rb.axis)},
                     {"island_radius", rb.island_radius}, {"outer_radius", rb.outer_radius},
                     {"lane_radius", rb.lane_radius}};
  json inters = json::array();
  for (const Intersection& in : w.intersections)
    inters.push_back({{"s", R4(in.s)}, {"side", in.side}, {"road", in.road}});
  j["intersections"] = inters;
  json roads = json::array();
  for (const Road& r : w.roads) {
    json pts = json::array();
    const std::size_t step = r.kind == "trunk" ? 4 : 1;
    for (std::size_t i = 0; i < r.centerline.size(); i += step) pts.push_back(P2(r.centerline[i]));
    roads.push_back({{"id", r.id}, {"kind", r.kind}, {"half_width", r.half_width}, {"centerline", pts}});
  }
  j["roads"] = roads;
  json curbs = json::array();
  for (const Curb& c : w.curbs) {
    json pts = json::array();
    for (const auto& p : c.points) pts.push_back(P3(p));
    curbs.push_back({{"id", c.id}, {"road", c.road}, {"height", R4(c.height)},
                     {"first_session", c.first_session}, {"last_session", c.last_session},
                     {"closed", c.closed}, {"trunk_side", c.trunk_side},
                     {"s_begin", R4(c.s_begin)}, {"s_end", R4(c.s_end)}, {"points", pts}});
  }
  j["curbs"] = curbs;
  json buildings = json::array();
  for (const Building& b : w.buildings) {
    json fp = json::array();
    for (const auto& p : b.footprint) fp.push_back(P2(p));
    buildings.push_back({{"id", b.id}, {"footprint", fp}, {"ground_z", R4(b.ground_z)}, {"height", R4(b.height)},
                         {"first_session", b.first_session}, {"last_session", b.last_session}});
  }
  j["buildings"] = buildings;
  json structures = json::array();
  for (const SiteStructure& st : w.structures) {
    json fp = json::array();
    for (const auto& p : st.footprint) fp.push_back(P2(p));
    structures.push_back({{"id", st.id}, {"kind", st.kind}, {"footprint", fp}, {"ground_z", R4(st.ground_z)},
                          {"height", R4(st.height)}, {"first_session", st.first_session},
                          {"last_session", st.last_session}, {"change", st.change}, {"building", st.building}});
  }
  j["site_structures"] = structures;
  json landmarks = json::array();
  for (const Landmark& l : w.landmarks)
    landmarks.push_back({{"id", l.id.value}, {"position", P3(l.position)}, {"normal", P3(l.normal)},
                         {"descriptor", Hex(l.descriptor.data(), l.descriptor.size())},
                         {"kind", ToString(l.kind)}, {"preferred_weather", kWeathers[l.preferred_weather]},
                         {"preferred_season", kSeasons[l.preferred_season]}, {"building", l.building}});
  j["landmarks"] = landmarks;
  json trees = json::array();
  for (const Tree& t : w.trees)
    trees.push_back({{"position", P2(t.position)}, {"ground_z", R4(t.ground_z)}, {"trunk_radius", R4(t.trunk_radius)},
                     {"canopy_radius", R4(t.canopy_radius)}, {"canopy_bottom", R4(t.canopy_bottom)},
                     {"canopy_top", R4(t.canopy_top)}});
  j["trees"] = trees;
  json poles = json::array();
  for (const Pole& p : w.poles)
    poles.push_back({{"id", p.id}, {"kind", p.kind}, {"base", P3(p.base)}, {"height", p.height}, {"radius", p.radius}});
  j["poles"] = poles;
  json markings = json::array();
  for (const RoadMarking& m : w.markings) {
    json pts = json::array();
    for (const auto& p : m.polyline) pts.push_back(P3(p));
    json marking = {{"id", m.id}, {"kind", m.kind}, {"width", m.width}, {"polyline", pts}};
    if (!m.polygon.empty()) {
      json polygon = json::array();
      for (const auto& p : m.polygon) polygon.push_back(P3(p));
      marking["polygon"] = polygon;
    }
    markings.push_back(marking);
  }
  j["markings"] = markings;
  json changes = json::array();
  for (const ConstructionChange& c : w.changes)
    changes.push_back({{"session", c.session}, {"kind", c.kind}, {"removed_curb", c.removed_curb},
                       {"added_curb", c.added_curb}, {"location", P2(c.location)}});
  j["construction_changes"] = changes;
  json sessions = json::array();
  for (const SessionPlan& s : city.sessions) {
    json segs = json::array();
    for (const SegmentPlan& g : s.segments)
      segs.push_back({{"s_from", R4(g.s_from)}, {"s_to", R4(g.s_to)}, {"start_ns", g.start.ns},
                      {"turn_around", g.turn_around}});
    json cars = json::array();
    for (const ParkedCar& c : s.parked_cars)
      cars.push_back({{"center", P2(c.center)}, {"yaw", R4(c.yaw)}, {"length", R4(c.length)},
                      {"width", R4(c.width)}, {"height", R4(c.height)}, {"ground_z", R4(c.ground_z)},
                      {"curb_like_edge", c.curb_like_edge}});
    sessions.push_back({{"number", s.number}, {"name", s.name}, {"date", s.date},
                        {"route", ToString(s.route)},
                        {"weather", kWeathers[s.weather]}, {"season", kSeasons[s.season]},
                        {"segments", segs}, {"cruise_speed", R4(s.cruise_speed)},
                        {"odometry_scale_error", s.odometry_scale_error},
                        {"odometry_yaw_bias", s.odometry_yaw_bias}, {"parked_cars", cars}});
  }
  j["sessions"] = sessions;
  std::ofstream out(path);
  if (!out) {
    if (error) *error = fmt::format("{}: cannot open for writing", path);
    return false;
  }
  out << j.dump(1) << "\n";
  if (!out) {
    if (error) *error = fmt::format("{}: write failed", path);
    return false;
  }
  return true;
}

}  // namespace mozard::sim
