// The demo's logging: the log file gets every line (the localizer's state changes), the console
// only warnings and errors, each kind of warning once; -v brings the info lines back.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <spdlog/spdlog.h>

#include "mozard/core/console_log.h"
#include "mozard/core/progress.h"

namespace mozard::cli {
namespace {

namespace fs = std::filesystem;

std::string Read(const fs::path& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

fs::path TempLog(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("mozard_demo_log_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir / name;
}

// Logs `lines` through a ScopedConsoleLog to `path` and a line-mode console; returns the console.
template <typename Lines>
std::string LogThrough(const fs::path& path, bool verbose, Lines lines) {
  std::ostringstream console;
  Progress progress(console, {});
  ScopedConsoleLog log;
  std::string error;
  EXPECT_TRUE(log.Open(path.string(), verbose, &progress, &error)) << error;
  lines(log);
  return console.str();
}

TEST(ScopedConsoleLog, FileGetsEverythingConsoleOnlyWarningsOnce) {
  const fs::path path = TempLog("quiet.log");
  const auto before = spdlog::default_logger();
  const std::string text = LogThrough(path, false, [](const ScopedConsoleLog& log) {
    spdlog::info("localizer 1782205210.300: tracking -> dead_reckoning: no map constraint for 0.6 s");
    spdlog::warn("localizer 1782205200.000: cannot initialize: heading from motion: 1 of 4 GNSS fixes");
    spdlog::warn("localizer 1787302800.000: cannot initialize: heading from motion: 1 of 4 GNSS fixes");
    spdlog::warn("localizer 1787302801.500: cannot initialize: heading from motion: 4 fixes over 0.0 m");
    spdlog::error("mapdb: broken");
    EXPECT_EQ(log.repeated_warnings(), 1);
  });
  EXPECT_EQ(spdlog::default_logger(), before);  // restored
  const std::string file = Read(path);
  EXPECT_NE(file.find("tracking -> dead_reckoning"), std::string::npos) << file;
  EXPECT_NE(file.find("1787302800.000: cannot initialize"), std::string::npos);
  EXPECT_NE(file.find("mapdb: broken"), std::string::npos);
  EXPECT_EQ(text.find("tracking -> dead_reckoning"), std::string::npos) << text;
  EXPECT_NE(text.find("warning: localizer 1782205200.000: cannot initialize: heading from motion: 1 of 4"),
            std::string::npos)
      << text;
  EXPECT_EQ(text.find("1787302800.000"), std::string::npos);  // the same kind again
  EXPECT_NE(text.find("4 fixes over 0.0 m"), std::string::npos);  // another kind
  EXPECT_NE(text.find("error: mapdb: broken"), std::string::npos);
  // Once the scope is gone, nothing more reaches the file.
  spdlog::info("after the demo");
  EXPECT_EQ(Read(path).find("after the demo"), std::string::npos);
}

TEST(ScopedConsoleLog, VerboseShowsInfoOnTheConsole) {
  const fs::path path = TempLog("verbose.log");
  const std::string console = LogThrough(path, true, [](const ScopedConsoleLog&) {
    spdlog::info("localizer 12.300: tracking -> dead_reckoning: test");
    spdlog::warn("w 1");
    spdlog::warn("w 2");
  });
  EXPECT_NE(console.find("info: localizer 12.300: tracking -> dead_reckoning: test"), std::string::npos);
  EXPECT_NE(console.find("w 2"), std::string::npos);  // no repeats dropped with -v
  EXPECT_NE(Read(path).find("tracking -> dead_reckoning"), std::string::npos);
}

TEST(ScopedConsoleLog, UnwritablePathIsAnError) {
  std::ostringstream console;
  Progress progress(console, {});
  ScopedConsoleLog log;
  std::string error;
  // A folder that cannot be: its parent is a file (spdlog creates missing folders).
  const fs::path file = TempLog("a-file");
  std::ofstream(file) << "x";
  const std::string path = (file / "demo.log").string();
  EXPECT_FALSE(log.Open(path, false, &progress, &error));
  EXPECT_NE(error.find(path + ": cannot open the log file"), std::string::npos) << error;
}

TEST(MessageKind, NumbersAndDetailsLeftOut) {
  EXPECT_EQ(MessageKind("NDT score 0.019 below P_min 1.200 (1 % of the points lie over map curbs)"),
            "NDT score # below P_min #");
  EXPECT_EQ(MessageKind("reference retrieval: no curb-bearing vertex within r_lookup (275 vertices)"),
            "reference retrieval: no curb-bearing vertex within r_lookup");
  EXPECT_EQ(MessageKind("session s2 at -3.5 m"), "session s2 at # m");
}

}  // namespace
}  // namespace mozard::cli
