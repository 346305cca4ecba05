// The simulated LiDAR (issue 14): ray caster geometry, what a scan shows of poles, curbs and
// markings, determinism whatever the thread count, and its settings refused when broken.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

#include "../src/lidar_scene.h"
#include "../src/random.h"
#include "mozard/core/session.h"
#include "mozard/sim/lidar.h"
#include "mozard/sim/simulator.h"

namespace mozard::sim {
namespace {

using internal::IntersectPrism;
using internal::LidarScene;
using internal::Prism;
using internal::Ray;

std::string LidarTempDir(const std::string& name) {
  const std::string dir = (std::filesystem::temp_directory_path() /
                           ("mozard_lidar_" + name + "_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

/// A flat, empty world (terrain z = 0).
World FlatWorld() {
  World w;
  w.terrain.a = 0;
  w.terrain.b = 0;
  return w;
}

Ray MakeRay(const Eigen::Vector3d& origin, const Eigen::Vector2d& d, double k) {
  Ray r;
  r.origin = origin;
  r.d = d.normalized();
  r.k = k;
  return r;
}

TEST(IntersectPrism, BoxFromTheSideFromAboveAndPassingOver) {
  const Prism box = Prism::Polygon({{10, -1}, {12, -1}, {12, 1}, {10, 1}}, 0.0, 3.0);
  double r_in = 0, r_out = 0;
  Eigen::Vector3d n;
  // Level ray at 1.5 m: enters the face x = 10.
  ASSERT_TRUE(IntersectPrism(box, MakeRay({0, 0, 1.5}, {1, 0}, 0.0), 100, &r_in, &r_out, &n));
  EXPECT_NEAR(r_in, 10.0, 1e-12);
  EXPECT_NEAR(r_out, 12.0, 1e-12);
  EXPECT_NEAR(n.x(), -1.0, 1e-12);
  // Descending from 5 m: above the box at x = 10 (z = 3.2), through its top at z = 3.
  ASSERT_TRUE(IntersectPrism(box, MakeRay({0, 0, 5}, {1, 0}, -0.18), 100, &r_in, &r_out, &n));
  EXPECT_NEAR(r_in, 2.0 / 0.18, 1e-9);
  EXPECT_NEAR(n.z(), 1.0, 1e-12);
  // Passing over it, beside it, or stopping short of it.
  EXPECT_FALSE(IntersectPrism(box, MakeRay({0, 0, 5}, {1, 0}, -0.15), 100, &r_in, &r_out, &n));
  EXPECT_FALSE(IntersectPrism(box, MakeRay({0, 0, 1}, {1, 0.2}, 0.0), 100, &r_in, &r_out, &n));
  EXPECT_FALSE(IntersectPrism(box, MakeRay({0, 0, 1}, {1, 0}, 0.0), 9.5, &r_in, &r_out, &n));
  // A diagonal ray enters at the exact range.
  ASSERT_TRUE(IntersectPrism(box, MakeRay({0, -5, 1}, {10, 5}, 0.0), 100, &r_in, &r_out, &n));
  EXPECT_NEAR(r_in, std::hypot(10.0, 5.0), 1e-9);
}

TEST(IntersectPrism, CylinderAtTheRightRange) {
  const Prism pole = Prism::Disc({20, 0.3}, 0.5, 0.0, 6.0);
  double r_in = 0, r_out = 0;
  Eigen::Vector3d n;
  ASSERT_TRUE(IntersectPrism(pole, MakeRay({0, 0, 1.9}, {1, 0}, 0.0), 100, &r_in, &r_out, &n));
  EXPECT_NEAR(r_in, 20.0 - 0.4, 1e-12);  // chord at 0.3 m off the axis: +-0.4 m
  EXPECT_NEAR(r_out, 20.0 + 0.4, 1e-12);
  EXPECT_NEAR(n.head<2>().norm(), 1.0, 1e-12);
  EXPECT_LT(n.x(), 0);
  // Over its top (6 m) and beside it.
  EXPECT_FALSE(IntersectPrism(pole, MakeRay({0, 0, 1.9}, {1, 0}, 0.25), 100, &r_in, &r_out, &n));
  EXPECT_FALSE(IntersectPrism(pole, MakeRay({0, 1, 1.9}, {1, 0}, 0.0), 100, &r_in, &r_out, &n));
}

TEST(IntersectPrism, SlopedTopPlane) {
  // A slab whose top rises 0.1 m per metre in x from 0 at x = 0: a ray descending at 1:10 from
  // 2 m meets z = 0.1 x where 2 - 0.1 r = 0.1 r, at r = 10.
  Prism slab = Prism::Polygon({{0, -5}, {30, -5}, {30, 5}, {0, 5}}, -1.0, 0.0);
  slab.anchor = {0, 0};
  slab.top_gradient = {0.1, 0};
  double r_in = 0, r_out = 0;
  Eigen::Vector3d n;
  ASSERT_TRUE(IntersectPrism(slab, MakeRay({0, 0, 2}, {1, 0}, -0.1), 100, &r_in, &r_out, &n));
  EXPECT_NEAR(r_in, 10.0, 1e-9);
  EXPECT_NEAR(n.dot(Eigen::Vector3d(-0.1, 0, 1).normalized()), 1.0, 1e-12);
}

TEST(LidarScene, GroundPlaneAndTheFirstOfSeveralObjects) {
  const World w = FlatWorld();
  LidarOptions o;
  LidarScene scene(w, {Prism::Polygon({{30, -1}, {32, -1}, {32, 1}, {30, 1}}, 0, 3),
                       Prism::Disc({20, 0}, 0.2, 0, 5)},
                   o);
  internal::Random rng(1);
  double r = 0;
  // Down at 1:5 from 2 m: the ground at 10 m.
  ASSERT_TRUE(scene.Cast(MakeRay({0, 0, 2}, {0, 1}, -0.2), &rng, &r, nullptr));
  EXPECT_NEAR(r, 10.0, 1e-9);
  // Level along x: the pole at 19.8 m hides the box behind it.
  ASSERT_TRUE(scene.Cast(MakeRay({0, 0, 2}, {1, 0}, 0.0), &rng, &r, nullptr));
  EXPECT_NEAR(r, 19.8, 1e-9);
  // Beside the pole: the box at 30 m.
  ASSERT_TRUE(scene.Cast(MakeRay({0, 0.5, 2}, {1, 0}, 0.0), &rng, &r, nullptr));
  EXPECT_NEAR(r, 30.0, 1e-9);
  // Up into the sky: nothing within range.
  EXPECT_FALSE(scene.Cast(MakeRay({0, 0, 2}, {0, 1}, 0.1), &rng, &r, nullptr));
}

TEST(LidarScene, GroundOnTheTerrainOfTheCity) {
  // On the sloped terrain of a generated city the ground hit lies on the terrain.
  CityOptions co;
  co.km = 0.3;
  co.sessions = 1;
  const City city = GenerateCity(co);
  LidarScene scene(city.world, std::vector<Prism>{}, LidarOptions());
  internal::Random rng(1);
  const Terrain& t = city.world.terrain;
  for (double k : {-0.5, -0.1, -0.04}) {
    for (double az = 0; az < 6.28; az += 0.7) {
      const Eigen::Vector3d o(37, -12, t.Height(37, -12) + 1.9);
      const Ray ray = MakeRay(o, {std::cos(az), std::sin(az)}, k);
      double r = 0;
      ASSERT_TRUE(scene.Cast(ray, &rng, &r, nullptr)) << k << " " << az;
      const Eigen::Vector2d p = o.head<2>() + r * ray.d;
      // Exact beyond 20 m, the second-order terrain model within 0.3 mm closer.
      EXPECT_NEAR(o.z() + k * r, t.Height(p.x(), p.y()), r > 20 ? 1e-5 : 3e-4) << "k " << k << " r " << r;
    }
  }
}

TEST(LidarScene, HoardingsAppearAndDemolishedBuildingsVanishBetweenSessions) {
  // A 3 km city with 5 sessions has its construction sites fenced and buildings demolished
  // between sessions (world_test.cpp): the ray caster of each session sees what stands then.
  CityOptions co;
  co.seed = 7;
  co.km = 3.0;
  co.sessions = 5;
  const City city = GenerateCity(co);
  const World& w = city.world;
  internal::Random rng(1);
  auto cast = [&](const LidarScene& scene, const Eigen::Vector3d& o, const Eigen::Vector2d& d) {
    double r = 0;
    return scene.Cast(MakeRay(o, d, 0.0), &rng, &r, nullptr) ? r : 1e9;
  };
  // A level ray 1 m above the road from the centre line across each site: before the change it
  // passes the pavement (0.1-0.15 m high) and meets the facades or nothing; from the change on
  // it ends on the hoarding.
  ASSERT_FALSE(w.changes.empty());
  for (int ci = 0; ci < static_cast<int>(w.changes.size()); ++ci) {
    const ConstructionChange& change = w.changes[ci];
    const Curb& old = w.curbs[change.removed_curb];
    const LidarScene before(w, {}, change.session - 1, LidarOptions());
    const LidarScene after(w, {}, change.session, LidarOptions());
    int on_hoarding = 0, rays = 0;
    for (double s = old.s_begin + 2; s < old.s_end - 2; s += 3, ++rays) {
      Eigen::Vector2d p, t;
      w.trunk.At(s, &p, &t);
      const Eigen::Vector2d d = old.trunk_side * Eigen::Vector2d(-t.y(), t.x());
      const Eigen::Vector3d o(p.x(), p.y(), w.terrain.Height(p.x(), p.y()) + 1.0);
      const double r_after = cast(after, o, d);
      on_hoarding += r_after > 5.9 && r_after < 8.5 && cast(before, o, d) > r_after + 0.3;
    }
    EXPECT_GE(on_hoarding, rays * 8 / 10) << "change " << ci << ": " << on_hoarding << " of " << rays;
  }
  // A level ray 5 m above the ground (over the 2-2.5 m hoarding) at a demolished building's
  // facade: it ends on the facade while the building stands, and goes through where it stood.
  int demolished = 0;
  for (const Building& b : w.buildings) {
    if (b.last_session < 0) continue;
    ++demolished;
    const LidarScene standing(w, {}, b.last_session, LidarOptions());
    const LidarScene gone(w, {}, b.last_session + 1, LidarOptions());
    const Eigen::Vector2d a = b.footprint[0], c = b.footprint[1];
    const Eigen::Vector2d e = (c - a).normalized(), out(e.y(), -e.x());
    // Five rays along the front (a street tree's canopy or a light may stand in one's way).
    int facade = 0, through = 0, hoarding = 0;
    for (double f : {0.1, 0.3, 0.5, 0.7, 0.9}) {
      const Eigen::Vector2d q = a + f * (c - a) + out * 4.0;  // 4 m in front of the facade
      const Eigen::Vector3d o(q.x(), q.y(), b.ground_z + 5.0);
      facade += std::abs(cast(standing, o, -out) - 4.0) < 0.05;
      through += cast(gone, o, -out) > 4.0 + 5.0;
      // 1 m above the ground the hoarding 0.5 m in front of the former facade stops the ray.
      const Eigen::Vector3d low(q.x(), q.y(), b.ground_z + 1.0);
      hoarding += std::abs(cast(gone, low, -out) - (3.5 - 0.05)) < 0.1;
    }
    EXPECT_GE(facade, 3) << "building " << b.id << " stands in session " << b.last_session;
    EXPECT_GE(through, 3) << "building " << b.id << " is gone in session " << b.last_session + 1;
    EXPECT_GE(hoarding, 3) << "building " << b.id << ": its site is fenced";
  }
  EXPECT_GT(demolished, 0);
}

/// Points of a scan from T_ML, in M.
std::vector<Eigen::Vector4d> ScanInM(const LidarScene& scene, const Pose& T_ML, std::uint64_t seed = 1) {
  internal::Random rng(seed);
  std::vector<Eigen::Vector4d> out;
  for (const LidarPoint& p : scene.Scan(T_ML, &rng)) {
    const Eigen::Vector3d q = T_ML * Eigen::Vector3d(p.x, p.y, p.z);
    out.emplace_back(q.x(), q.y(), q.z(), p.intensity);
  }
  return out;
}

TEST(LidarScan, APoleAppearsWhereItStandsEvenWithATiltedSensor) {
  World w = FlatWorld();
  Pole pole;
  pole.kind = "street_light";
  pole.base = {15, 3, 0};
  pole.height = 6;
  pole.radius = 0.1;
  w.poles.push_back(pole);
  LidarOptions o;
  o.range_sigma_m = 0;
  const LidarScene scene(w, {}, 1, o);
  // Level, then rolled and pitched by a degree (the body follows the terrain's slope).
  for (const Pose& T_ML : {Pose::FromXYZYaw(0, 0, 1.9, 0.3),
                           Pose(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) *
                                                   Eigen::AngleAxisd(0.017, Eigen::Vector3d::UnitY()) *
                                                   Eigen::AngleAxisd(-0.017, Eigen::Vector3d::UnitX())),
                                Eigen::Vector3d(0, 0, 1.9))}) {
    int on_pole = 0;
    for (const Eigen::Vector4d& p : ScanInM(scene, T_ML)) {
      const double d = (p.head<2>() - Eigen::Vector2d(15, 3)).norm();
      if (d > 1.0) continue;
      if (p.z() < 0.05) continue;  // the ground around it
      ++on_pole;
      EXPECT_NEAR(d, 0.1, 1e-6) << p.transpose();
      EXPECT_LE(p.z(), 6.0 + 1e-6);
    }
    // 0.2 m wide at 15.3 m: ~0.75 deg = ~4 azimuth steps, on the beams between 0 and 6 m high.
    EXPECT_GT(on_pole, 4 * 15);
  }
}

/// A straight curb along y = -4 (x from -60 to 60), pavement on its right (y < -4).
World CurbWorld(double height) {
  World w = FlatWorld();
  Curb c;
  c.id = 0;
  c.height = height;
  c.trunk_side = -1;
  for (double x = -60; x <= 60 + 1e-9; x += 0.5) c.points.emplace_back(x, -4, 0);
  w.curbs.push_back(c);
  return w;
}

TEST(LidarScan, ACurbFaceIsAHeightStep) {
  const World w = CurbWorld(0.12);
  LidarOptions o;
  o.range_sigma_m = 0;
  const LidarScene scene(w, {}, 1, o);
  std::vector<double> road, pavement, face;
  for (const Eigen::Vector4d& p : ScanInM(scene, Pose::FromXYZYaw(0, 0, 1.9, 0))) {
    if (std::abs(p.x()) > 15) continue;
    if (p.y() > -3.9 && p.y() < -2) road.push_back(p.z());
    if (p.y() < -4.1 && p.y() > -10) pavement.push_back(p.z());
    if (std::abs(p.y() + 4) < 1e-6) face.push_back(p.z());
  }
  ASSERT_GT(road.size(), 100u);
  ASSERT_GT(pavement.size(), 100u);
  ASSERT_GT(face.size(), 5u);
  for (double z : road) EXPECT_NEAR(z, 0.0, 1e-6);
  for (double z : pavement) EXPECT_NEAR(z, 0.12, 1e-6);
  for (double z : face) {
    EXPECT_GE(z, -1e-6);
    EXPECT_LE(z, 0.12 + 1e-6);
  }
  // Beyond the flat band the pavement ramps down to the terrain: no second step.
  for (const Eigen::Vector4d& p : ScanInM(scene, Pose::FromXYZYaw(0, 0, 1.9, 0))) {
    const double behind = -4 - p.y();
    if (std::abs(p.x()) < 15 && behind > internal::kBandFlat && behind < internal::kBandFlat + internal::kBandRamp && p.z() < 0.5) {
      EXPECT_NEAR(p.z(), 0.12 * (1 - (behind - internal::kBandFlat) / internal::kBandRamp), 1e-6);
    }
  }
}

TEST(LidarScan, ADrivewayLowersTheCurbAndKeepsThePavement) {
  // Two trunk curbs along y = -4 with a 3.5 m gap at x in [-1.75, 1.75].
  World w = FlatWorld();
  for (const auto& [x0, x1] : {std::pair<double, double>{-60, -1.75}, {1.75, 60}}) {
    Curb c;
    c.id = static_cast<int>(w.curbs.size());
    c.height = 0.12;
    c.trunk_side = -1;
    c.s_begin = x0 + 60;
    c.s_end = x1 + 60;
    for (double x = x0; x <= x1 + 1e-9; x += 0.25) c.points.emplace_back(x, -4, 0);
    w.curbs.push_back(c);
  }
  LidarOptions o;
  o.range_sigma_m = 0;
  const LidarScene scene(w, {}, 1, o);
  int behind = 0, ramp = 0;
  for (const Eigen::Vector4d& p : ScanInM(scene, Pose::FromXYZYaw(0, 0, 1.9, 0))) {
    if (std::abs(p.x()) > 1.5 || p.y() > -4.0 - 1e-6 || p.y() < -10) continue;
    const double d = -4 - p.y();  // behind the curb line
    if (d > internal::kDrivewayRamp) {
      ++behind;
      EXPECT_NEAR(p.z(), 0.12, 1e-6) << p.transpose();  // the pavement goes on
    } else {
      ++ramp;
      EXPECT_NEAR(p.z(), 0.02 + 0.10 * d / internal::kDrivewayRamp, 1e-6) << p.transpose();
    }
  }
  EXPECT_GT(behind, 20);
  EXPECT_GT(ramp, 3);
}

TEST(LidarScan, MarkingsAreBrightOnTheDarkRoad) {
  World w = FlatWorld();
  RoadMarking stop;
  stop.kind = "stop_line";
  stop.width = 0.3;
  stop.polyline = {{8, -3, 0}, {8, 3, 0}};
  w.markings.push_back(stop);
  RoadMarking arrow;
  arrow.kind = "arrow";
  arrow.polygon = {{-10, -0.5, 0}, {-6, -0.5, 0}, {-6, 0.5, 0}, {-10, 0.5, 0}};
  w.markings.push_back(arrow);
  LidarOptions o;
  o.intensity_sigma = 0;
  o.range_sigma_m = 0;
  const LidarScene scene(w, {}, 1, o);
  int paint = 0, asphalt = 0;
  for (const Eigen::Vector4d& p : ScanInM(scene, Pose::FromXYZYaw(0, 0, 1.9, 0))) {
    const bool on_stop = std::abs(p.x() - 8) < 0.15 && std::abs(p.y()) < 3;
    const bool on_arrow = p.x() > -10 && p.x() < -6 && std::abs(p.y()) < 0.5;
    if (on_stop || on_arrow) {
      ++paint;
      EXPECT_GT(p.w(), 0.6) << p.transpose();
    } else {
      ++asphalt;
      EXPECT_LT(p.w(), 0.3) << p.transpose();
    }
  }
  EXPECT_GT(paint, 100);
  EXPECT_GT(asphalt, 10000);
}

/// A small city with scans: 16 beams at 0.4 deg every 5 s (fast), 0.3 km, one session.
CityOptions ScanCity(int seed = 5) {
  CityOptions o;
  o.seed = static_cast<std::uint64_t>(seed);
  o.km = 0.3;
  o.sessions = 1;
  LidarOptions l;
  l.beams = 16;
  l.elevation_max_deg = 10;
  l.elevation_min_deg = -20;
  l.azimuth_resolution_deg = 0.4;
  l.scan_rate_hz = 0.2;
  o.noise.lidar = l;
  return o;
}

std::string Bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// name -> contents of the files under dir/sub.
std::map<std::string, std::string> Files(const std::string& dir) {
  std::map<std::string, std::string> out;
  if (!std::filesystem::exists(dir)) return out;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out[std::filesystem::relative(e.path(), dir).string()] = Bytes(e.path().string());
  return out;
}

TEST(LidarSession, ScansAreTheSameWhateverTheThreadCountAndOtherStreamsUnchanged) {
  const std::string dir = LidarTempDir("threads");
  const City city = GenerateCity(ScanCity());
  std::string error;
  SessionSummary one, two;
  ASSERT_TRUE(WriteSession(city, 1, dir + "/t1", &one, &error, 1)) << error;
  ASSERT_TRUE(WriteSession(city, 1, dir + "/t3", &two, &error, 3)) << error;
  EXPECT_GT(one.lidar_scans, 10);
  EXPECT_EQ(one.lidar_scans, two.lidar_scans);
  EXPECT_EQ(one.lidar_points, two.lidar_points);
  const auto a = Files(dir + "/t1/lidar"), b = Files(dir + "/t3/lidar");
  EXPECT_EQ(a.size(), static_cast<std::size_t>(one.lidar_scans));
  EXPECT_TRUE(a == b) << "scans differ between 1 and 3 threads";

  // The scans read back, in L, and another seed gives other scans.
  session::SessionReader reader;
  ASSERT_TRUE(reader.Open(dir + "/t1", &error)) << error;
  ASSERT_EQ(reader.lidar_stamps().size(), a.size());
  LidarScan scan;
  ASSERT_TRUE(reader.ReadLidar(reader.lidar_stamps()[3], &scan, &error)) << error;
  EXPECT_GT(scan.points_L.size(), 5000u);
  const City other = GenerateCity(ScanCity(6));
  ASSERT_TRUE(WriteSession(other, 1, dir + "/other", nullptr, &error, 2)) << error;
  EXPECT_FALSE(Files(dir + "/other/lidar") == a);

  // Everything but the scans is what a session without them has (the LiDAR has its own streams).
  CityOptions plain = ScanCity();
  plain.noise.lidar.reset();
  ASSERT_TRUE(WriteSession(GenerateCity(plain), 1, dir + "/plain", nullptr, &error)) << error;
  for (const char* stream : {"curbs", "keypoints", "ground_truth.tum", "odometry.csv", "gnss.csv"}) {
    const std::string p = std::string("/") + stream;
    if (std::filesystem::is_directory(dir + "/plain" + p))
      EXPECT_TRUE(Files(dir + "/plain" + p) == Files(dir + "/t1" + p)) << stream;
    else
      EXPECT_EQ(Bytes(dir + "/plain" + p), Bytes(dir + "/t1" + p)) << stream;
  }
  EXPECT_FALSE(std::filesystem::exists(dir + "/plain/lidar"));
  std::filesystem::remove_all(dir);
}

TEST(LidarSession, ScansOnlyWithoutCurbsAndTheSettingsInWorldJson) {
  const std::string dir = LidarTempDir("nocurbs");
  CityOptions o = ScanCity();
  o.curbs = false;
  const City city = GenerateCity(o);
  SimSummary summary;
  std::string error;
  ASSERT_TRUE(WriteCity(city, dir, &summary, &error, 2)) << error;
  EXPECT_FALSE(std::filesystem::exists(dir + "/s1/curbs"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/s1/lidar"));
  CityOptions back;
  ASSERT_TRUE(ReadCityOptions(dir + "/world.json", &back, &error)) << error;
  ASSERT_TRUE(back.noise.lidar.has_value());
  EXPECT_EQ(back.noise.lidar->beams, 16);
  EXPECT_EQ(back.noise.lidar->scan_rate_hz, 0.2);
  EXPECT_FALSE(back.curbs);
  // sensors.yaml holds the lidar block, and reads back to the same settings.
  NoiseOptions sensors;
  ASSERT_TRUE(LoadNoiseOptions(dir + "/sensors.yaml", &sensors, &error)) << error;
  ASSERT_TRUE(sensors.lidar.has_value());
  EXPECT_EQ(sensors.lidar->azimuth_resolution_deg, 0.4);
  EXPECT_EQ(sensors.lidar->elevation_min_deg, -20);
  // The world's poles and markings (with the arrows' polygons) are in world.json.
  CityOptions larger;
  larger.km = 1.5;
  larger.sessions = 1;
  ASSERT_TRUE(WriteWorldJson(GenerateCity(larger), dir + "/larger.json", &error)) << error;
  std::ifstream in(dir + "/larger.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  std::set<std::string> pole_kinds, marking_kinds;
  for (const auto& p : j["poles"]) pole_kinds.insert(p["kind"].get<std::string>());
  for (const auto& m : j["markings"]) {
    marking_kinds.insert(m["kind"].get<std::string>());
    if (m["kind"] == "arrow") {
      EXPECT_EQ(m["polygon"].size(), 7u);
    }
  }
  for (const char* k : {"street_light", "sign", "traffic_light", "bollard", "tree_trunk"}) EXPECT_TRUE(pole_kinds.count(k)) << k;
  for (const char* k : {"dash", "edge_line", "crosswalk_bar", "arrow", "stop_line"})
    EXPECT_TRUE(marking_kinds.count(k)) << k;
  // A world.json of a city made without scans has no lidar settings: none are read.
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  CityOptions plain;
  plain.km = 0.3;
  plain.sessions = 1;
  ASSERT_TRUE(WriteWorldJson(GenerateCity(plain), dir + "/world.json", &error)) << error;
  ASSERT_TRUE(ReadCityOptions(dir + "/world.json", &back, &error)) << error;
  EXPECT_FALSE(back.noise.lidar.has_value());
  EXPECT_TRUE(back.curbs);
  std::filesystem::remove_all(dir);
}

TEST(WorldJson, PolesAndMarkingsReadBackAndOlderFilesStillRead) {
  const std::string dir = LidarTempDir("poles");
  CityOptions o;
  o.km = 1.5;
  o.sessions = 1;
  const City city = GenerateCity(o);
  std::string error;
  ASSERT_TRUE(WriteWorldJson(city, dir + "/world.json", &error)) << error;
  std::vector<Pole> poles;
  std::vector<RoadMarking> markings;
  ASSERT_TRUE(ReadWorldPolesAndMarkings(dir + "/world.json", &poles, &markings, &error)) << error;
  ASSERT_EQ(poles.size(), city.world.poles.size());
  ASSERT_EQ(markings.size(), city.world.markings.size());
  for (std::size_t i = 0; i < poles.size(); ++i) {
    EXPECT_EQ(poles[i].kind, city.world.poles[i].kind);
    EXPECT_LT((poles[i].base - city.world.poles[i].base).norm(), 1e-4);
    EXPECT_NEAR(poles[i].radius, city.world.poles[i].radius, 1e-9);
  }
  for (std::size_t i = 0; i < markings.size(); ++i) {
    EXPECT_EQ(markings[i].kind, city.world.markings[i].kind);
    EXPECT_EQ(markings[i].polyline.size(), city.world.markings[i].polyline.size());
    EXPECT_EQ(markings[i].polygon.size(), city.world.markings[i].polygon.size());
  }
  // A file as written before issue 14: only lights and signs, dashes and stop lines, no polygons.
  std::ifstream in(dir + "/world.json");
  nlohmann::json j = nlohmann::json::parse(in);
  nlohmann::json old_poles = nlohmann::json::array(), old_markings = nlohmann::json::array();
  for (const auto& p : j["poles"])
    if (p["kind"] == "street_light" || p["kind"] == "sign") old_poles.push_back(p);
  for (auto m : j["markings"])
    if (m["kind"] == "dash" || m["kind"] == "stop_line") old_markings.push_back(m);
  j["poles"] = old_poles;
  j["markings"] = old_markings;
  std::ofstream(dir + "/old.json") << j.dump();
  ASSERT_TRUE(ReadWorldPolesAndMarkings(dir + "/old.json", &poles, &markings, &error)) << error;
  EXPECT_EQ(poles.size(), old_poles.size());
  EXPECT_EQ(markings.size(), old_markings.size());
  CityOptions back;
  EXPECT_TRUE(ReadCityOptions(dir + "/old.json", &back, &error)) << error;
  // Broken entries are refused with the list and index.
  j["poles"][1].erase("base");
  std::ofstream(dir + "/bad.json") << j.dump();
  EXPECT_FALSE(ReadWorldPolesAndMarkings(dir + "/bad.json", &poles, &markings, &error));
  EXPECT_NE(error.find("bad.json: poles[1]: 'base'"), std::string::npos) << error;
  std::ofstream(dir + "/bad.json") << "{\"format\": \"other\"}";
  EXPECT_FALSE(ReadWorldPolesAndMarkings(dir + "/bad.json", &poles, &markings, &error));
  EXPECT_NE(error.find("not a mozard-sim-world"), std::string::npos) << error;
  std::filesystem::remove_all(dir);
}

TEST(LidarSettings, PresetsFilesAndBrokenKeysRefusedWithFileAndLine) {
  const std::string dir = LidarTempDir("settings");
  LidarOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  EXPECT_EQ(o.RaysPerScan(), 64 * 2083);
  ASSERT_TRUE(LoadLidarOptions("vlp32", &o, &error)) << error;
  EXPECT_EQ(o.beams, 32);
  EXPECT_EQ(o.elevation_max_deg, 15);
  EXPECT_TRUE(o.IsValid(&error)) << error;
  // A file: a preset, then overrides.
  std::ofstream(dir + "/l.yaml") << "preset: vlp32\nmax_range_m: 80\nscan_rate_hz: 5\n";
  LidarOptions f;
  ASSERT_TRUE(LoadLidarOptions(dir + "/l.yaml", &f, &error)) << error;
  EXPECT_EQ(f.beams, 32);
  EXPECT_EQ(f.max_range_m, 80);
  EXPECT_EQ(f.EveryLidarTicks(), 2);

  auto refused = [&](const std::string& text, const std::string& key, const std::string& line) {
    std::ofstream(dir + "/bad.yaml") << text;
    LidarOptions untouched;
    std::string why;
    EXPECT_FALSE(LoadLidarOptions(dir + "/bad.yaml", &untouched, &why)) << text;
    EXPECT_NE(why.find(key), std::string::npos) << why;
    EXPECT_NE(why.find("bad.yaml:" + line), std::string::npos) << why;
    EXPECT_EQ(untouched.beams, 64) << "a refused file changes nothing";
  };
  refused("beams: 32\nbeam_count: 3\n", "beam_count", "2");            // unknown key
  refused("max_range_m: 50\nbeams: 0\n", "beams", "2");                // out of range
  refused("scan_rate_hz: 3\n", "scan_rate_hz", "1");                   // not 10 / n
  refused("preset: hdl32\n", "preset", "1");                           // unknown preset
  refused("range_sigma_m: lots\n", "range_sigma_m", "1");              // not a number
  refused("lidar:\n  beams: 32\n  elevation_min_deg: 5\n", "elevation_min_deg", "3");  // min above max
  EXPECT_FALSE(LoadLidarOptions(dir + "/missing.yaml", &o, &error));
  EXPECT_NE(error.find("missing.yaml"), std::string::npos) << error;

  // The lidar: block of a --sensors file, likewise.
  std::ofstream(dir + "/sensors.yaml") << "curb_sigma_m: 0.05\nlidar:\n  preset: vlp32\n  azimuth_resolution: 0.2\n";
  NoiseOptions noise;
  EXPECT_FALSE(LoadNoiseOptions(dir + "/sensors.yaml", &noise, &error));
  EXPECT_NE(error.find("sensors.yaml:4"), std::string::npos) << error;
  EXPECT_NE(error.find("lidar.azimuth_resolution"), std::string::npos) << error;
  EXPECT_FALSE(noise.lidar.has_value());
  std::ofstream(dir + "/sensors.yaml") << "curb_sigma_m: 0.05\nlidar:\n  preset: vlp32\n  dropout_probability: 0.02\n";
  ASSERT_TRUE(LoadNoiseOptions(dir + "/sensors.yaml", &noise, &error)) << error;
  ASSERT_TRUE(noise.lidar.has_value());
  EXPECT_EQ(noise.lidar->beams, 32);
  EXPECT_EQ(noise.lidar->dropout_probability, 0.02);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mozard::sim
