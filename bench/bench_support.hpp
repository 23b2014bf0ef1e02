#pragma once
// Timing and memory probes shared by the benchmarks (not tests; docs/benchmarks.md).
#include <sys/resource.h>

#include <chrono>

namespace ccmpd::bench {

using Clock = std::chrono::steady_clock;

inline double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

/// The peak resident set of this process so far, in MB (getrusage ru_maxrss).
inline double peak_rss_mb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_maxrss) / 1024.0;
}

}  // namespace ccmpd::bench
