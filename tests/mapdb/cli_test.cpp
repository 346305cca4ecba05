// The real mozard-map binary: every command, with good and bad input, and its exit codes
// (docs/mapdb.md): 0 ok, 1 failed, 2 bad arguments, 3 bad input file, 4 not a map,
// 5 newer schema, 6 locked, 7 exists.
#include <sqlite3.h>
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <thread>
#include <set>
#include <functional>
#include <chrono>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mozard/core/config.h"
#include "pg_server.h"
#include "session_fixture.h"
#include "test_util.h"
#include "v2_map.h"

namespace mozard::mapdb {
namespace {

using test::TempDir;

struct Result {
  int code = -1;
  std::string out, err;
};

class Cli : public ::testing::Test {
 protected:
  Result Run(const std::string& args) {
    const std::string out = dir_.File("stdout.txt"), err = dir_.File("stderr.txt");
    const std::string cmd = std::string(MOZARD_MAP_BIN) + " " + args + " >" + out + " 2>" + err;
    const int status = std::system(cmd.c_str());
    Result r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::ifstream o(out), e(err);
    std::stringstream so, se;
    so << o.rdbuf();
    se << e.rdbuf();
    r.out = so.str();
    r.err = se.str();
    return r;
  }
  std::string F(const std::string& name) { return dir_.File(name); }
  std::string Map() {
    if (pg_) {
      // A database of the tests' own PostgreSQL server (CliBackends).
      if (pg_map_.empty()) {
        pg_map_ = test::PgTestServer::Get().NewDatabase();
        EXPECT_EQ(Run("create " + pg_map_ + " --tile-size 20 --name cli").code, 0);
      }
      return pg_map_;
    }
    const std::string m = F("m.mzmap");
    if (!std::filesystem::exists(m)) {
      EXPECT_EQ(Run("create " + m + " --tile-size 20 --name cli").code, 0);
    }
    return m;
  }
  std::string Session(const std::string& name, int n = 30, bool gt = true) {
    const std::string d = F(name);
    if (!std::filesystem::exists(d)) test::WriteSession(d, name, n, gt);
    return d;
  }
  static void Sql(const std::string& path, const std::string& sql) {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, nullptr), SQLITE_OK)
        << sqlite3_errmsg(db);
    sqlite3_close(db);
  }
  TempDir dir_;
  bool pg_ = false;
  std::string pg_map_;
};

/// The commands that work on either backend, run on an SQLite file and on a PostgreSQL database.
class CliBackends : public Cli, public ::testing::WithParamInterface<std::string> {
 protected:
  void SetUp() override {
    pg_ = GetParam() == "postgresql";
    if (pg_ && !test::PgTestServer::Get().ok()) {
      GTEST_SKIP() << test::PgTestServer::Get().skip_reason();
    }
  }
};
INSTANTIATE_TEST_SUITE_P(Backends, CliBackends, ::testing::Values("sqlite", "postgresql"),
                         [](const auto& info) { return info.param; });

TEST_F(Cli, CreateAndItsBadInput) {
  EXPECT_EQ(Run("create " + F("a.mzmap") + " --tile-size 50 --geo 49 8.4 100").code, 0);
  Result r = Run("create " + F("a.mzmap"));
  EXPECT_EQ(r.code, 7);
  EXPECT_NE(r.err.find("exists"), std::string::npos);
  EXPECT_EQ(Run("create " + F("b.mzmap") + " --tile-size -1").code, 2);
  EXPECT_EQ(Run("create " + F("b.mzmap") + " --tile-size abc").code, 2);
  EXPECT_EQ(Run("create " + F("b.mzmap") + " --geo 99 8 0").code, 2);
  EXPECT_EQ(Run("create " + F("no/dir/b.mzmap")).code, 3);
  EXPECT_EQ(Run("create").code, 2);
  EXPECT_EQ(Run("").code, 2);
  EXPECT_EQ(Run("frobnicate x").code, 2);
  EXPECT_EQ(Run("--help").code, 0);
}

