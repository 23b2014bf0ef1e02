#pragma once
// Micromodulus constants of the linear bond-based model, calibrated to the classical model.
#include <cmath>
#include <numbers>

namespace ccmpd {

/// 1D: c(|xi|) = c / |xi|^alpha with c = (3 - alpha) E / delta^(3 - alpha)   (A.12); alpha < 3.
/// For alpha = 1 this is c = 2E/delta^2, eq. (78).
inline double micromodulus_1d(double E, double delta, double alpha) {
  return (3.0 - alpha) * E / std::pow(delta, 3.0 - alpha);
}

/// 2D plane stress: lambda(|xi|) = c / |xi|^alpha with c = 3 (6 - alpha) E / (pi delta^(6 - alpha))
/// (A.31); alpha < 6. For alpha = 3: c = 9E/(pi delta^3), eq. (85) without gamma.
inline double micromodulus_2d(double E, double delta, double alpha) {
  return 3.0 * (6.0 - alpha) * E / (std::numbers::pi * std::pow(delta, 6.0 - alpha));
}

/// 1D leading coefficient of the traction discrepancy (35): tau - t = K delta^2 u''' with
/// K = (1/12) (3 - alpha)/(5 - alpha) E.
inline double traction_discrepancy_1d(double E, double alpha) {
  return (3.0 - alpha) / (5.0 - alpha) * E / 12.0;
}

}  // namespace ccmpd
