#pragma once
// The threads that serve the HTTP connections, shared by every accepting loop. Not
// httplib::ThreadPool: its enqueue signals a std::condition_variable, and glibc 2.36's
// pthread_cond_signal, when it switches waiter groups (__condvar_quiesce_and_switch_g1), wakes the
// old group of idle threads and waits until each has run. With 64 idle threads on the 2 busy vCPUs
// of docs/benchmarks.md the accepting thread slept there up to 59 ms and was preempted by the woken
// threads for up to 199 ms (perf sched_switch call chains, bench/accept_waits.py), and every new
// connection waited behind it. A counting semaphore's release never waits and wakes one thread.
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <semaphore>
#include <thread>
#include <vector>

#include <httplib.h>

namespace ccmpd::server {

class ConnectionPool : public httplib::TaskQueue {
 public:
  explicit ConnectionPool(std::size_t threads);
  ~ConnectionPool() override;
  ConnectionPool(const ConnectionPool&) = delete;
  ConnectionPool& operator=(const ConnectionPool&) = delete;

  /// Queues fn for the next free thread; never blocks (tasks queued after shutdown are dropped).
  void enqueue(std::function<void()> fn) override;
  /// Runs what is queued, then ends and joins the threads (idempotent).
  void shutdown() override;

 private:
  void serve();

  std::mutex mutex_;
  std::deque<std::function<void()>> tasks_;
  bool stopping_ = false;
  std::counting_semaphore<> ready_{0};  // one permit per queued task, one per thread at shutdown
  std::vector<std::thread> threads_;
};

}  // namespace ccmpd::server