TEST_P(CliBackends, AddSessionsListStatsQueryAndRemove) {
  const std::string m = Map();
  Result r = Run("add-session " + m + " " + Session("s1") + " --json --plugins raw");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["vertices"], 30);
  EXPECT_EQ(j["elements"], 15);
  // Poses from a file, a second name.
  const std::string tum = F("est.tum");
  std::string error;
  ASSERT_TRUE(session::WriteTum(tum, test::StraightDrive(30, 1.0, 0.5), &error)) << error;
  ASSERT_EQ(Run("add-session " + m + " " + Session("s2", 30, false) + " --poses " + tum + " --plugins raw").code, 0);

  r = Run("sessions " + m + " --json");
  ASSERT_EQ(r.code, 0);
  j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j.size(), 2u);
  EXPECT_EQ(j[0]["name"], "s1");
  EXPECT_EQ(j[1]["name"], "s2");
  EXPECT_EQ(j[1]["conditions"], nlohmann::json({"sunny", "dry"}));
  r = Run("sessions " + m);
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("s2"), std::string::npos);

  r = Run("stats " + m + " --json");
  ASSERT_EQ(r.code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["vertices"], 60);
  EXPECT_NEAR(j["trajectory_km"].get<double>(), 0.058, 1e-9);
  EXPECT_EQ(j["layers"]["curb_points"]["elements"], 30);
  EXPECT_GT(j["layers"]["curb_points"]["bytes_per_km"].get<double>(), 0);
  EXPECT_EQ(j["sessions"].size(), 2u);
  r = Run("stats " + m);
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("curb_points"), std::string::npos);

  r = Run("query " + m + " --x 10 --y 3.5 --radius 1 --json --vertices");
  ASSERT_EQ(r.code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_FALSE(j["elements"].empty());
  for (const auto& e : j["elements"]) EXPECT_EQ(e["layer"], "curb_points");
  r = Run("query " + m + " --x 10 --y 0 --radius 0.2 --vertices --json --session s2");
  j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["vertices"].empty());  // s2 is 0.5 m to the side
  r = Run("query " + m + " --x 10 --y 0 --radius 0.6 --vertices --json --session s2");
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["vertices"].size(), 1u);
  r = Run("query " + m + " --x 10 --y 0 --radius 5 --layer landmarks");
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("0 landmarks"), std::string::npos);

  EXPECT_EQ(Run("remove-session " + m + " s1").code, 0);
  r = Run("sessions " + m + " --json");
  EXPECT_EQ(nlohmann::json::parse(r.out).size(), 1u);
  EXPECT_EQ(Run("check " + m).code, 0);
}

TEST_P(CliBackends, ExtractCopiesABoxIntoAnSQLiteMap) {
  const std::string m = Map();
  ASSERT_EQ(Run("add-session " + m + " " + Session("s1") + " --plugins raw").code, 0);
  const std::string out = F("extract.mzmap");
  Result r = Run("extract " + m + " " + out + " --box 5 -5 20 10 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["sessions"], 1);
  EXPECT_GT(j["elements"].get<int>(), 0);
  EXPECT_LT(j["vertices"].get<int>(), 30);
  // The same elements and vertices for a disc inside the box.
  const std::string disc = " --x 12 --y 2 --radius 4 --vertices --json";
  Result a = Run("query " + m + disc), b = Run("query " + out + disc);
  ASSERT_EQ(a.code, 0) << a.err;
  ASSERT_EQ(b.code, 0) << b.err;
  auto ja = nlohmann::json::parse(a.out), jb = nlohmann::json::parse(b.out);
  EXPECT_FALSE(ja["elements"].empty());
  EXPECT_EQ(ja["elements"].size(), jb["elements"].size());
  EXPECT_EQ(ja["vertices"].size(), jb["vertices"].size());
  EXPECT_EQ(Run("check " + out).code, 0);
  EXPECT_EQ(Run("extract " + m + " " + out + " --box 5 -5 20 10").code, 7);
  EXPECT_EQ(Run("extract " + m + " " + F("b.mzmap") + " --box 5 -5 1 10").code, 2);
  EXPECT_EQ(Run("extract " + m + " " + F("b.mzmap") + " --box 5 -5 1").code, 2);
  EXPECT_FALSE(std::filesystem::exists(F("b.mzmap")));
  // A route with a corridor.
  r = Run("extract " + m + " " + F("r.mzmap") + " --route 0 0 10 0 --corridor 5 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_GT(nlohmann::json::parse(r.out)["elements"].get<int>(), 0);
  EXPECT_EQ(Run("check " + F("r.mzmap")).code, 0);
  EXPECT_EQ(Run("extract " + m + " " + F("c.mzmap") + " --route 0 0 10").code, 2);
  EXPECT_EQ(Run("extract " + m + " " + F("c.mzmap") + " --route 0 0 10 0 --corridor -1").code, 2);
  EXPECT_EQ(Run("extract " + m + " " + F("c.mzmap")).code, 2);
  EXPECT_FALSE(std::filesystem::exists(F("c.mzmap")));
}

TEST_F(Cli, AddSessionBadInput) {
  const std::string m = Map();
  const std::string s = Session("s1");
  EXPECT_EQ(Run("add-session " + m + " " + F("nope")).code, 3);
  EXPECT_EQ(Run("add-session " + m + " " + s + " --poses " + F("missing.tum")).code, 3);
  std::ofstream(F("bad.tum")) << "1.0 2 3\n";
  Result r = Run("add-session " + m + " " + s + " --poses " + F("bad.tum"));
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("bad.tum"), std::string::npos);
  EXPECT_EQ(Run("add-session " + m + " " + Session("nogt", 10, false)).code, 3);
  EXPECT_EQ(Run("add-session " + F("missing.mzmap") + " " + s).code, 3);
  EXPECT_EQ(Run("add-session " + m + " " + s + " --plugins no_such_plugin").code, 2);
  EXPECT_EQ(Run("add-session " + m + " " + s + " --voxel 0").code, 2);
  EXPECT_EQ(Run("add-session " + m).code, 2);
  ASSERT_EQ(Run("add-session " + m + " " + s).code, 0);
  r = Run("add-session " + m + " " + s);
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("already"), std::string::npos);
}

