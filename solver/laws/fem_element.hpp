#pragma once
// Element laws: element -> element stiffness block, pure functions.
#include <array>

namespace ccmpd {

/// Two-node linear bar element: k = EA/L [[1, -1], [-1, 1]] (the l = EA/dx of system (7)).
inline std::array<double, 4> bar_element_stiffness(double E, double A, double L) {
  const double k = E * A / L;
  return {k, -k, -k, k};
}

}  // namespace ccmpd
