// The demo's mixes of LiDAR plugins (`mozard demo --lidar-mix`, demo::ParseLidarMixes): each mix
// is one more system of Table I, "MOZARD+<mix>". Names are LiDAR plugins joined by '+', in any
// order; "all" gives every mix; a wrong name, an empty one, a repeat or a mix given twice is
// refused with the mix in the message.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "demo.h"

namespace mozard::demo {
namespace {

using Mixes = std::vector<std::vector<std::string>>;

TEST(LidarMixes, NoneGivenIsAllLidarPluginsTogether) {
  Mixes mixes;
  std::string error;
  ASSERT_TRUE(ParseLidarMixes({}, &mixes, &error)) << error;
  ASSERT_EQ(mixes.size(), 1u);
  EXPECT_EQ(mixes[0], kLidarPlugins);
  EXPECT_EQ(LidarSystemName(mixes[0]), "MOZARD+poles+road_markings");
}

TEST(LidarMixes, AllIsEveryMixSinglePluginsFirst) {
  Mixes mixes;
  std::string error;
  ASSERT_TRUE(ParseLidarMixes({"all"}, &mixes, &error)) << error;
  ASSERT_EQ(mixes.size(), 3u);  // two LiDAR plugins: each alone, then both
  EXPECT_EQ(LidarSystemName(mixes[0]), "MOZARD+poles");
  EXPECT_EQ(LidarSystemName(mixes[1]), "MOZARD+road_markings");
  EXPECT_EQ(LidarSystemName(mixes[2]), "MOZARD+poles+road_markings");
}

TEST(LidarMixes, NamesInAnyOrderGiveThePluginsInTheirOrder) {
  Mixes mixes;
  std::string error;
  ASSERT_TRUE(ParseLidarMixes({"road_markings", "road_markings+poles"}, &mixes, &error)) << error;
  ASSERT_EQ(mixes.size(), 2u);
  EXPECT_EQ(mixes[0], std::vector<std::string>{"road_markings"});
  EXPECT_EQ(mixes[1], (std::vector<std::string>{"poles", "road_markings"}));
}

TEST(LidarMixes, BadMixesAreRefusedWithTheMix) {
  struct Case {
    std::vector<std::string> given;
    std::string says;
  };
  const std::vector<Case> cases = {
      {{"pole"}, "lidar mix 'pole': 'pole' is not a LiDAR plugin (poles, road_markings, or all)"},
      {{"poles+curbstones"}, "'curbstones' is not a LiDAR plugin"},
      {{""}, "lidar mix '': an empty plugin name"},
      {{"poles+"}, "lidar mix 'poles+': an empty plugin name"},
      {{"poles+poles"}, "lidar mix 'poles+poles': 'poles' twice"},
      {{"poles", "poles"}, "lidar mix 'poles': given twice"},
      {{"poles+road_markings", "road_markings+poles"}, "given twice (as MOZARD+poles+road_markings)"},
      {{"all", "poles"}, "lidar mix 'poles': given twice"},
  };
  for (const auto& c : cases) {
    Mixes mixes;
    std::string error;
    EXPECT_FALSE(ParseLidarMixes(c.given, &mixes, &error)) << c.says;
    EXPECT_NE(error.find(c.says), std::string::npos) << "got: " << error << "\nwant: " << c.says;
  }
}

TEST(LidarMixes, DemoOptionsRefuseABadMixAndAMixWithoutScans) {
  DemoOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.lidar_mixes = {"all"};
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.lidar_mixes = {"markings"};
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("'markings' is not a LiDAR plugin"), std::string::npos) << error;
  o.lidar_mixes = {"poles"};
  o.lidar = "none";
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("lidar none"), std::string::npos) << error;
}

}  // namespace
}  // namespace mozard::demo
