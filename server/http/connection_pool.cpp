#include "http/connection_pool.hpp"

#include <utility>

namespace ccmpd::server {

ConnectionPool::ConnectionPool(std::size_t threads) {
  threads_.reserve(threads);
  for (std::size_t i = 0; i < threads; ++i) threads_.emplace_back([this] { serve(); });
}

ConnectionPool::~ConnectionPool() { shutdown(); }

void ConnectionPool::enqueue(std::function<void()> fn) {
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return;
    tasks_.push_back(std::move(fn));
  }
  ready_.release();
}

void ConnectionPool::shutdown() {
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return;
    stopping_ = true;
  }
  ready_.release(static_cast<std::ptrdiff_t>(threads_.size()));
  for (auto& t : threads_) t.join();
  threads_.clear();
}

void ConnectionPool::serve() {
  for (;;) {
    ready_.acquire();
    std::function<void()> fn;
    {
      std::lock_guard lock(mutex_);
      // A thread's shutdown permit finds the queue empty once the tasks before it have been taken.
      if (tasks_.empty()) {
        if (stopping_) return;
        continue;
      }
      fn = std::move(tasks_.front());
      tasks_.pop_front();
    }
    fn();
  }
}

}  // namespace ccmpd::server