TEST_F(Cli, AddSessionBuildsTheLayersOfTheDefaultConfigAndTakesTheGeoReference) {
  // The newcomer's path: `create MAP` (no --geo), then `add-session MAP SESSION` (no --plugins).
  const std::string m = F("new.mzmap");
  ASSERT_EQ(Run("create " + m).code, 0);
  const std::string s = F("geo");
  test::WriteSession(s, "geo", 30, true, GeoReference{47.3769, 8.5417, 408.0});
  Result r = Run("add-session " + m + " " + s);
  ASSERT_EQ(r.code, 0) << r.err;
  // The plugins config/localizer.yaml localizes with build the layers, one step line each
  // without a terminal (and no escape sequence).
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadFile(std::string(MOZARD_SOURCE_DIR) + "/config/localizer.yaml", &root, &error))
      << error;
  const std::vector<std::string> defaults = root.Child("plugins").Keys();
  ASSERT_FALSE(defaults.empty());
  // (The fixture has no cameras: visual_keypoints is left out, and the output says why.)
  for (const auto& name : defaults) {
    if (name == "visual_keypoints") continue;
    EXPECT_NE(r.out.find(name + " (geo) done in "), std::string::npos) << r.out;
  }
  EXPECT_NE(r.out.find("not built (the session lacks its sensors): visual_keypoints (visual_keypoints: the sensor "
                       "rig has no cameras)"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("commit (geo) done in "), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find('\033'), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("the map took the session's geo-reference"), std::string::npos) << r.out;
  r = Run("stats " + m + " --json");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["layers"].contains("curb_splines")) << r.out;  // the curbstones plugin's layer
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(m.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db, "SELECT value FROM meta WHERE key = 'geo_latitude_deg'", -1, &st, nullptr),
            SQLITE_OK);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_DOUBLE_EQ(sqlite3_column_double(st, 0), 47.3769);
  sqlite3_finalize(st);
  sqlite3_close(db);

  // --json: the same on standard error, the JSON alone on standard output.
  const std::string m2 = F("new2.mzmap");
  ASSERT_EQ(Run("create " + m2).code, 0);
  r = Run("add-session " + m2 + " " + s + " --json");
  ASSERT_EQ(r.code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  std::vector<std::string> built = defaults;
  built.erase(std::remove(built.begin(), built.end(), "visual_keypoints"), built.end());
  EXPECT_EQ(j["builders"], nlohmann::json(built));
  EXPECT_EQ(j["skipped_plugins"].size(), defaults.size() - built.size());
  EXPECT_EQ(j["adopted_geo_reference"], true);
  EXPECT_NE(r.err.find("commit (geo) done in "), std::string::npos) << r.err;
  // Named, a plugin must fit the session.
  r = Run("add-session " + m2 + " " + s + " --name named --plugins visual_keypoints");
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("the sensor rig has no cameras"), std::string::npos) << r.err;
  // A config with a plugins: block names them; --plugins raw stores raw curb points.
  std::ofstream(F("curbs_only.yaml")) << "plugins:\n  curbstones: {}\n";
  r = Run("add-session " + m2 + " " + s + " --name by-config --json --config " + F("curbs_only.yaml"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["builders"], nlohmann::json({"curbstones"}));
  r = Run("add-session " + m2 + " " + s + " --name raw --json --plugins raw");
  ASSERT_EQ(r.code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["builders"].empty());
  EXPECT_GT(j["curb_points"].get<int>(), 0);
}

