#pragma once
// Wall-clock seconds for the timings a result reports (steady clock: never jumps).
#include <chrono>

namespace ccmpd {

using Clock = std::chrono::steady_clock;

/// Wall seconds since t0.
inline double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

}  // namespace ccmpd
