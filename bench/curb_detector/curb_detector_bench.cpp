// bench_curb_detector: time per scan (CPU time of Detect on one thread and wall clock, median of
// repetitions, with the load average) and
// recall / precision against the labelled curbs, for method lines and the baseline method step
// on the same real KITTI scans (docs/benchmarks.md, "Curb detector").
//
//   bench_curb_detector [--labels FILE] [--data DIR] [--repeat N] [--methods lines,step]
//                       [--rings K]   (keep every K-th ring: 64 / K beams)
//                       [--set "key: value"]...  (detector options, as in config/curbstones.yaml)
//                       [--dump DIR]  (the detections per scan and method, x,y,z CSV)
#include <fmt/format.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

#include "mozard/core/config.h"
#include "mozard/curbstones/curb_labels.h"
#include "mozard/curbstones/detector.h"

namespace {

using mozard::LidarPoint;
using namespace mozard::curbstones;

// Every k-th ring of a scan in KITTI point order (rings from the order).
std::vector<LidarPoint> KeepRings(const std::vector<LidarPoint>& scan, int k) {
  if (k <= 1) return scan;
  CurbDetectorOptions o;
  std::vector<int> ring;
  ReconstructRings(scan, o, &ring);
  std::vector<LidarPoint> out;
  for (size_t i = 0; i < scan.size(); ++i) {
    if (ring[i] % k == 0) out.push_back(scan[i]);
  }
  return out;
}

// CPU time of this thread [ms]: the cost on one core, not inflated by other processes.
double ThreadCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

double WallMs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

// The load average (first three fields of /proc/loadavg), or "?" where there is none.
std::string LoadAverage() {
  char buf[128] = {0};
  FILE* f = std::fopen("/proc/loadavg", "r");
  if (!f) return "?";
  const size_t n = std::fread(buf, 1, sizeof(buf) - 1, f);
  std::fclose(f);
  std::string s(buf, n);
  size_t cut = 0;
  for (int k = 0; k < 3 && cut != std::string::npos; ++k) cut = s.find(' ', cut + 1);
  return s.substr(0, cut);
}

}  // namespace

int main(int argc, char** argv) {
  std::string labels_path = MOZARD_CURB_LABELS, data = std::string(MOZARD_SHARED_DIR) + "/data";
  int repeat = 5, keep_every = 1;
  std::string dump;       // folder: the detections per scan and method as x,y,z CSV
  std::string overrides;  // "key: value" lines of a detector block (--set, repeatable)
  std::vector<std::string> methods{"lines", "step"};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--labels") {
      labels_path = next();
    } else if (a == "--data") {
      data = next();
    } else if (a == "--repeat") {
      repeat = std::max(1, std::atoi(next().c_str()));
    } else if (a == "--set") {
      overrides += "  " + next() + "\n";
    } else if (a == "--dump") {
      dump = next();
    } else if (a == "--rings") {
      keep_every = std::max(1, std::atoi(next().c_str()));
    } else if (a == "--methods") {
      methods.clear();
      const std::string list = next();
      size_t start = 0;
      while (start <= list.size()) {
        const size_t comma = std::min(list.find(',', start), list.size());
        methods.push_back(list.substr(start, comma - start));
        start = comma + 1;
      }
    } else {
      std::fprintf(stderr,
                   "usage: %s [--labels FILE] [--data DIR] [--repeat N] [--rings K] "
                   "[--methods lines,step] [--set \"key: value\"]... [--dump DIR]\n",
                   argv[0]);
      return 2;
    }
  }
  std::vector<LabelledScan> labels;
  std::string error;
  if (!ReadCurbLabels(labels_path, &labels, &error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }
  std::printf(
      "curb detector: %zu labelled scans, %d repetitions, every %d-th ring; load average %s\n",
      labels.size(), repeat, keep_every, LoadAverage().c_str());
  for (const std::string& method : methods) {
    CurbDetectorOptions options;
    options.method = method;
    if (method == "step") {
      // The previous detector as it was: its own step thresholds (method lines uses lower ones).
      options.min_step_m = 0.06;
      options.max_side_slope = 0.08;
    }
    if (!overrides.empty()) {
      mozard::config::Section root;
      if (!mozard::config::Section::LoadString("detector:\n" + overrides, "--set", &root, &error)) {
        std::fprintf(stderr, "%s\n", error.c_str());
        return 2;
      }
      mozard::config::Section d = root.Child("detector");
      ReadOptions(d, &options);
      if (!root.Finish(&error)) {
        std::fprintf(stderr, "%s\n", error.c_str());
        return 2;
      }
    }
    if (!options.IsValid(&error)) {
      std::fprintf(stderr, "method %s: %s\n", method.c_str(), error.c_str());
      return 2;
    }
    const CurbDetector detector(options);
    CurbScore total;
    std::vector<double> all_ms, all_wall;
    for (const auto& l : labels) {
      std::vector<LidarPoint> scan;
      if (!ReadKittiScanFile(data + "/" + l.scan, &scan, &error)) {
        std::fprintf(stderr, "%s (pass --data DIR)\n", error.c_str());
        return 1;
      }
      scan = KeepRings(scan, keep_every);
      std::vector<double> ms, wall;
      std::vector<Eigen::Vector3f> curbs;
      CurbDetectionSummary summary;
      for (int r = 0; r < repeat; ++r) {
        curbs.clear();
        const double t0 = ThreadCpuMs(), w0 = WallMs();
        if (!detector.Detect(scan, mozard::Pose::Identity(), &curbs, &summary, &error)) {
          std::fprintf(stderr, "%s: %s\n", l.scan.c_str(), error.c_str());
          return 1;
        }
        ms.push_back(ThreadCpuMs() - t0);
        wall.push_back(WallMs() - w0);
      }
      if (!dump.empty()) {
        std::string name = l.scan;
        std::replace(name.begin(), name.end(), '/', '_');
        FILE* f = std::fopen((dump + "/" + method + "_" + name + ".csv").c_str(), "w");
        if (f) {
          for (const auto& c : curbs) std::fprintf(f, "%.3f,%.3f,%.3f\n", c.x(), c.y(), c.z());
          std::fclose(f);
        }
      }
      std::sort(ms.begin(), ms.end());
      std::sort(wall.begin(), wall.end());
      all_ms.push_back(ms[ms.size() / 2]);
      all_wall.push_back(wall[wall.size() / 2]);
      const CurbScore score = ScoreCurbDetections(l, curbs);
      total.Add(score);
      std::printf("  %-5s %-62s %7.1f ms (wall %.1f)  %s\n         %s\n", method.c_str(),
                  l.scan.c_str(), ms[ms.size() / 2], wall[wall.size() / 2],
                  score.BriefReport().c_str(), summary.BriefReport().c_str());
    }
    std::sort(all_ms.begin(), all_ms.end());
    std::sort(all_wall.begin(), all_wall.end());
    std::printf(
        "%-5s: median %.1f ms per scan (max %.1f) thread CPU, wall %.1f (max %.1f), load %s, "
        "all scans: %s\n",
        method.c_str(), all_ms[all_ms.size() / 2], all_ms.back(), all_wall[all_wall.size() / 2],
        all_wall.back(), LoadAverage().c_str(), total.BriefReport().c_str());
  }
  return 0;
}