// add-session's default plugin list is the default localizer config's plugins: block (here
// MOZARD_LOCALIZER_CONFIG): a modality added there needs no change in mozard-map; a missing or
// broken default config is a clear error naming the file.
TEST_F(Cli, AddSessionTakesItsDefaultPluginsFromTheDefaultLocalizerConfig) {
  const std::string s = Session("s1");
  struct EnvConfig {
    explicit EnvConfig(const std::string& path) { setenv("MOZARD_LOCALIZER_CONFIG", path.c_str(), 1); }
    ~EnvConfig() { unsetenv("MOZARD_LOCALIZER_CONFIG"); }
  };
  std::ofstream(F("curbs_default.yaml")) << "localizer:\n  graph: {window_size: 20}\nplugins:\n  curbstones: {}\n";
  {
    EnvConfig env(F("curbs_default.yaml"));
    const std::string m = F("default1.mzmap");
    ASSERT_EQ(Run("create " + m).code, 0);
    Result r = Run("add-session " + m + " " + s + " --json");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(nlohmann::json::parse(r.out)["builders"], nlohmann::json({"curbstones"})) << r.out;
    // A config with blocks at the top level (no plugins: block) takes the list from it too.
    std::ofstream(F("top_level.yaml")) << "curbstones: {}\n";
    r = Run("add-session " + m + " " + s + " --name top --json --config " + F("top_level.yaml"));
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(nlohmann::json::parse(r.out)["builders"], nlohmann::json({"curbstones"})) << r.out;
  }
  // The default config's block configures the plugin: a bad key there is an error naming it.
  std::ofstream(F("bad_block.yaml")) << "plugins:\n  curbstones:\n    map: {frobnicate: 1}\n";
  std::ofstream(F("no_plugins.yaml")) << "localizer:\n  graph: {window_size: 20}\n";
  std::ofstream(F("broken.yaml")) << "plugins:\n  curbstones: {\n";
  const std::string m = F("default2.mzmap");
  ASSERT_EQ(Run("create " + m).code, 0);
  const struct {
    std::string file, expect;
  } cases[] = {
      {F("missing.yaml"), "the default localizer config " + F("missing.yaml") + " (where the default plugin list "
                          "comes from) is missing; give --plugins or --config"},
      {F("no_plugins.yaml"), F("no_plugins.yaml") + ": no plugins: block"},
      {F("broken.yaml"), F("broken.yaml")},
      {F("bad_block.yaml"), "frobnicate"},
  };
  for (const auto& c : cases) {
    EnvConfig env(c.file);
    const Result r = Run("add-session " + m + " " + s);
    EXPECT_EQ(r.code, 3) << c.file << ": " << r.err;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << r.err;
    // --plugins needs no default config.
    EXPECT_EQ(Run("add-session " + m + " " + s + " --name raw_" + std::to_string(&c - cases) + " --plugins raw").code,
              0);
  }
  // Nothing was added by the refused runs: only the --plugins raw ones.
  const Result r = Run("sessions " + m + " --json");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out).size(), 4u) << r.out;
}

