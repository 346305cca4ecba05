#include "mozard/core/config.h"

#include <gtest/gtest.h>

namespace mozard::config {
namespace {

struct NdtOptions {
  double resolution = 1.0;
  int max_iterations = 30;
  bool IsValid(std::string* error) const {
    if (!(resolution > 0)) return (*error = "resolution: must be > 0", false);
    if (max_iterations < 1) return (*error = "max_iterations: must be >= 1", false);
    return true;
  }
};

struct TrackerOptions {
  double r_lookup = 10.0;
  std::string mode = "fast";
  std::vector<double> weights = {1, 2};
  NdtOptions ndt;
};

void ReadOptions(Section& s, TrackerOptions* o) {
  s.Get("r_lookup", &o->r_lookup);
  s.Get("mode", &o->mode);
  s.Get("weights", &o->weights);
  Section n = s.Child("ndt");
  n.Get("resolution", &o->ndt.resolution);
  n.Get("max_iterations", &o->ndt.max_iterations);
  n.Validate([&](std::string* e) { return o->ndt.IsValid(e); });
}

bool Load(const std::string& yaml, TrackerOptions* o, std::string* error) {
  Section root;
  if (!Section::LoadString(yaml, "test.yaml", &root, error)) return false;
  Section s = root.Child("tracker");
  ReadOptions(s, o);
  return root.Finish(error);
}

TEST(Config, ReadsValuesAndKeepsDefaultsForAbsentKeys) {
  TrackerOptions o;
  std::string err;
  ASSERT_TRUE(Load("tracker:\n  r_lookup: 12.5\n  ndt:\n    max_iterations: 7\n", &o, &err)) << err;
  EXPECT_DOUBLE_EQ(o.r_lookup, 12.5);
  EXPECT_EQ(o.ndt.max_iterations, 7);
  EXPECT_DOUBLE_EQ(o.ndt.resolution, 1.0);
  EXPECT_EQ(o.mode, "fast");
}

TEST(Config, UnknownKeyIsNamedWithFileAndLine) {
  TrackerOptions o;
  std::string err;
  EXPECT_FALSE(Load("tracker:\n  r_lookup: 12.5\n  ndt:\n    reslution: 2\n", &o, &err));
  EXPECT_NE(err.find("test.yaml:4:"), std::string::npos) << err;
  EXPECT_NE(err.find("unknown key 'tracker.ndt.reslution'"), std::string::npos) << err;
  EXPECT_FALSE(Load("trakcer:\n  r_lookup: 1\n", &o, &err));
  EXPECT_NE(err.find("test.yaml:1:1: unknown key 'trakcer'"), std::string::npos) << err;
}

// Found by fuzzing (tests/fuzz/corpus/config/crash-complex-key): a key that is a mapping or a
// list ("? a: b", "[a]: 1") threw from yaml-cpp's as<std::string> (an abort in mozardd).
TEST(Config, AKeyThatIsNotAStringIsAnErrorWithItsLine) {
  TrackerOptions o;
  std::string err;
  EXPECT_FALSE(Load("tracker:\n  r_lookup: 1\n? mode: fast\n", &o, &err));
  EXPECT_NE(err.find("test.yaml:3:3: a key of 'the top level' is not a string"), std::string::npos)
      << err;
  EXPECT_FALSE(Load("tracker:\n  [ndt]: 1\n", &o, &err));
  EXPECT_NE(err.find("test.yaml:2:3: a key of 'tracker' is not a string"), std::string::npos) << err;
  Section root;
  ASSERT_TRUE(Section::LoadString("plugins:\n  a: {}\n  ? {b: 1}\n  c: {}\n", "p.yaml", &root, &err));
  Section plugins = root.Child("plugins");
  EXPECT_EQ(plugins.Keys(), (std::vector<std::string>{"a", "c"}));
  for (const auto& k : plugins.Keys()) plugins.Skip(k);
  EXPECT_FALSE(root.Finish(&err));
  EXPECT_NE(err.find("p.yaml:3:5: a key of 'plugins' is not a string"), std::string::npos) << err;
}

TEST(Config, WrongTypeIsNamedWithFileAndLine) {
  TrackerOptions o;
  std::string err;
  EXPECT_FALSE(Load("tracker:\n  r_lookup: far\n", &o, &err));
  EXPECT_NE(err.find("test.yaml:2:"), std::string::npos) << err;
  EXPECT_NE(err.find("'tracker.r_lookup' must be a finite number, got 'far'"), std::string::npos) << err;
  EXPECT_DOUBLE_EQ(o.r_lookup, 10.0);  // untouched
  EXPECT_FALSE(Load("tracker:\n  weights: [1, x]\n", &o, &err));
  EXPECT_NE(err.find("list of finite numbers"), std::string::npos) << err;
  EXPECT_FALSE(Load("tracker:\n  r_lookup: .nan\n", &o, &err));
  EXPECT_FALSE(Load("tracker:\n  ndt: 3\n", &o, &err));
  EXPECT_NE(err.find("must be a mapping"), std::string::npos) << err;
  EXPECT_FALSE(Load("tracker:\n  ndt:\n    max_iterations: 2.5\n", &o, &err));
  EXPECT_NE(err.find("an integer"), std::string::npos) << err;
}

TEST(Config, OutOfRangeValueIsNamedWithFileAndLine) {
  TrackerOptions o;
  std::string err;
  EXPECT_FALSE(Load("tracker:\n  ndt:\n    resolution: 1\n    max_iterations: 0\n", &o, &err));
  EXPECT_NE(err.find("test.yaml:4:"), std::string::npos) << err;
  EXPECT_NE(err.find("key 'tracker.ndt.max_iterations': must be >= 1"), std::string::npos) << err;
}

TEST(Config, SyntaxErrorsAndMissingFiles) {
  Section root;
  std::string err;
  EXPECT_FALSE(Section::LoadString("a: [1, 2\n", "bad.yaml", &root, &err));
  EXPECT_NE(err.find("bad.yaml:"), std::string::npos) << err;
  EXPECT_NE(err.find("syntax error"), std::string::npos) << err;
  EXPECT_FALSE(Section::LoadString("- 1\n- 2\n", "list.yaml", &root, &err));
  EXPECT_NE(err.find("must be a mapping"), std::string::npos) << err;
  EXPECT_FALSE(Section::LoadFile("/nonexistent/x.yaml", &root, &err));
  EXPECT_NE(err.find("cannot open"), std::string::npos);
  EXPECT_TRUE(Section::LoadString("", "empty.yaml", &root, &err));
  EXPECT_TRUE(root.Finish(&err));
}

TEST(Config, SkippedBlocksAreNotReportedAndCanBeDumped) {
  Section root;
  std::string err;
  ASSERT_TRUE(Section::LoadString("plugins:\n  gnss:\n    sigma: 2\n", "p.yaml", &root, &err));
  Section p = root.Child("plugins");
  EXPECT_EQ(p.Keys(), std::vector<std::string>{"gnss"});
  EXPECT_NE(p.Dump("gnss").find("sigma: 2"), std::string::npos);
  p.Skip("gnss");
  EXPECT_TRUE(root.Finish(&err)) << err;
  EXPECT_EQ(p.Where("gnss"), "p.yaml:3:5");
}

TEST(Config, WhereDoesNotChangeTheTree) {
  Section root;
  std::string err;
  ASSERT_TRUE(Section::LoadString("a:\n  b:\n    c: 1\n  d: 2\n", "w.yaml", &root, &err));
  Section a = root.Child("a");
  EXPECT_EQ(a.Where("b.c"), "w.yaml:3:8");
  EXPECT_EQ(a.Where("d"), "w.yaml:4:6");
  EXPECT_TRUE(a.Has("b"));
  EXPECT_TRUE(a.Has("d"));
  EXPECT_EQ(a.Keys(), (std::vector<std::string>{"b", "d"}));
  int d = 0;
  a.Get("d", &d);
  EXPECT_EQ(d, 2);
  Section b = a.Child("b");
  int c = 0;
  b.Get("c", &c);
  EXPECT_EQ(c, 1);
  EXPECT_TRUE(root.Finish(&err)) << err;
}

}  // namespace
}  // namespace mozard::config
