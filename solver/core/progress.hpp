#pragma once
// Progress reporting and cancellation, passed into every run (no globals).
#include <string_view>

namespace ccmpd {

class Progress {
 public:
  virtual ~Progress() = default;
  /// fraction in [0, 1] of the whole run; stage names what is being done.
  virtual void report(double fraction, std::string_view stage) = 0;
  /// Long loops poll this and stop with ErrorKind::cancelled.
  virtual bool cancel_requested() const { return false; }
};

class NullProgress final : public Progress {
 public:
  void report(double, std::string_view) override {}
};

}  // namespace ccmpd
