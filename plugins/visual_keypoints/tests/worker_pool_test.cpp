#include "worker_pool.h"

#include <atomic>
#include <chrono>
#include <set>
#include <vector>

#include <gtest/gtest.h>

namespace mozard::visual::internal {
namespace {

TEST(WorkerPool, RunsEveryTaskOnceAndReturnsWhenAllAreDone) {
  for (int threads : {1, 2, 3}) {
    WorkerPool pool(threads);
    EXPECT_EQ(pool.threads(), threads);
    for (int round = 0; round < 200; ++round) {
      const int n = round % 7;
      std::vector<std::atomic<int>> calls(n);
      pool.Run(n, [&](int i) { calls[i].fetch_add(1); });
      for (int i = 0; i < n; ++i) ASSERT_EQ(calls[i].load(), 1) << threads << " threads, task " << i;
    }
  }
}

// With two threads, two tasks run at the same time: each waits (bounded) for the other to start.
TEST(WorkerPool, TwoThreadsRunTwoTasksConcurrently) {
  WorkerPool pool(2);
  std::atomic<int> started{0};
  std::vector<bool> saw_other(2, false);
  std::vector<std::thread::id> thread_of(2);
  pool.Run(2, [&](int i) {
    thread_of[i] = std::this_thread::get_id();
    started.fetch_add(1);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (started.load() < 2 && std::chrono::steady_clock::now() < deadline) std::this_thread::yield();
    saw_other[i] = started.load() == 2;
  });
  EXPECT_TRUE(saw_other[0]);
  EXPECT_TRUE(saw_other[1]);
  EXPECT_NE(thread_of[0], thread_of[1]);
}

}  // namespace
}  // namespace mozard::visual::internal
