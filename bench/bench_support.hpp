#pragma once
// Timing and memory probes shared by the benchmarks (not tests; docs/benchmarks.md).
#include <sys/resource.h>

#include "core/elapsed.hpp"

namespace ccmpd::bench {

/// The peak resident set of this process so far, in MB (getrusage ru_maxrss).
inline double peak_rss_mb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_maxrss) / 1024.0;
}

}  // namespace ccmpd::bench
