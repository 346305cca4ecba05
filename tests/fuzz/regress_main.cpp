// mozard_fuzz_regress: every fuzz target of tests/fuzz in one executable, run over corpus files.
//
//   mozard_fuzz_regress --list
//   mozard_fuzz_regress --write-map-seed FILE   the map of corpus/map_file (map_file_fuzz.cpp)
//   mozard_fuzz_regress TARGET PATH...     PATH: a corpus folder (every file in it) or a file
//
// Prints how many inputs ran; a target's failed check or a crash ends the process abnormally,
// which ctest reports with the input's name printed before it ran.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <vector>

#include "fuzz_target.h"

namespace mozard::fuzz {
namespace {

std::map<std::string, TargetFn>& Targets() {
  static std::map<std::string, TargetFn> targets;
  return targets;
}

}  // namespace

Registration::Registration(const char* name, TargetFn fn) { Targets()[name] = fn; }

bool WriteMapSeed(const std::string& path, std::string* error);  // map_file_fuzz.cpp

}  // namespace mozard::fuzz

int main(int argc, char** argv) {
  namespace fs = std::filesystem;
  const auto& targets = mozard::fuzz::Targets();
  if (argc == 2 && std::string(argv[1]) == "--list") {
    for (const auto& [name, fn] : targets) std::printf("%s\n", name.c_str());
    return 0;
  }
  if (argc == 3 && std::string(argv[1]) == "--write-map-seed") {
    std::string error;
    if (!mozard::fuzz::WriteMapSeed(argv[2], &error)) {
      std::fprintf(stderr, "%s: %s\n", argv[0], error.c_str());
      return 1;
    }
    return 0;
  }
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s --list | TARGET PATH...\n", argv[0]);
    return 2;
  }
  const auto it = targets.find(argv[1]);
  if (it == targets.end()) {
    std::fprintf(stderr, "%s: unknown target '%s' (--list shows them)\n", argv[0], argv[1]);
    return 2;
  }
  std::vector<fs::path> files;
  for (int i = 2; i < argc; ++i) {
    std::error_code ec;
    if (fs::is_directory(argv[i], ec)) {
      for (const auto& e : fs::directory_iterator(argv[i])) {
        if (e.is_regular_file()) files.push_back(e.path());
      }
    } else if (fs::is_regular_file(argv[i], ec)) {
      files.push_back(argv[i]);
    } else {
      std::fprintf(stderr, "%s: %s: no such file or folder\n", argv[0], argv[i]);
      return 2;
    }
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) {
    std::fprintf(stderr, "%s: no inputs for target '%s'\n", argv[0], argv[1]);
    return 2;
  }
  for (const auto& f : files) {
    std::ifstream in(f, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::fprintf(stderr, "%s: %s (%zu bytes)\n", argv[1], f.string().c_str(), bytes.size());
    it->second(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
  }
  std::printf("%s: %zu inputs, no failure\n", argv[1], files.size());
  return 0;
}