TEST_F(Cli, AddSessionReadsPluginBlocksInEitherConfigLayout) {
  const std::string m = Map();
  const std::string s = Session("s1");
  // config/localizer.yaml's layout: the blocks under `plugins:` are read (a typo is an error
  // naming the key; before, the whole file was skipped and the plugin ran with its defaults).
  std::ofstream(F("localizer.yaml")) << "localizer:\n  graph: {window_size: 20}\nplugins:\n"
                                        "  curbstones:\n    map: {frobnicate: 1}\n  visual_keypoints: {}\n";
  Result r = Run("add-session " + m + " " + s + " --plugins curbstones --config " + F("localizer.yaml"));
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("frobnicate"), std::string::npos) << r.err;
  // A block per plugin at the top level, as before.
  std::ofstream(F("plugins.yaml")) << "curbstones:\n  map: {frobnicate: 1}\n";
  r = Run("add-session " + m + " " + s + " --plugins curbstones --config " + F("plugins.yaml"));
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("frobnicate"), std::string::npos) << r.err;
  std::ofstream(F("localizer.yaml")) << "localizer:\n  graph: {window_size: 20}\nplugins:\n"
                                        "  curbstones:\n    map: {max_time_offset_s: 0.4}\n  visual_keypoints: {}\n";
  r = Run("add-session " + m + " " + s + " --plugins curbstones --config " + F("localizer.yaml"));
  EXPECT_EQ(r.code, 0) << r.err;
}

TEST_F(Cli, NotAMapNewerSchemaAndMissingFilesForEveryCommand) {
  const std::string m = Map();
  std::ofstream(F("junk.mzmap")) << std::string(5000, 'x');
  const std::string newer = F("newer.mzmap");
  ASSERT_EQ(Run("create " + newer).code, 0);
  Sql(newer, "UPDATE schema_version SET version = 42");
  const std::string s = Session("s1");
  const std::vector<std::string> commands = {"sessions {}",
                                             "stats {}",
                                             "stats {} --json",
                                             "check {}",
                                             "vacuum {}",
                                             "remove-session {} s1",
                                             "query {} --x 0 --y 0 --radius 5",
                                             "export {} --format ply --out " + F("o.ply"),
                                             "add-session {} " + s};
  for (const auto& c : commands) {
    auto with = [&](const std::string& path) {
      std::string x = c;
      x.replace(x.find("{}"), 2, path);
      return x;
    };
    EXPECT_EQ(Run(with(F("missing.mzmap"))).code, 3) << c;
    Result r = Run(with(F("junk.mzmap")));
    EXPECT_EQ(r.code, 4) << c << ": " << r.err;
    EXPECT_NE(r.err.find("not a MOZARD map"), std::string::npos) << r.err;
    r = Run(with(newer));
    EXPECT_EQ(r.code, 5) << c << ": " << r.err;
    EXPECT_NE(r.err.find("newer"), std::string::npos) << r.err;
  }
}

TEST_F(Cli, LockedMapGivesExitCodeSix) {
  const std::string m = Map();
  const std::string s = Session("s1");
  ASSERT_EQ(Run("add-session " + m + " " + s).code, 0);
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(m.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  Result r = Run("--busy-timeout 100 add-session " + m + " " + s + " --name other");
  EXPECT_EQ(r.code, 6) << r.err;
  EXPECT_EQ(Run("--busy-timeout 100 remove-session " + m + " s1").code, 6);
  EXPECT_EQ(Run("--busy-timeout 100 vacuum " + m).code, 6);
  // Readers keep working while the writer holds its lock.
  EXPECT_EQ(Run("--busy-timeout 100 sessions " + m).code, 0);
  EXPECT_EQ(Run("--busy-timeout 100 query " + m + " --x 0 --y 0 --radius 5").code, 0);
  sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr);
  sqlite3_close(db);
  EXPECT_EQ(Run("--busy-timeout 100 vacuum " + m).code, 0);
}

TEST_F(Cli, QueryAndRemoveBadInput) {
  const std::string m = Map();
  ASSERT_EQ(Run("add-session " + m + " " + Session("s1") + " --plugins raw").code, 0);
  EXPECT_EQ(Run("query " + m + " --x 0 --y 0").code, 2);
  EXPECT_EQ(Run("query " + m + " --x 0 --y 0 --radius -3").code, 2);
  EXPECT_EQ(Run("query " + m + " --x zero --y 0 --radius 3").code, 2);
  Result r = Run("query " + m + " --x 0 --y 0 --radius 3 --layer no_layer");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("no_layer"), std::string::npos);
  EXPECT_EQ(Run("query " + m + " --x 0 --y 0 --radius 3 --session nobody").code, 3);
  EXPECT_EQ(Run("remove-session " + m + " nobody").code, 3);
  EXPECT_EQ(Run("remove-session " + m).code, 2);
  EXPECT_EQ(Run("sessions").code, 2);
  EXPECT_EQ(Run("stats").code, 2);
  EXPECT_EQ(Run("check").code, 2);
  EXPECT_EQ(Run("vacuum").code, 2);
}

