// The occupancy layer: scans -> per-tile blobs -> merged grids; corrupt blobs refused with a
// message (never a crash); the layer through a real map file (R*Tree, remove-session, plugin).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <tuple>
#include <cstdlib>
#include <sys/wait.h>
#include <unistd.h>
#include <sstream>

#include "mozard/core/config.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/occupancy/occupancy_layer.h"
#include "mozard/occupancy/stale_tiles.h"
#include "mozard/occupancy/visibility.h"
#include "scene.h"

namespace mozard::occupancy {
namespace {

namespace fs = std::filesystem;
using testing::Box;
using testing::Drive;

// A building 10 m left of the road, 20 m long, 8 m high; behind it (50 m from the road) a tall
// backdrop, so that rays through where the building was still return (the sky does not).
const Box kBuilding{Eigen::Vector3d(10, 10, 0), Eigen::Vector3d(30, 20, 8)};
const Box kBackdrop{Eigen::Vector3d(-100, 50, 0), Eigen::Vector3d(300, 52, 60)};

OccupancyGrid::Cell CellAt(const std::map<TileKey2, std::shared_ptr<const OccupancyGrid>>& tiles,
                           const Eigen::Vector3d& p, double r = 0.3, double tile = 100) {
  const std::int64_t i = static_cast<std::int64_t>(std::floor(p.x() / r));
  const std::int64_t j = static_cast<std::int64_t>(std::floor(p.y() / r));
  const auto it = tiles.find(TileOfVoxel(i, j, r, tile));
  if (it == tiles.end()) return OccupancyGrid::kUnknown;
  return it->second->At(i, j, static_cast<std::int64_t>(std::floor(p.z() / r)));
}

std::vector<GenericElement> BuildNow(const std::vector<Box>& boxes, SessionId session, OccupancyBuildSummary* s,
                                     double x0, double x1, VertexId vertex);

// The blobs of a drive from x0 to x1 (built once per scene: integrating scans takes seconds).
std::vector<GenericElement> Build(const std::vector<Box>& boxes, SessionId session, OccupancyBuildSummary* s = nullptr,
                                  double x0 = 0, double x1 = 40, VertexId vertex = VertexId(1)) {
  static std::map<std::tuple<std::size_t, double, double>, std::pair<std::vector<GenericElement>, OccupancyBuildSummary>>
      memo;
  const auto key = std::make_tuple(boxes.size(), x0, x1);  // the scenes here differ in their box count
  auto it = memo.find(key);
  if (it == memo.end()) {
    OccupancyBuildSummary summary;
    auto blobs = BuildNow(boxes, SessionId(1), &summary, x0, x1, VertexId(1));
    it = memo.emplace(key, std::make_pair(blobs, summary)).first;
  }
  std::vector<GenericElement> out = it->second.first;
  for (GenericElement& e : out) e.session = session, e.source_vertex = vertex;
  if (s) *s = it->second.second;
  return out;
}

std::vector<GenericElement> BuildNow(const std::vector<Box>& boxes, SessionId session, OccupancyBuildSummary* s,
                                     double x0, double x1, VertexId vertex) {
  std::vector<GenericElement> blobs;
  std::string error;
  std::vector<Box> scene = boxes;
  scene.push_back(kBackdrop);
  EXPECT_TRUE(BuildOccupancyBlobs(Drive(x0, x1, scene), OccupancyOptions(), session, vertex, &blobs, s, &error))
      << error;
  return blobs;
}

TEST(OccupancyLayer, WallIsOccupiedTheWayToItFreeBehindItUnknown) {
  OccupancyBuildSummary s;
  const auto blobs = Build({kBuilding}, SessionId(1), &s);
  ASSERT_FALSE(blobs.empty());
  EXPECT_EQ(s.scans_used, 11u);
  EXPECT_EQ(s.tiles, blobs.size());
  std::vector<std::string> problems;
  const auto tiles = DecodeTiles(blobs, &problems);
  EXPECT_TRUE(problems.empty());
  EXPECT_EQ(CellAt(tiles, {20.1, 10.05, 3.1}), OccupancyGrid::kOccupied);  // the facade
  EXPECT_EQ(CellAt(tiles, {20.1, 5.0, 3.1}), OccupancyGrid::kFree);       // the street in front
  EXPECT_EQ(CellAt(tiles, {20.1, 15.0, 3.1}), OccupancyGrid::kUnknown);   // inside the building
  int ground = 0;  // the road (z = 0) where the rings meet it: not stored (min_height_m -1.4)
  for (double y = -6; y <= -4; y += 0.3)
    for (double z : {-0.1, 0.1}) ground += CellAt(tiles, {20.1, y, z}) == OccupancyGrid::kOccupied;
  EXPECT_EQ(ground, 0);
  for (const GenericElement& e : blobs) {
    EXPECT_EQ(e.layer, kOccupancyLayer);
    EXPECT_TRUE((e.box_min.array() < e.box_max.array()).all());
  }
  std::size_t occupied = 0;
  for (const GenericElement& e : blobs) {
    BlobInfo info;
    std::string error;
    ASSERT_TRUE(InspectBlob(e, &info, &error)) << error;
    EXPECT_DOUBLE_EQ(info.resolution_m, 0.3);
    occupied += info.occupied_leaves;
  }
  EXPECT_GT(occupied, 0u);
}

TEST(OccupancyLayer, SplitsAtTileBordersWithoutLosingCells) {
  // A drive across x = 100: two tiles; the facade on both sides of the border is occupied.
  const Box long_building{Eigen::Vector3d(80, 10, 0), Eigen::Vector3d(120, 20, 8)};
  const auto blobs = Build({long_building}, SessionId(1), nullptr, 80, 120);
  const auto tiles = DecodeTiles(blobs, nullptr);
  EXPECT_GE(tiles.size(), 2u);
  for (double x : {99.5, 99.95, 100.05, 100.5})
    EXPECT_EQ(CellAt(tiles, {x, 10.05, 3.1}), OccupancyGrid::kOccupied) << x;
  // Each blob's box holds its tile's cells only (with half a cell of slack).
  for (const GenericElement& e : blobs) EXPECT_LE(e.box_max.x() - e.box_min.x(), 100.0 + 0.3 + 0.05);
}

TEST(OccupancyLayer, SessionsMergeByMajority) {
  const auto with = Build({kBuilding}, SessionId(1));
  const auto without = Build({}, SessionId(2));
  auto both = with;
  both.insert(both.end(), without.begin(), without.end());
  auto two_with = both;
  for (GenericElement e : Build({kBuilding}, SessionId(3))) two_with.push_back(e);
  for (std::size_t i = 0; i < two_with.size(); ++i) two_with[i].id = ElementId(static_cast<std::int64_t>(i + 1));
  for (std::size_t i = 0; i < both.size(); ++i) both[i].id = ElementId(static_cast<std::int64_t>(i + 1));
  const Eigen::Vector3d facade(20.1, 10.05, 3.1);
  EXPECT_EQ(CellAt(DecodeTiles(without, nullptr), facade), OccupancyGrid::kFree);      // seen through
  EXPECT_EQ(CellAt(DecodeTiles(both, nullptr), facade), OccupancyGrid::kUnknown);      // one each way
  EXPECT_EQ(CellAt(DecodeTiles(two_with, nullptr), facade), OccupancyGrid::kOccupied);  // two to one
}

TEST(OccupancyLayer, CorruptBlobsAreRefusedWithAMessageAndSkipped) {
  auto blobs = Build({kBuilding}, SessionId(1));
  ASSERT_FALSE(blobs.empty());
  for (std::size_t i = 0; i < blobs.size(); ++i) blobs[i].id = ElementId(static_cast<std::int64_t>(i + 10));
  const GenericElement good = blobs[0];
  std::string error;
  GenericElement e = good;
  e.data.resize(30);
  EXPECT_FALSE(InspectBlob(e, nullptr, &error));
  EXPECT_NE(error.find("shorter than the 72-byte header"), std::string::npos) << error;
  e = good;
  e.data[0] = 'X';
  EXPECT_FALSE(InspectBlob(e, nullptr, &error));
  EXPECT_NE(error.find("no MZOC magic"), std::string::npos) << error;
  e = good;
  e.data[4] = 7;
  EXPECT_FALSE(InspectBlob(e, nullptr, &error));
  EXPECT_NE(error.find("blob version 7"), std::string::npos) << error;
  e = good;
  e.data.resize(e.data.size() - 5);
  EXPECT_FALSE(InspectBlob(e, nullptr, &error));
  EXPECT_NE(error.find("compressed tree is corrupt"), std::string::npos) << error;
  EXPECT_NE(error.find("occupancy element 10 (session 1)"), std::string::npos) << error;
  e = good;
  e.data[68] ^= 0x5a;  // the checksum
  EXPECT_FALSE(InspectBlob(e, nullptr, &error));
  EXPECT_NE(error.find("checksum mismatch"), std::string::npos) << error;
  // Random damage anywhere: refused or decoded, never a crash.
  std::mt19937 rng(5);
  std::size_t refused = 0;
  for (int trial = 0; trial < 300; ++trial) {
    e = good;
    const int flips = 1 + trial % 4;
    for (int f = 0; f < flips; ++f) e.data[rng() % e.data.size()] ^= static_cast<std::uint8_t>(1 + rng() % 255);
    if (!InspectBlob(e, nullptr, &error)) {
      ++refused;
      EXPECT_FALSE(error.empty());
    }
  }
  EXPECT_GT(refused, 250u);
  // A reader skips the corrupt blob and keeps the others.
  auto mixed = blobs;
  mixed[0].data.resize(100);
  std::vector<std::string> problems;
  const auto tiles = DecodeTiles(mixed, &problems);
  ASSERT_EQ(problems.size(), 1u);
  EXPECT_NE(problems[0].find("occupancy element 10"), std::string::npos) << problems[0];
  EXPECT_EQ(tiles.size(), blobs.size() - 1);  // one session: one blob per tile
}

TEST(OccupancyLayer, OptionsAreValidated) {
  OccupancyOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error));
  o.resolution_m = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("resolution_m"), std::string::npos);
  o = OccupancyOptions();
  o.min_height_m = 5, o.max_height_m = 1;
  EXPECT_FALSE(o.IsValid(&error));
  std::vector<GenericElement> blobs;
  o = OccupancyOptions();
  o.tile_m = -1;
  EXPECT_FALSE(BuildOccupancyBlobs({}, o, SessionId(1), VertexId(1), &blobs, nullptr, &error));
  EXPECT_NE(error.find("tile_m"), std::string::npos) << error;
}

