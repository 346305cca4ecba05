// The plugin loader (mozard/plugin_registry.h) with real shared libraries: the gnss_position
// module that mozard_add_plugin builds, and test modules that are incompatible on purpose.
#include <gtest/gtest.h>

#include "memory_map.h"
#include "mozard/core/config.h"
#include "mozard/geodesy.h"
#include "mozard/plugin_registry.h"

namespace mozard::plugin {
namespace {

TEST(PluginLoader, LoadsARealSharedPluginAndRunsIt) {
  std::string error;
  const PluginDescriptor* d = LoadSharedPlugin(MOZARD_GNSS_PLUGIN_SO, &error);
  ASSERT_NE(d, nullptr) << error;
  EXPECT_STREQ(d->name, "gnss_position");
  EXPECT_STREQ(d->fingerprint, MOZARD_BUILD_FINGERPRINT);
  PluginHandle p(d->create(), d->destroy);
  ASSERT_TRUE(p);
  config::Section options;
  ASSERT_TRUE(config::Section::LoadString("min_sigma_m: 1.0\n", "t.yaml", &options, &error));
  ASSERT_TRUE(p->Configure(options, &error)) << error;

  server::testing::MemoryMap map;
  map.geo_reference = GeoReference{48.0, 11.0, 500.0};
  GnssFix fix;
  fix.stamp = Stamp(7);
  EnuToGeodetic(*map.geo_reference, Eigen::Vector3d(10, -5, 1), &fix.latitude_deg, &fix.longitude_deg,
                &fix.altitude_m);
  fix.horizontal_sigma_m = 0.3;
  Measurement m;
  m.type = MeasurementType::kGnss;
  m.stamp = fix.stamp;
  m.gnss = &fix;
  const FrameResult r = p->Process(m, Prior{}, map);
  ASSERT_TRUE(r.accepted) << r.reason;
  ASSERT_EQ(r.constraints.positions.size(), 1u);
  EXPECT_LT((r.constraints.positions[0].position_M - Eigen::Vector3d(10, -5, 1)).norm(), 1e-6);
  EXPECT_NEAR(r.constraints.positions[0].information(0, 0), 1.0, 1e-12);  // sigma floored to 1 m
}

TEST(PluginLoader, RefusesAMismatchingFingerprintNamingThePart) {
  std::string error;
  EXPECT_EQ(LoadSharedPlugin(std::string(MOZARD_TEST_PLUGIN_DIR) + "/fingerprint/libmozard_broken.so",
                             &error),
            nullptr);
  EXPECT_NE(error.find("plugin 'broken' was built differently from the host"), std::string::npos)
      << error;
  EXPECT_NE(error.find("plugin eigen=3.3.9 vs host eigen="), std::string::npos) << error;
  EXPECT_EQ(error.find("compiler="), std::string::npos) << "the compiler matches: " << error;
}

TEST(PluginLoader, RefusesAnotherAbiVersion) {
  std::string error;
  EXPECT_EQ(LoadSharedPlugin(std::string(MOZARD_TEST_PLUGIN_DIR) + "/abi/libmozard_broken.so", &error),
            nullptr);
  EXPECT_NE(error.find("ABI version " + std::to_string(kAbiVersion + 1)), std::string::npos) << error;
}

TEST(PluginLoader, RefusesLibrariesWithoutEntryPointAndMissingFiles) {
  std::string error;
  EXPECT_EQ(LoadSharedPlugin(std::string(MOZARD_TEST_PLUGIN_DIR) + "/noentry/libmozard_broken.so", &error),
            nullptr);
  EXPECT_NE(error.find("no symbol 'mozard_plugin_descriptor'"), std::string::npos) << error;
  EXPECT_EQ(LoadSharedPlugin("/nonexistent/libmozard_x.so", &error), nullptr);
  EXPECT_NE(error.find("cannot load plugin /nonexistent/libmozard_x.so"), std::string::npos) << error;
}

TEST(PluginLoader, CreatePluginSearchesTheDirectoryAfterTheBuiltins) {
  std::string error;
  auto builtin = CreatePlugin("gnss_position", "", &error);  // linked into this test statically
  ASSERT_TRUE(builtin) << error;
  EXPECT_EQ(builtin->name(), "gnss_position");
  auto shared = CreatePlugin("broken", std::string(MOZARD_TEST_PLUGIN_DIR) + "/fingerprint", &error);
  EXPECT_FALSE(shared);
  EXPECT_NE(error.find("built differently"), std::string::npos) << error;
  auto missing = CreatePlugin("nothing_like_this", "", &error);
  EXPECT_FALSE(missing);
  EXPECT_NE(error.find("unknown plugin 'nothing_like_this'"), std::string::npos) << error;
  EXPECT_NE(error.find("gnss_position"), std::string::npos) << error;
}

}  // namespace
}  // namespace mozard::plugin
