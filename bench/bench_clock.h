#pragma once
// What every benchmark prints beside its numbers: thread CPU time (the machine is shared, so wall
// time would measure the other processes; budgets are per frame on one core) and the load average.
#include <cstdio>
#include <ctime>
#include <string>

namespace mozard::bench {

/// CPU time of this thread [ms].
inline double CpuMs() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

/// The load average (first three fields of /proc/loadavg), or "unknown".
inline std::string LoadAverage() {
  std::FILE* f = std::fopen("/proc/loadavg", "r");
  if (!f) return "unknown";
  double a = 0, b = 0, c = 0;
  const int n = std::fscanf(f, "%lf %lf %lf", &a, &b, &c);
  std::fclose(f);
  if (n != 3) return "unknown";
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.2f %.2f %.2f", a, b, c);
  return buffer;
}

}  // namespace mozard::bench
