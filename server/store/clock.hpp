#pragma once
// Time seam: the store stamps rows and leases with Clock::now(); tests pass a FakeClock.
#include <chrono>

namespace ccmpd::server {

class Clock {
 public:
  virtual ~Clock() = default;
  /// Seconds since the Unix epoch.
  virtual double now() const = 0;
};

class SystemClock final : public Clock {
 public:
  double now() const override {
    using namespace std::chrono;
    return duration<double>(system_clock::now().time_since_epoch()).count();
  }
};

/// Manually advanced clock for tests.
class FakeClock final : public Clock {
 public:
  explicit FakeClock(double t = 1.0e9) : t_(t) {}
  double now() const override { return t_; }
  void advance(double seconds) { t_ += seconds; }

 private:
  double t_;
};

}  // namespace ccmpd::server
