#pragma once
// Bond laws: small pure functions of one bond, used by every assembler.
#include <cmath>

namespace ccmpd {

/// Linear bond-based micromodulus c(|xi|) = c / |xi|^alpha, eq. (A.9) (1D) and (A.29) (2D, lambda).
inline double micromodulus_at(double c, double alpha, double r) { return c / std::pow(r, alpha); }

/// 1D partial length: |[r - dx/2, r + dx/2] intersected with [-delta, delta]| for a neighbour at
/// distance r >= dx. For integer m this is the paper's partial-volume correction: dx for neighbours
/// closer than delta, dx/2 for the m-th neighbour at exactly delta, 0 beyond [79].
inline double partial_length(double r, double dx, double delta) {
  const double h = 0.5 * dx;
  const double hi = std::fmin(r + h, delta);
  const double lo = r - h;
  return hi > lo ? hi - lo : 0.0;
}

}  // namespace ccmpd
