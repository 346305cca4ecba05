#pragma once
// A fixed pool of threads that runs the tasks of one call in parallel (internal): the plugin
// extracts the features of the rig's cameras with it, one task per camera image.

#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace mozard::visual::internal {

class WorkerPool {
 public:
  /// `threads` >= 1 run tasks: the caller of Run() and threads - 1 workers started here.
  explicit WorkerPool(int threads);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  int threads() const { return static_cast<int>(workers_.size()) + 1; }

  /// Calls task(i) once for every i in [0, n), on the caller and the workers; returns when all
  /// have returned. One Run() at a time (the plugin's Process is not re-entrant).
  void Run(int n, const std::function<void(int)>& task);

 private:
  void WorkerLoop();
  void Drain();  // takes and runs tasks of the current Run until none is left

  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable start_, done_;
  const std::function<void(int)>* task_ = nullptr;
  int size_ = 0;     // tasks of the current Run
  int next_ = 0;     // next task to hand out
  int running_ = 0;  // tasks handed out and not finished
  long generation_ = 0;
  bool stop_ = false;
};

}  // namespace mozard::visual::internal
