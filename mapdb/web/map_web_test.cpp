// The web view's map endpoints on a small map with every kind of layer, called in-process (the
// HTTP side, the page and the errors of `mozard-map view` are tests/daemon/web_view_test.py).
#include "map_web.h"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "../tests/test_util.h"

#include <httplib.h>
#undef T_MB

namespace mozard::mapdb::web {
namespace {

using nlohmann::json;

class MapWebTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string error;
    MapStore store;
    ASSERT_TRUE(store.Create(dir_.File("m.mzmap"), MapCreateOptions{}, &error)) << error;
    SessionWriter w(&store);
    ASSERT_TRUE(w.AddSession(test::Rec("drive-1", "2026-12-21"), test::Road(0, 0, 0, 50), nullptr,
                             nullptr, &error));
    w.AddCurbSpline(test::Spline(10, 5, 8.0));
    w.AddLandmark(test::Landmark(20, -3));
    w.AddLandmark(test::Landmark(105, 25));  // in the disc around the box below, not in the box
    GenericElement pole;
    pole.layer = "poles";
    pole.box_min = {30, 4, 0};
    pole.box_max = {30.2, 4.2, 6};
    pole.data = {1, 2, 3};
    w.AddGeneric(pole);
    // Raw curb points: 10 along x = 40.05 .. 40.95 (one 1 m cell), and 2 in the next cell.
    CurbPoints raw;
    for (int i = 0; i < 10; ++i) raw.points.emplace_back(40.05f + 0.1f * i, -2.5f, 0.1f);
    raw.points.emplace_back(41.2f, -2.5f, 0.1f);
    raw.points.emplace_back(41.6f, -2.5f, 0.1f);
    w.AddCurbPoints(raw);
    ASSERT_TRUE(w.Commit(&error)) << error;
    ASSERT_TRUE(routes_.Open(dir_.File("m.mzmap"), &error)) << error;
    for (auto& r : routes_.Routes()) handlers_[r.path] = r.handler;
  }

  /// GET path?params: the status and the JSON body.
  json Get(const std::string& path, std::vector<std::pair<std::string, std::string>> params,
           int* status) {
    httplib::Request req;
    for (auto& [k, v] : params) req.params.emplace(k, v);
    httplib::Response res;
    handlers_.at(path)(req, res);
    *status = res.status;
    return json::parse(res.body);
  }

  static std::vector<std::pair<std::string, std::string>> Box(const std::string& layer, double x0,
                                                              double y0, double x1, double y1) {
    std::vector<std::pair<std::string, std::string>> p = {
        {"min_x", std::to_string(x0)}, {"min_y", std::to_string(y0)},
        {"max_x", std::to_string(x1)}, {"max_y", std::to_string(y1)}};
    if (!layer.empty()) p.emplace_back("layer", layer);
    return p;
  }

  test::TempDir dir_;
  MapWebRoutes routes_{/*live=*/false};
  std::map<std::string, MapWebRoutes::Handler> handlers_;
};

TEST_F(MapWebTest, LayersComeFromTheMapWithTheirKinds) {
  int status = 0;
  const json body = Get("/v1/map/layers", {}, &status);
  ASSERT_EQ(status, 200);
  std::map<std::string, std::string> kinds;
  for (const auto& l : body["layers"]) kinds[l["name"]] = l["kind"];
  EXPECT_EQ(kinds, (std::map<std::string, std::string>{{"curb_points", "curb_points"},
                                                        {"curb_splines", "curb_spline"},
                                                        {"landmarks", "landmark"},
                                                        {"poles", "generic"}}));
}

