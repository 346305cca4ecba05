#include "worker_pool.h"

#include <cassert>

namespace mozard::visual::internal {

WorkerPool::WorkerPool(int threads) {
  for (int i = 1; i < threads; ++i) workers_.emplace_back([this] { WorkerLoop(); });
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  start_.notify_all();
  for (std::thread& t : workers_) t.join();
}

void WorkerPool::Run(int n, const std::function<void(int)>& task) {
  if (n <= 0) return;
  if (workers_.empty() || n == 1) {
    for (int i = 0; i < n; ++i) task(i);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    assert(task_ == nullptr && "WorkerPool::Run is not re-entrant");
    task_ = &task;
    size_ = n;
    next_ = 0;
    ++generation_;
  }
  start_.notify_all();
  Drain();
  std::unique_lock<std::mutex> lock(mutex_);
  done_.wait(lock, [this] { return next_ >= size_ && running_ == 0; });
  task_ = nullptr;
}

void WorkerPool::Drain() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (task_ && next_ < size_) {
    const int i = next_++;
    ++running_;
    const std::function<void(int)>* task = task_;
    lock.unlock();
    (*task)(i);
    lock.lock();
    if (--running_ == 0 && next_ >= size_) done_.notify_all();
  }
}

void WorkerPool::WorkerLoop() {
  long seen = 0;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      start_.wait(lock, [&] { return stop_ || generation_ != seen; });
      if (stop_) return;
      seen = generation_;
    }
    Drain();
  }
}

}  // namespace mozard::visual::internal
