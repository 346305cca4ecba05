// `mozard sim` refuses bad LiDAR arguments with a message that says what is wrong, writing nothing.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

namespace {

/// Runs `mozard sim ARGS`; returns the exit status, `output` receives stdout and stderr.
int Sim(const std::string& args, std::string* output) {
  const std::string command = std::string(MOZARD_BIN) + " sim " + args + " 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) return -1;
  char buffer[4096];
  output->clear();
  while (std::fgets(buffer, sizeof buffer, pipe)) *output += buffer;
  const int status = pclose(pipe);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(SimCli, BadLidarArgumentsAreRefusedAndNothingIsWritten) {
  const std::string dir = (std::filesystem::temp_directory_path() /
                           ("mozard_sim_cli_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  std::string out;
  EXPECT_EQ(Sim("--out " + dir + "/a --km 0.3 --sessions 1 --lidar hdl65", &out), 2) << out;
  EXPECT_NE(out.find("--lidar hdl65: neither a preset (hdl64, vlp32) nor a readable file"), std::string::npos) << out;
  std::ofstream(dir + "/bad.yaml") << "preset: vlp32\nbeams: 300\n";
  EXPECT_EQ(Sim("--out " + dir + "/a --km 0.3 --sessions 1 --lidar " + dir + "/bad.yaml", &out), 2) << out;
  EXPECT_NE(out.find("bad.yaml:2"), std::string::npos) << out;
  EXPECT_NE(out.find("beams"), std::string::npos) << out;
  EXPECT_EQ(Sim("--out " + dir + "/a --km 0.3 --sessions 1 --no-curbs", &out), 2) << out;
  EXPECT_NE(out.find("--no-curbs leaves the sessions without curbs and without scans"), std::string::npos) << out;
  EXPECT_FALSE(std::filesystem::exists(dir + "/a"));
  std::filesystem::remove_all(dir);
}

}  // namespace