/// A file's bytes ("" when it cannot be read).
std::string FileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Every "id" in `j` replaced by its rank among the ids of the document: the backends number
/// elements from different counters (PostgreSQL takes ids from a shared sequence in chunks), so
/// equal documents have the same elements in the same order, not the same numbers.
nlohmann::json RankIds(nlohmann::json j) {
  std::set<std::int64_t> ids;
  std::function<void(const nlohmann::json&)> collect = [&](const nlohmann::json& v) {
    if (v.is_object()) {
      for (auto it = v.begin(); it != v.end(); ++it) {
        if (it.key() == "id" && it.value().is_number_integer()) ids.insert(it.value().get<std::int64_t>());
        collect(it.value());
      }
    } else if (v.is_array()) {
      for (const auto& e : v) collect(e);
    }
  };
  collect(j);
  std::function<void(nlohmann::json&)> rank = [&](nlohmann::json& v) {
    if (v.is_object()) {
      for (auto it = v.begin(); it != v.end(); ++it) {
        if (it.key() == "id" && it.value().is_number_integer()) {
          it.value() = std::distance(ids.begin(), ids.find(it.value().get<std::int64_t>()));
        } else {
          rank(it.value());
        }
      }
    } else if (v.is_array()) {
      for (auto& e : v) rank(e);
    }
  };
  rank(j);
  return j;
}