TEST_F(MapWebTest, ElementsOfEachKindInTheBoxOnly) {
  int status = 0;
  json b = Get("/v1/map/elements", Box("curb_splines", -10, -10, 100, 100), &status);
  ASSERT_EQ(status, 200) << b.dump();
  ASSERT_EQ(b["elements"].size(), 1u);
  const json& pts = b["elements"][0]["points"];
  // A clamped spline starts and ends at its end control points; sampled about every 0.5 m.
  EXPECT_NEAR(pts.front()[0].get<double>(), 10.0, 1e-3);
  EXPECT_NEAR(pts.front()[1].get<double>(), 5.0, 1e-3);
  EXPECT_NEAR(pts.back()[0].get<double>(), 18.0, 1e-3);
  EXPECT_GE(pts.size(), 17u);

  b = Get("/v1/map/elements", Box("poles", -10, -10, 100, 100), &status);
  ASSERT_EQ(b["elements"].size(), 1u);
  EXPECT_EQ(b["kind"], "generic");
  EXPECT_EQ(b["elements"][0]["box_min"], json({30.0, 4.0, 0.0}));
  EXPECT_EQ(b["elements"][0]["box_max"], json({30.2, 4.2, 6.0}));
  EXPECT_EQ(b["elements"][0]["bytes"], 3);

  // The store's query is the disc around the box: (105, 25) is in it but not in the box.
  b = Get("/v1/map/elements", Box("landmarks", 0, -50, 100, 100), &status);
  ASSERT_EQ(b["elements"].size(), 1u);
  EXPECT_EQ(b["elements"][0]["position"], json({20.0, -3.0, 2.0}));
  EXPECT_EQ(b["elements"][0]["observations"], 3);
  EXPECT_FALSE(b["truncated"]);

  b = Get("/v1/map/elements", Box("poles", 31, -10, 100, 100), &status);
  EXPECT_TRUE(b["elements"].empty());

  b = Get("/v1/map/elements", Box("curb_points", 0, -10, 100, 100), &status);
  ASSERT_EQ(b["elements"].size(), 1u);
  EXPECT_EQ(b["elements"][0]["points"].size(), 12u);
  EXPECT_FALSE(b["elements"][0].contains("weights"));
  auto params = Box("curb_points", 0, -10, 100, 100);
  params.emplace_back("resolution", "1");
  b = Get("/v1/map/elements", params, &status);
  ASSERT_EQ(b["elements"].size(), 1u);
  // One point per 1 m cell, the first met, weighing the cell's points.
  EXPECT_EQ(b["elements"][0]["points"], json({{40.05, -2.5}, {41.2, -2.5}}));
  EXPECT_EQ(b["elements"][0]["weights"], json({10, 2}));
}

TEST_F(MapWebTest, VerticesInTheBox) {
  int status = 0;
  const json b = Get("/v1/map/vertices", Box("", 10.5, -1, 20.5, 1), &status);
  ASSERT_EQ(status, 200);
  ASSERT_EQ(b["vertices"].size(), 10u);  // x = 11 .. 20
  for (const auto& v : b["vertices"]) {
    EXPECT_GE(v["position"][0].get<double>(), 10.5);
    EXPECT_LE(v["position"][0].get<double>(), 20.5);
  }
  // Thinned to one per 5 m cell: x 11..14, 15..19, 20 are three cells.
  auto params = Box("", 10.5, -1, 20.5, 1);
  params.emplace_back("resolution", "5");
  const json thin = Get("/v1/map/vertices", params, &status);
  ASSERT_EQ(status, 200);
  ASSERT_EQ(thin["vertices"].size(), 3u);
}

TEST_F(MapWebTest, InfoHasTheExtentAndTheSessions) {
  int status = 0;
  const json b = Get("/v1/map/info", {}, &status);
  ASSERT_EQ(status, 200);
  ASSERT_EQ(b["sessions"].size(), 1u);
  EXPECT_EQ(b["sessions"][0]["name"], "drive-1");
  // Tiles of 100 m from the origin: the road (x 0..49), the curb, the pole and the landmarks at
  // (20, -3) and (105, 25) occupy tiles (0, -1) .. (1, 0).
  EXPECT_EQ(b["extent"]["min"], json({0.0, -100.0}));
  EXPECT_EQ(b["extent"]["max"], json({200.0, 100.0}));
}

TEST_F(MapWebTest, BadQueriesAreRefusedWithTheReason) {
  int status = 0;
  json b = Get("/v1/map/elements", Box("roads", 0, 0, 1, 1), &status);
  EXPECT_EQ(status, 404);
  EXPECT_EQ(b["message"],
            "no layer 'roads' in the map (layers: curb_points, curb_splines, landmarks, poles)");
  b = Get("/v1/map/elements", Box("poles", 0, 0, 0, 1), &status);
  EXPECT_EQ(status, 400);
  EXPECT_EQ(b["code"], "bad_request");
  auto params = Box("poles", 0, 0, 1, 1);
  params[0].second = "1e999";
  b = Get("/v1/map/elements", params, &status);
  EXPECT_EQ(status, 400);
  EXPECT_NE(b["message"].get<std::string>().find("min_x"), std::string::npos);
}

}  // namespace
}  // namespace mozard::mapdb::web
