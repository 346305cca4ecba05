// CurbstonePlugin through its exported descriptor, as the host sees it.

#include <filesystem>

#include <gtest/gtest.h>

#include "fake_map.h"
#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/plugin.h"
#include "synthetic_curbs.h"

extern "C" const mozard::plugin::PluginDescriptor* mozard_plugin_descriptor_curbstones();

namespace mozard::curbstones {
namespace {

struct PluginPtr {
  const plugin::PluginDescriptor* d = mozard_plugin_descriptor_curbstones();
  plugin::ModalityPlugin* p = d->create();
  ~PluginPtr() { d->destroy(p); }
};

TEST(CurbstonePlugin, DescriptorAndContract) {
  PluginPtr plugin;
  EXPECT_STREQ(plugin.d->name, "curbstones");
  EXPECT_EQ(plugin.d->abi_version, plugin::kAbiVersion);
  EXPECT_EQ(plugin.p->name(), "curbstones");
  ASSERT_EQ(plugin.p->consumes().size(), 1u);
  EXPECT_EQ(plugin.p->consumes()[0], plugin::MeasurementType::kCurbs);
  const auto layers = plugin.p->map_layers();
  ASSERT_EQ(layers.size(), 2u);
  EXPECT_EQ(layers[0].layer, layers::kCurbSplines);
  EXPECT_DOUBLE_EQ(layers[0].radius_m, 60.0);
}

TEST(CurbstonePlugin, ConfiguresFromTheShippedFileAndRejectsBadValues) {
  PluginPtr plugin;
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadFile(std::string(MOZARD_SOURCE_DIR) + "/config/curbstones.yaml",
                                        &root, &error))
      << error;
  ASSERT_TRUE(plugin.p->Configure(root, &error)) << error;
  ASSERT_TRUE(root.Finish(&error)) << error;

  ASSERT_TRUE(config::Section::LoadString("tracking:\n  sanity:\n    min_score: -1\n", "p.yaml",
                                          &root, &error));
  error.clear();
  EXPECT_FALSE(plugin.p->Configure(root, &error));
  EXPECT_NE(error.find("p.yaml:3:"), std::string::npos) << error;
  EXPECT_NE(error.find("min_score"), std::string::npos) << error;
}

TEST(CurbstonePlugin, ReportsWhatItsMapBuildingDid) {
  PluginPtr plugin;
  EXPECT_EQ(plugin.p->MapBuildReport(), "");  // nothing built yet
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("mozard_plugin_build_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  session::SessionInfo info;
  info.name = "build";
  info.date = "2019-08-21";
  info.rig.has_lidar = true;
  session::SessionWriter writer;
  std::string error;
  ASSERT_TRUE(writer.Create(dir.string(), info, &error)) << error;
  plugin::MapBuildInput input;
  for (int k = 0; k < 40; ++k) {  // 20 m along x, a curb 4 m to the left
    MapVertex v;
    v.id = VertexId(k + 1);
    v.stamp = Stamp(100000000LL * k);
    v.T_MB = Pose::FromXYZYaw(0.5 * k, 0, 0, 0);
    input.vertices.push_back(v);
    CurbObservation obs;
    obs.stamp = v.stamp;
    for (double x = -10; x <= 10; x += 0.1) obs.points_B.emplace_back(float(x), 4.f, 0.1f);
    ASSERT_TRUE(writer.WriteCurbs(obs, &error)) << error;
  }
  session::SessionReader reader;
  ASSERT_TRUE(reader.Open(dir.string(), &error)) << error;
  input.session = &reader;
  input.session_id = SessionId(1);
  struct Sink : plugin::MapLayerSink {
    int splines = 0;
    void AddCurbSpline(const CurbSpline&) override { ++splines; }
    void AddCurbPoints(const CurbPoints&) override {}
    void AddLandmark(const VisualLandmark&) override {}
    void UpdateLandmark(LandmarkId, int, const std::vector<std::uint8_t>&) override {}
    void AddGeneric(const GenericElement&) override {}
  } sink;
  ASSERT_TRUE(plugin.p->BuildMapLayers(input, &sink, &error)) << error;
  EXPECT_GT(sink.splines, 0);
  const std::string report = plugin.p->MapBuildReport();
  EXPECT_NE(report.find("40 curb observations, 40 attached"), std::string::npos) << report;
  EXPECT_NE(report.find(std::to_string(sink.splines) + " splines"), std::string::npos) << report;
  std::filesystem::remove_all(dir);
}

TEST(CurbstonePlugin, ProcessesCurbsIntoAPoseConstraint) {
  PluginPtr plugin;
  const synthetic::Scene s = synthetic::Intersection();
  synthetic::FakeMap map;
  map.AddVertices(s.T_MB);
  map.AddSplines(s);
  CurbObservation curbs;
  curbs.stamp = Stamp(123);
  curbs.points_B = synthetic::Detection(s, s.T_MB, 2000, 30.0, 0.03, 1);
  plugin::Measurement m;
  m.type = plugin::MeasurementType::kCurbs;
  m.stamp = curbs.stamp;
  m.curbs = &curbs;
  plugin::Prior prior;
  prior.stamp = curbs.stamp;
  prior.T_MB.pose = synthetic::OffsetPrior(s.T_MB, 0.4, -0.3, 0.03);
  prior.valid = true;
  const plugin::FrameResult r = plugin.p->Process(m, prior, map);
  ASSERT_TRUE(r.accepted) << r.reason;
  ASSERT_EQ(r.constraints.poses.size(), 1u);
  EXPECT_EQ(r.constraints.poses[0].stamp, curbs.stamp);
  EXPECT_LT(synthetic::PlanarError(s.T_MB, r.constraints.poses[0].T_MB).head<2>().norm(), 0.05);
  EXPECT_GT(r.milliseconds, 0.0);

  prior.valid = false;
  const plugin::FrameResult no_prior = plugin.p->Process(m, prior, map);
  EXPECT_FALSE(no_prior.accepted);
  EXPECT_NE(no_prior.reason.find("no pose prior"), std::string::npos);
}

}  // namespace
}  // namespace mozard::curbstones
