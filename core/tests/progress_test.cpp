// The console progress: without a terminal one line per finished stage and run and no escape
// sequence; on a terminal a block redrawn in place (ANSI) with the runs and their share done.
#include <gtest/gtest.h>

#include <chrono>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "mozard/core/progress.h"

namespace mozard::cli {
namespace {

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

// A terminal of `width` columns, redrawn every 10 ms.
ProgressOptions Terminal(int width) {
  ProgressOptions options;
  options.live = true;
  options.redraw_s = 0.01;
  options.width = width;
  return options;
}

TEST(Progress, WithoutTerminalOneLinePerRunAndStage) {
  std::ostringstream out;
  {
    Progress p(out, {});
    p.SetTotal(3);
    p.Stage("simulation", "0.8 km");
    p.Stage("localization", "on the map (s1)");
    for (int i = 0; i < 3; ++i) {
      const int id = p.Begin("run " + std::to_string(i));
      for (int k = 0; k <= 100; ++k) p.Advance(id, k / 100.0);  // prints nothing
      p.End(id, "run " + std::to_string(i) + ": recall 99.5 %");
    }
    p.Print("warning: something");
    p.Close();
  }
  const std::string text = out.str();
  EXPECT_EQ(text.find('\033'), std::string::npos);
  const auto lines = Lines(text);
  ASSERT_EQ(lines.size(), 6u) << text;
  EXPECT_EQ(lines[0].rfind("simulation (0.8 km) done in ", 0), 0u) << lines[0];
  EXPECT_EQ(lines[1], "[1/3] run 0: recall 99.5 %");
  EXPECT_EQ(lines[2], "[2/3] run 1: recall 99.5 %");
  EXPECT_EQ(lines[3], "[3/3] run 2: recall 99.5 %");
  EXPECT_EQ(lines[4], "warning: something");
  EXPECT_EQ(lines[5].rfind("localization (on the map (s1)) done in ", 0), 0u) << lines[5];
}

TEST(Progress, OnTerminalRedrawsOneBlockInPlace) {
  std::ostringstream out;
  Progress p(out, Terminal(200));
  p.SetTotal(4);
  p.Stage("localization", "on the map (s1)");
  const int a = p.Begin("MOZARD (s1) on s2");
  const int b = p.Begin("VIZARD (s1) on s2");
  p.Advance(a, 0.5);
  p.Advance(b, 0.25);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  p.End(a, "MOZARD (s1) on s2: done");
  p.Close();
  const std::string text = out.str();
  EXPECT_NE(text.find("mozard demo: localization (on the map (s1)) | runs 0/4 | elapsed 0:00"), std::string::npos);
  EXPECT_NE(text.find(" 50 %  MOZARD (s1) on s2"), std::string::npos) << text;
  EXPECT_NE(text.find(" 25 %  VIZARD (s1) on s2"), std::string::npos);
  EXPECT_NE(text.find("[1/4] MOZARD (s1) on s2: done\n"), std::string::npos);
  EXPECT_NE(text.find("\033[3F\033[J"), std::string::npos);  // up over the 3 lines, clear
  // Closed: the block is gone, the finished run's line stays.
  const std::size_t last_clear = text.rfind("\033[J");
  ASSERT_NE(last_clear, std::string::npos);
  EXPECT_EQ(text.substr(last_clear + 3), "");
  // Lines longer than the terminal are cut, so the cursor movement stays right.
  for (const auto& line : Lines(text)) EXPECT_LE(line.size(), 200u + 16u);
}

TEST(Progress, LiveLinesAreCutToTheTerminalWidth) {
  std::ostringstream out;
  Progress p(out, Terminal(40));
  p.SetTotal(1);
  p.Begin(std::string(100, 'x'));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  p.Close();
  for (auto line : Lines(out.str())) {
    // The escape sequences at the start of a redraw are not columns.
    const std::size_t clear = line.rfind("\033[J");
    if (clear != std::string::npos) line = line.substr(clear + 3);
    EXPECT_LE(line.size(), 39u) << line;
  }
}

TEST(Progress, Clock) {
  EXPECT_EQ(Progress::Clock(0), "0:00");
  EXPECT_EQ(Progress::Clock(65.4), "1:05");
  EXPECT_EQ(Progress::Clock(3723), "1:02:03");
}

}  // namespace
}  // namespace mozard::cli
