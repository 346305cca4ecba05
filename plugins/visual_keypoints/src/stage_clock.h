#pragma once
// Time of a processing stage (internal): wall time and the CPU time of the calling thread. On a
// shared machine the wall time includes waiting for other processes; the thread's CPU time is
// what one core spends on the stage. Also used by bench/visual_tracking.

#include <chrono>
#include <ctime>

namespace mozard::visual::internal {

/// CPU time consumed by the calling thread so far [ms] (CLOCK_THREAD_CPUTIME_ID).
inline double ThreadCpuMs() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

/// Started at construction; Wall() and Cpu() are the milliseconds since then.
class StageClock {
 public:
  StageClock() : wall0_(std::chrono::steady_clock::now()), cpu0_(ThreadCpuMs()) {}
  double Wall() const {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - wall0_).count();
  }
  double Cpu() const { return ThreadCpuMs() - cpu0_; }

 private:
  std::chrono::steady_clock::time_point wall0_;
  double cpu0_;
};

}  // namespace mozard::visual::internal