TEST(OccupancyLayer, ExportsBtAndPly) {
  const auto blobs = Build({kBuilding}, SessionId(1));
  const std::string dir = fs::temp_directory_path() / ("occupancy_export_" + std::to_string(getpid()));
  fs::create_directories(dir);
  OccupancyExportSummary s;
  std::string error;
  ASSERT_TRUE(ExportOccupancy(blobs, dir + "/o.bt", true, &s, nullptr, &error)) << error;
  EXPECT_GT(s.occupied_voxels, 1000u);
  std::ifstream bt(dir + "/o.bt");
  std::string first;
  std::getline(bt, first);
  EXPECT_EQ(first, "# Octomap OcTree binary file");
  ASSERT_TRUE(ExportOccupancy(blobs, dir + "/o.ply", false, &s, nullptr, &error)) << error;
  EXPECT_EQ(fs::file_size(dir + "/o.ply") > 12 * s.occupied_voxels, true);
  EXPECT_FALSE(ExportOccupancy(blobs, dir + "/missing/o.ply", false, &s, nullptr, &error));
  EXPECT_NE(error.find("cannot open"), std::string::npos) << error;
  fs::remove_all(dir);
}

TEST(OccupancyLayer, ThroughAMapFileRemoveSessionRemovesExactlyItsEvidence) {
  const std::string dir = fs::temp_directory_path() / ("occupancy_map_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string path = dir + "/m.mzmap";
  mapdb::MapStore store;
  std::string error;
  ASSERT_TRUE(store.Create(path, mapdb::MapCreateOptions{}, &error)) << error;
  SessionId ids[2];
  for (int k = 0; k < 2; ++k) {
    mapdb::SessionWriter w(&store);
    std::vector<MapVertex> vertices(1);
    vertices[0].stamp = Stamp(1000 + k);
    vertices[0].T_MB = Pose::FromXYZYaw(0, 0, 0, 0);
    std::vector<VertexId> vertex_ids;
    mapdb::SessionRecord record;
    record.name = "s" + std::to_string(k + 1);
    record.date = "2026-12-21";
    ASSERT_TRUE(w.AddSession(record, vertices, &ids[k], &vertex_ids, &error))
        << error;
    for (const GenericElement& e :
         Build(k == 0 ? std::vector<Box>{kBuilding} : std::vector<Box>{}, ids[k], nullptr, 0, 40, vertex_ids[0]))
      w.AddGeneric(e);
    ASSERT_TRUE(w.Commit(&error)) << error;
  }
  auto query = [&](std::vector<GenericElement>* out) {
    mapdb::ElementQuery q;
    q.disc = Disc{20, 10, 5};
    q.layers = {kOccupancyLayer};
    mapdb::QueryResult r;
    ASSERT_TRUE(store.Query(q, &r, &error)) << error;
    *out = r.generic;
  };
  std::vector<GenericElement> found;
  query(&found);
  EXPECT_EQ(found.size(), 2u);  // one blob of each session meets the disc
  const Eigen::Vector3d facade(20.1, 10.05, 3.1);
  EXPECT_EQ(CellAt(DecodeTiles(found, nullptr), facade), OccupancyGrid::kUnknown);
  ASSERT_TRUE(store.RemoveSession(ids[1], &error)) << error;
  query(&found);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_EQ(found[0].session, ids[0]);
  EXPECT_EQ(CellAt(DecodeTiles(found, nullptr), facade), OccupancyGrid::kOccupied);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mozard::occupancy

namespace mozard::occupancy {
namespace {

// A map access serving generic elements from memory (a box meets a disc like the store's R*Tree).
class BlobMap : public plugin::MapAccess {
 public:
  explicit BlobMap(std::vector<GenericElement> blobs) : blobs_(std::move(blobs)) {}
  std::vector<MapVertex> Vertices(const Disc&) const override { return {}; }
  std::vector<CurbSpline> CurbSplines(const Disc&) const override { return {}; }
  std::vector<CurbPoints> CurbPointSets(const Disc&) const override { return {}; }
  std::vector<VisualLandmark> Landmarks(const Disc&) const override { return {}; }
  std::vector<GenericElement> Generic(const std::string& layer, const Disc& d) const override {
    std::vector<GenericElement> out;
    for (const GenericElement& e : blobs_) {
      const double dx = std::max({e.box_min.x() - d.x, 0.0, d.x - e.box_max.x()});
      const double dy = std::max({e.box_min.y() - d.y, 0.0, d.y - e.box_max.y()});
      if (e.layer == layer && dx * dx + dy * dy <= d.radius * d.radius) out.push_back(e);
    }
    return out;
  }
  bool GetGeoReference(GeoReference*) const override { return false; }
  std::vector<GenericElement> blobs_;
};

std::vector<GenericElement> Numbered(std::vector<GenericElement> blobs) {
  for (std::size_t i = 0; i < blobs.size(); ++i) blobs[i].id = ElementId(static_cast<std::int64_t>(i + 1));
  return blobs;
}

const Eigen::Vector3d kSensor(20, 0, 1.8);
const std::vector<Eigen::Vector3d> kPoints = {
    {20, 30, 3.0},   // behind the building
    {20, 10.0, 3.0},  // on its facade
    {5, 6, 1.0},      // in the open street
};

TEST(OccupancyVisibility, AWallBetweenSensorAndLandmarkHidesIt) {
  const BlobMap map(Numbered(Build({kBuilding}, SessionId(1))));
  OccupancyVisibility v;
  std::vector<std::uint8_t> visible;
  v.Visible(map, kSensor, kPoints, &visible);
  EXPECT_EQ(visible, (std::vector<std::uint8_t>{0, 1, 1}));
  // The same frame again: answered from the per-frame cache.
  v.Visible(map, kSensor, kPoints, &visible);
  EXPECT_EQ(visible, (std::vector<std::uint8_t>{0, 1, 1}));
  EXPECT_EQ(v.stats().frame_cache_hits, 3u);
  EXPECT_EQ(v.stats().tiles_fetched, v.stats().tiles_cached);
  // Through the map access wrapper a plugin sees.
  const OccupancyMapAccess access(&map);
  const plugin::MapAccess& as_plugin_sees = access;
  as_plugin_sees.Visible(kSensor, kPoints, &visible);
  EXPECT_EQ(visible, (std::vector<std::uint8_t>{0, 1, 1}));
  EXPECT_EQ(access.stats().hidden, 1u);
}

TEST(OccupancyVisibility, WithoutTheWallNothingHidesIt) {
  const BlobMap map(Numbered(Build({}, SessionId(1))));
  OccupancyVisibility v;
  std::vector<std::uint8_t> visible;
  v.Visible(map, kSensor, kPoints, &visible);
  EXPECT_EQ(visible, (std::vector<std::uint8_t>{1, 1, 1}));
  v.VisibleUncached(map, kSensor, kPoints, &visible);
  EXPECT_EQ(visible, (std::vector<std::uint8_t>{1, 1, 1}));
}

TEST(OccupancyVisibility, NoLayerOrCorruptBlobsMeanVisible) {
  const BlobMap empty({});
  OccupancyVisibility v;
  std::vector<std::uint8_t> visible;
  v.Visible(empty, kSensor, kPoints, &visible);
  EXPECT_EQ(visible, (std::vector<std::uint8_t>{1, 1, 1}));
  // The default of the contract, for hosts without the service.
  class Plain : public BlobMap {
   public:
    Plain() : BlobMap({}) {}
  } plain;
  const plugin::MapAccess& base = plain;
  base.Visible(kSensor, kPoints, &visible);
  EXPECT_EQ(visible, (std::vector<std::uint8_t>{1, 1, 1}));
  auto blobs = Numbered(Build({kBuilding}, SessionId(1)));
  for (GenericElement& e : blobs) e.data[e.data.size() / 2] ^= 0xff;
  const BlobMap corrupt(blobs);
  OccupancyVisibility w;
  w.Visible(corrupt, kSensor, kPoints, &visible);
  EXPECT_EQ(visible, (std::vector<std::uint8_t>{1, 1, 1}));
  EXPECT_FALSE(w.problems().empty());
}

}  // namespace
}  // namespace mozard::occupancy

namespace mozard::occupancy {
namespace {

// What `mozard replay --stale-tiles` and mozardd's /v1/map/stale_tiles serve: the tiles fetched
// through the map access (as the tile cache serves them), the list as JSON with the stamps.
TEST(StaleTiles, ThroughTheMapAccessTheJsonListNamesTheStaleTileWithItsStamps) {
  OccupancyOptions build;
  build.tile_m = 50;
  const Box a{Eigen::Vector3d(10, 10, 0), Eigen::Vector3d(30, 20, 8)};
  const Box b{Eigen::Vector3d(60, 10, 0), Eigen::Vector3d(80, 20, 8)};
  std::vector<GenericElement> blobs;
  std::string error;
  ASSERT_TRUE(BuildOccupancyBlobs(Drive(0, 90, {a, b, kBackdrop}), build, SessionId(1), VertexId(1), &blobs, nullptr,
                                  &error))
      << error;
  const BlobMap map(Numbered(blobs));
  StaleTileDetector detector{OccupancyOptions(), StaleTileOptions()};  // 100 m tiles: the map's win
  std::int64_t stamp = 1000000000;
  for (ScanInMap scan : Drive(0, 90, {b, kBackdrop})) {
    scan.stamp = Stamp(stamp += 100000000);
    detector.AddScan(scan, map, 2);
  }
  EXPECT_EQ(detector.scans(), 23u);
  ASSERT_FALSE(detector.problems().empty());  // the tile edge the detector was set up with
  EXPECT_NE(detector.problems()[0].find("taking the map's"), std::string::npos) << detector.problems()[0];
  const auto stale = detector.Stale();
  ASSERT_EQ(stale.size(), 1u);
  EXPECT_EQ(stale[0].tile, (TileKey2{0, 0}));
  EXPECT_GT(stale[0].seen_through_share, 0.2);
  EXPECT_GE(stale[0].first_stamp.ns, 1100000000);
  EXPECT_LE(stale[0].last_stamp.ns, stamp);
  EXPECT_LT(stale[0].first_stamp.ns, stale[0].last_stamp.ns);
  const std::string json = detector.ListJson();
  EXPECT_NE(json.find("\"tile\":[0,0],\"box\":[0,0,50,50]"), std::string::npos) << json;
  EXPECT_EQ(json.find("\"tile\":[1,0]"), std::string::npos) << json;  // B's tile, unchanged
  EXPECT_NE(json.find("\"scans\":23"), std::string::npos) << json;
  const std::string path = fs::temp_directory_path() / ("stale_" + std::to_string(getpid()) + ".json");
  ASSERT_TRUE(detector.WriteList(path, &error)) << error;
  std::ifstream in(path);
  std::string written;
  std::getline(in, written);
  EXPECT_EQ(written, json);
  fs::remove(path);
  // A map without the layer: nothing observed, nothing listed.
  StaleTileDetector none{OccupancyOptions(), StaleTileOptions()};
  none.AddScan(Drive(0, 0, {b})[0], BlobMap({}));
  EXPECT_TRUE(none.Tiles().empty());
  EXPECT_NE(none.ListJson().find("\"stale\":[]"), std::string::npos);
}

TEST(StaleTiles, ABuildingRemovedMakesItsTileStaleAnUntouchedTileIsNotListed) {
  // 50 m tiles: building A in tile 0 is gone by the second drive, building B in tile 1 stays.
  OccupancyOptions build;
  build.tile_m = 50;
  const Box a{Eigen::Vector3d(10, 10, 0), Eigen::Vector3d(30, 20, 8)};
  const Box b{Eigen::Vector3d(60, 10, 0), Eigen::Vector3d(80, 20, 8)};
  std::vector<GenericElement> blobs;
  std::string error;
  ASSERT_TRUE(BuildOccupancyBlobs(Drive(0, 90, {a, b, kBackdrop}), build, SessionId(1), VertexId(1), &blobs, nullptr,
                                  &error))
      << error;
  const auto tiles = DecodeTiles(Numbered(blobs), nullptr);
  StaleTileDetector detector(build, StaleTileOptions());
  for (const ScanInMap& scan : Drive(0, 90, {b, kBackdrop})) detector.AddScan(scan, tiles);
  const std::vector<TileChange> all = detector.Tiles();
  const std::vector<TileChange> stale = detector.Stale();
  ASSERT_EQ(stale.size(), 1u);
  EXPECT_EQ(stale[0].tile, (TileKey2{0, 0}));
  EXPECT_NE(stale[0].reason.find("seen through"), std::string::npos) << stale[0].reason;
  bool saw_b = false;
  for (const TileChange& c : all) {
    if (c.tile == TileKey2{1, 0}) {
      saw_b = true;
      EXPECT_FALSE(c.stale) << c.reason;
      EXPECT_GT(c.confirmed_occupied_m3, 1.0);
    }
  }
  EXPECT_TRUE(saw_b);
  const std::string path = fs::temp_directory_path() / ("stale_" + std::to_string(getpid()) + ".csv");
  ASSERT_TRUE(detector.WriteList(path, &error)) << error;
  std::ifstream in(path);
  std::string header, line, extra;
  std::getline(in, header);
  std::getline(in, line);
  EXPECT_EQ(line.rfind("0,0,0,0,50,50,", 0), 0u) << line;
  EXPECT_FALSE(std::getline(in, extra));
  fs::remove(path);
  EXPECT_FALSE(detector.WriteList("/nonexistent/dir/list.csv", &error));
  EXPECT_NE(error.find("cannot open"), std::string::npos);
}

TEST(StaleTiles, AHoardingAlongASiteIsListedARowOfNewlyParkedCarsIsNot) {
  // 50 m tiles. Tile 0: a 40 m hoarding (0.1 m thick, 2.2 m high) put up 6 m beside the road
  // after mapping; tile 1: five cars (4.5 x 1.8 x 1.5 m, every 6.5 m) parked where the mapping
  // drive saw the street empty. Both are new solid in the map's free space; only the hoarding
  // is longer than any vehicle.
  OccupancyOptions build;
  build.tile_m = 50;
  const Box facade_a{Eigen::Vector3d(2, 10, 0), Eigen::Vector3d(48, 20, 10)};
  const Box facade_b{Eigen::Vector3d(52, 10, 0), Eigen::Vector3d(98, 20, 10)};
  std::vector<GenericElement> blobs;
  std::string error;
  ASSERT_TRUE(BuildOccupancyBlobs(Drive(0, 100, {facade_a, facade_b, kBackdrop}), build, SessionId(1), VertexId(1),
                                  &blobs, nullptr, &error))
      << error;
  const auto tiles = DecodeTiles(Numbered(blobs), nullptr);
  std::vector<Box> later = {facade_a, facade_b, kBackdrop,
                            Box{Eigen::Vector3d(5, 6, 0), Eigen::Vector3d(45, 6.1, 2.2)}};
  for (int k = 0; k < 5; ++k) {
    const double x = 60 + 6.5 * k;
    later.push_back(Box{Eigen::Vector3d(x, 3, 0), Eigen::Vector3d(x + 4.5, 4.8, 1.5)});
  }
  StaleTileDetector detector(build, StaleTileOptions());
  for (const ScanInMap& scan : Drive(0, 100, later)) detector.AddScan(scan, tiles);
  bool saw_cars = false;
  for (const TileChange& c : detector.Tiles()) {
    if (c.tile == TileKey2{0, 0}) {
      EXPECT_TRUE(c.stale);
      EXPECT_NE(c.reason.find("in a piece"), std::string::npos) << c.reason;
      EXPECT_GT(c.new_extent_m, 35.0) << c.reason;
      EXPECT_LT(c.seen_through_share, 0.2) << "the facades are still there";
    }
    if (c.tile == TileKey2{1, 0}) {
      saw_cars = true;
      EXPECT_FALSE(c.stale) << c.reason;
      EXPECT_GT(c.new_occupied_m3, 5.0) << "the cars are new solid";
      EXPECT_LT(c.new_extent_m, 6.0) << "each car is its own piece";
      EXPECT_LT(c.seen_through_extent_m, 20.0) << c.reason;
    }
  }
  EXPECT_TRUE(saw_cars);
  StaleTileOptions bad;
  bad.min_piece_extent_m = 0;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("min_piece_extent_m"), std::string::npos) << error;
  bad = StaleTileOptions();
  bad.piece_gap_m = -1;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("piece_gap_m"), std::string::npos) << error;
}

TEST(StaleTiles, TheSameWorldAgainIsNotStale) {
  OccupancyOptions build;
  build.tile_m = 50;
  const Box a{Eigen::Vector3d(10, 10, 0), Eigen::Vector3d(30, 20, 8)};
  std::vector<GenericElement> blobs;
  std::string error;
  ASSERT_TRUE(BuildOccupancyBlobs(Drive(0, 40, {a, kBackdrop}), build, SessionId(1), VertexId(1), &blobs, nullptr,
                                  &error));
  const auto tiles = DecodeTiles(Numbered(blobs), nullptr);
  StaleTileDetector detector(build, StaleTileOptions());
  // Scans taken 2 m beside the mapping drive's positions: the same world seen from elsewhere.
  for (double x = 2; x <= 38; x += 4) detector.AddScan(testing::CastScan(Eigen::Vector3d(x, 0.5, 1.8), {a, kBackdrop}), tiles);
  for (const TileChange& c : detector.Tiles()) EXPECT_FALSE(c.stale) << c.tile.ix << "," << c.tile.iy << ": " << c.reason;
  EXPECT_FALSE(detector.Tiles().empty());
}

}  // namespace
}  // namespace mozard::occupancy