// view and export on PostgreSQL: the same sessions added to an SQLite file and to a PostgreSQL
// database give the same file for every --format (GeoJSON up to the ids' numbering) and the
// same answers from the web view.
TEST_F(Cli, ExportAndViewAnswerTheSameOnBothBackends) {
  auto& server = test::PgTestServer::Get();
  if (!server.ok()) GTEST_SKIP() << server.skip_reason();
  const std::string maps[2] = {F("same.mzmap"), server.NewDatabase()};
  const std::string scans = F("scans");
  test::WriteSession(scans, "scans", 30, true, std::nullopt, /*lidar=*/true);
  for (const std::string& m : maps) {
    ASSERT_EQ(Run("create " + m + " --tile-size 20 --geo 49.0 8.4 110 --name same").code, 0);
    Result r = Run("add-session " + m + " " + Session("s1") + " --plugins raw");
    ASSERT_EQ(r.code, 0) << r.err;
    r = Run("add-session " + m + " " + scans + " --plugins occupancy");
    ASSERT_EQ(r.code, 0) << r.err;
  }
  std::vector<std::string> layers;
  for (const char* format : {"geojson", "ply", "bt", "voxels"}) {
    std::string files[2];
    for (int b = 0; b < 2; ++b) {
      const std::string out = F(std::string("export_") + std::to_string(b) + "." + format);
      Result r = Run("export " + maps[b] + " --format " + format + " --out " + out);
      ASSERT_EQ(r.code, 0) << format << ": " << r.err;
      EXPECT_EQ(r.err.find(test::PgTestServer::kPassword), std::string::npos) << r.err;
      files[b] = FileBytes(out);
      ASSERT_GT(files[b].size(), 100u) << format;
    }
    if (std::string(format) == "geojson") {
      const auto a = nlohmann::json::parse(files[0]), b = nlohmann::json::parse(files[1]);
      EXPECT_EQ(RankIds(a), RankIds(b));
      std::set<std::string> in_file;
      for (const auto& f : a["features"]) in_file.insert(f["properties"]["layer"].get<std::string>());
      EXPECT_TRUE(in_file.count("curb_points") && in_file.count("occupancy")) << a.dump().substr(0, 300);
    } else {
      EXPECT_TRUE(files[0] == files[1]) << format << ": " << files[0].size() << " vs "
                                        << files[1].size() << " bytes";
    }
  }
  // One session, one layer: the same on both too.
  std::string ply[2];
  for (int b = 0; b < 2; ++b) {
    const std::string out = F("s1_" + std::to_string(b) + ".ply");
    ASSERT_EQ(Run("export " + maps[b] + " --format ply --session s1 --layer curb_points --out " +
                  out).code, 0);
    ply[b] = FileBytes(out);
  }
  EXPECT_TRUE(ply[0] == ply[1]);
  // The web view: start it on any free port, read the port it prints, ask every endpoint.
  nlohmann::json answers[2];
  for (int b = 0; b < 2; ++b) {
    const std::string out = F("view_" + std::to_string(b) + ".txt");
    const std::string pid_file = F("view_" + std::to_string(b) + ".pid");
    ASSERT_EQ(std::system((std::string(MOZARD_MAP_BIN) + " view " + maps[b] + " --port 0 >" + out +
                           " 2>&1 & echo $! >" + pid_file).c_str()),
              0);
    int port = 0;
    for (int i = 0; i < 200 && port == 0; ++i) {  // up to 20 s on a loaded machine
      const std::string text = FileBytes(out);
      const std::size_t at = text.find("http://127.0.0.1:");
      if (at != std::string::npos) port = std::atoi(text.c_str() + at + 17);
      if (port == 0) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    const std::string printed = FileBytes(out);
    EXPECT_EQ(printed.find(test::PgTestServer::kPassword), std::string::npos) << printed;
    auto get = [&](const std::string& path) {
      const std::string body = F("body.json");
      const std::string cmd = "curl -s -o " + body + " 'http://127.0.0.1:" +
                              std::to_string(port) + path + "'";
      EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
      return nlohmann::json::parse(FileBytes(body), nullptr, false);
    };
    if (port != 0) {
      nlohmann::json info = get("/v1/map/info");
      info.erase("created");
      answers[b]["info"] = info;
      answers[b]["layers"] = get("/v1/map/layers");
      for (const char* layer : {"curb_points", "occupancy"}) {
        answers[b][layer] =
            get(std::string("/v1/map/elements?layer=") + layer +
                "&min_x=-10&min_y=-10&max_x=40&max_y=10");
      }
      // The vertices of a box come in the order of each backend's index: the same set.
      nlohmann::json vertices = get("/v1/map/vertices?min_x=-10&min_y=-10&max_x=40&max_y=10");
      if (vertices.contains("vertices") && vertices["vertices"].is_array()) {
        std::sort(vertices["vertices"].begin(), vertices["vertices"].end(),
                  [](const nlohmann::json& x, const nlohmann::json& y) { return x.dump() < y.dump(); });
      }
      answers[b]["vertices"] = vertices;
    }
    const std::string pid = FileBytes(pid_file);
    ASSERT_FALSE(pid.empty());
    EXPECT_EQ(std::system(("kill " + pid).c_str()), 0);
    ASSERT_NE(port, 0) << "the view printed no port: " << printed;
  }
  EXPECT_FALSE(answers[0]["layers"].is_discarded());
  EXPECT_EQ(answers[0]["info"]["sessions"].size(), 2u) << answers[0]["info"].dump();
  // Each answer's ids ranked on their own (one kind of id per answer).
  for (auto it = answers[0].begin(); it != answers[0].end(); ++it) {
    EXPECT_EQ(RankIds(it.value()), RankIds(answers[1][it.key()])) << it.key();
  }
}

TEST_F(Cli, ExportGeoJsonAndPly) {
  const std::string m = F("geo.mzmap");
  ASSERT_EQ(Run("create " + m + " --geo 49.0 8.4 110").code, 0);
  ASSERT_EQ(Run("add-session " + m + " " + Session("s1") + " --plugins raw").code, 0);
  Result r = Run("export " + m + " --format geojson --out " + F("m.geojson"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream in(F("m.geojson"));
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["type"], "FeatureCollection");
  ASSERT_EQ(j["features"].size(), 16u);  // the trajectory and 15 curb point sets
  EXPECT_EQ(j["features"][0]["geometry"]["type"], "LineString");
  const auto& lonlat = j["features"][0]["geometry"]["coordinates"][0];
  EXPECT_NEAR(lonlat[0].get<double>(), 8.4, 1e-3);
  EXPECT_NEAR(lonlat[1].get<double>(), 49.0, 1e-3);
  EXPECT_EQ(j["features"][1]["properties"]["layer"], "curb_points");
  r = Run("export " + m + " --format ply --out " + F("m.ply") + " --session s1");
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream ply(F("m.ply"));
  std::string first, line;
  std::getline(ply, first);
  EXPECT_EQ(first, "ply");
  int count = 0;
  while (std::getline(ply, line)) ++count;
  EXPECT_EQ(count, 10 + 30 + 15 * 80);  // header lines after "ply", vertices, curb points
  EXPECT_EQ(Run("export " + m + " --format svg --out " + F("x")).code, 2);
  EXPECT_EQ(Run("export " + m + " --format ply").code, 2);
  EXPECT_EQ(Run("export " + m + " --format ply --out " + F("x.ply") + " --session nobody").code, 3);
  EXPECT_EQ(Run("export " + m + " --format ply --out " + F("x.ply") + " --layer nope").code, 2);
  EXPECT_EQ(Run("export " + m + " --format ply --out " + F("no/dir/x.ply")).code, 1);
}

TEST_F(Cli, AVersion2MapIsMigratedByVacuumAndThenChecksClean) {
  const std::string m = F("v2.mzmap");
  CurbSpline spline = test::Spline(10.123456, 20.654321);
  CurbPoints points;
  points.points = {{11.1234f, 21.5678f, 0.1f}, {12.f, 22.f, 0.2f}};
  GenericElement generic;
  generic.layer = "poles";
  generic.box_min = {14, 24, 0};
  generic.box_max = {14.5, 24.5, 3};
  generic.data = {9, 8, 7};
  test::WriteVersion2Map(m, spline, points, test::Landmark(13, 23, 5), generic);
  Result r = Run("check " + m);  // read-only: the migration needs a read-write open first
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("migration"), std::string::npos) << r.err;
  r = Run("vacuum " + m);
  ASSERT_EQ(r.code, 0) << r.err;
  r = Run("check " + m + " --json");
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const auto check = nlohmann::json::parse(r.out);
  EXPECT_TRUE(check["ok"].get<bool>());
  r = Run("query " + m + " --x 12 --y 22 --radius 10 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["elements"].size(), 4u) << r.out;
  r = Run("query " + m + " --x 12 --y 22 --radius 10 --layer poles --json");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["elements"].size(), 1u) << r.out;
  r = Run("stats " + m + " --json");
  ASSERT_EQ(r.code, 0) << r.err;
  const auto stats = nlohmann::json::parse(r.out);
  EXPECT_EQ(stats["schema_version"].get<int>(), 3);
  EXPECT_EQ(stats["layers"]["curb_splines"]["payload_bytes"].get<int>(), 104);  // format 1 kept
  // A session added now is written in the new formats next to the old one.
  ASSERT_EQ(Run("add-session " + m + " " + Session("s1") + " --plugins raw").code, 0);
  r = Run("check " + m);
  EXPECT_EQ(r.code, 0) << r.out << r.err;
}

TEST_F(Cli, CheckReportsProblemsWithExitCodeOne) {
  const std::string m = Map();
  ASSERT_EQ(Run("add-session " + m + " " + Session("s1") + " --plugins raw").code, 0);
  Result r = Run("check " + m + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_TRUE(nlohmann::json::parse(r.out)["ok"].get<bool>());
  Sql(m, "DELETE FROM element_box_2 WHERE id = (SELECT min(id) FROM element_box_2)");  // curb_points
  r = Run("check " + m + " --json");
  EXPECT_EQ(r.code, 1);
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_FALSE(j["ok"].get<bool>());
  EXPECT_FALSE(j["problems"].empty());
}

}  // namespace
}  // namespace mozard::mapdb

