#pragma once
// Timing and memory probes shared by the benchmarks (not tests; docs/benchmarks.md).
#include <sys/resource.h>

#include <fstream>
#include <sstream>
#include <string>

#include "core/elapsed.hpp"
#include "scenes/run.hpp"

namespace ccmpd::bench {

/// The peak resident set of this process so far, in MB (getrusage ru_maxrss).
inline double peak_rss_mb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_maxrss) / 1024.0;
}

/// The spec in file `path`, parsed and checked at the boundary as `ccmpd run` does.
inline Outcome<Spec> read_spec_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return parse_spec_text(text.str());
}

}  // namespace ccmpd::bench
