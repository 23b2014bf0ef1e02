// ConnectionPool: every queued task runs once, up to `threads` of them at the same time; enqueue
// returns while every thread is busy; shutdown runs what is queued, and later tasks are dropped.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>

#include "http/connection_pool.hpp"

using ccmpd::server::ConnectionPool;
using namespace std::chrono_literals;

namespace {

/// Waits until pred() holds or 10 s pass; whether it held.
template <class Pred>
bool eventually(Pred pred) {
  const auto end = std::chrono::steady_clock::now() + 10s;
  while (!pred()) {
    if (std::chrono::steady_clock::now() > end) return false;
    std::this_thread::sleep_for(1ms);
  }
  return true;
}

}  // namespace

TEST(ConnectionPool, RunsAsManyTasksAtOnceAsItHasThreads) {
  ConnectionPool pool(4);
  std::atomic<int> inside{0}, most{0};
  std::atomic<bool> open{false};
  for (int i = 0; i < 4; ++i)
    pool.enqueue([&] {
      const int now = ++inside;
      for (int seen = most.load(); seen < now && !most.compare_exchange_weak(seen, now);) {}
      while (!open) std::this_thread::sleep_for(1ms);  // held until all four are inside
      --inside;
    });
  EXPECT_TRUE(eventually([&] { return inside == 4; })) << "only " << inside << " of 4 tasks ran at once";
  open = true;
  pool.shutdown();
  EXPECT_EQ(most, 4);
  EXPECT_EQ(inside, 0);
}

TEST(ConnectionPool, EnqueueReturnsWhileEveryThreadIsBusyAndShutdownRunsTheQueue) {
  ConnectionPool pool(2);
  std::atomic<bool> open{false};
  std::atomic<int> busy{0}, done{0};
  for (int i = 0; i < 2; ++i)
    pool.enqueue([&] {
      ++busy;
      while (!open) std::this_thread::sleep_for(1ms);
    });
  ASSERT_TRUE(eventually([&] { return busy == 2; }));
  for (int i = 0; i < 1000; ++i) pool.enqueue([&] { ++done; });  // both threads are held: these wait in the queue
  EXPECT_EQ(done, 0);
  open = true;
  pool.shutdown();  // runs the 1,000 queued tasks before the threads end
  EXPECT_EQ(done, 1000);
  pool.enqueue([&] { ++done; });  // after shutdown: dropped, not run, no thread left to run it
  pool.shutdown();
  EXPECT_EQ(done, 1000);
}