namespace mozard::mapdb {
namespace {

// A PostgreSQL location that cannot be used: the exit codes of docs/mapdb.md and messages that
// name the location without its password.
TEST_F(Cli, PostgresLocationsBadInput) {
  auto& server = test::PgTestServer::Get();
  if (!server.ok()) GTEST_SKIP() << server.skip_reason();
  Result r = Run("stats postgresql://mozard:hunter2@127.0.0.1:1/x?connect_timeout=2");
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("cannot reach the server"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("mozard:***@127.0.0.1:1/x"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("hunter2"), std::string::npos) << r.err;
  const std::string db = server.NewDatabase();
  const std::string name = db.substr(db.rfind('/') + 1);
  r = Run("sessions " + server.Url(name, "wrong-secret"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("authentication failed"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("wrong-secret"), std::string::npos) << r.err;
  r = Run("check " + db);  // a database without the schema
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_NE(r.err.find("not a MOZARD map"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find(test::PgTestServer::kPassword), std::string::npos) << r.err;
  r = Run("create " + db);
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out.find(test::PgTestServer::kPassword), std::string::npos) << r.out;
  EXPECT_EQ(Run("create " + db).code, 7);
  EXPECT_EQ(Run("check " + db).code, 0);
}

}  // namespace
}  // namespace mozard::mapdb