namespace mozard::occupancy {
namespace {

// `mozard replay --stale-tiles` through the real binary: a map without the layer is refused
// before anything runs, with a message that says what to do; with the layer the replay goes on
// (here to the missing session, which it names).
TEST(OccupancyCli, ReplayStaleTilesNeedsTheOccupancyLayerAndSaysSo) {
  const fs::path dir = fs::temp_directory_path() / ("occupancy_cli_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  auto run = [&](const std::string& map, std::string* err) {
    const std::string e = (dir / "stderr.txt").string();
    const std::string cmd = std::string(MOZARD_BIN) + " replay --map " + map + " --session " +
                            (dir / "no_session").string() + " --stale-tiles " + (dir / "stale.csv").string() +
                            " >/dev/null 2>" + e;
    const int status = std::system(cmd.c_str());
    std::ifstream in(e);
    std::stringstream text;
    text << in.rdbuf();
    *err = text.str();
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  };
  std::string error, err;
  const std::string plain = (dir / "plain.mzmap").string();
  {
    mapdb::MapStore store;
    ASSERT_TRUE(store.Create(plain, mapdb::MapCreateOptions{}, &error)) << error;
  }
  EXPECT_EQ(run(plain, &err), 3) << err;
  EXPECT_NE(err.find("has no occupancy layer"), std::string::npos) << err;
  EXPECT_NE(err.find("--plugins occupancy"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(dir / "stale.csv"));

  const std::string with = (dir / "with.mzmap").string();
  {
    mapdb::MapStore store;
    ASSERT_TRUE(store.Create(with, mapdb::MapCreateOptions{}, &error)) << error;
    mapdb::SessionWriter w(&store);
    std::vector<MapVertex> vertices(1);
    vertices[0].stamp = Stamp(1000);
    vertices[0].T_MB = Pose::FromXYZYaw(0, 0, 0, 0);
    SessionId id;
    std::vector<VertexId> vertex_ids;
    mapdb::SessionRecord record;
    record.name = "s1";
    record.date = "2026-12-21";
    ASSERT_TRUE(w.AddSession(record, vertices, &id, &vertex_ids, &error)) << error;
    for (const GenericElement& e : Build({kBuilding}, id, nullptr, 0, 40, vertex_ids[0])) w.AddGeneric(e);
    ASSERT_TRUE(w.Commit(&error)) << error;
  }
  EXPECT_EQ(run(with, &err), 3) << err;
  EXPECT_EQ(err.find("has no occupancy layer"), std::string::npos) << err;
  EXPECT_NE(err.find("no_session"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(dir / "stale.csv"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mozard::occupancy
