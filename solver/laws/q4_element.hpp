#pragma once
// Four-node bilinear plane-stress element on a square cell: pure function -> 8x8 stiffness.
#include <array>
#include <cmath>

namespace ccmpd {

/// Corner order of a Q4 cell with lower-left node (i, j): 0 (i, j), 1 (i+1, j), 2 (i+1, j+1),
/// 3 (i, j+1); natural coordinates (-1,-1), (1,-1), (1,1), (-1,1).
inline constexpr std::array<std::array<int, 2>, 4> q4_corners{{{0, 0}, {1, 0}, {1, 1}, {0, 1}}};

/// Q4 plane-stress stiffness, dofs (u_0, v_0, u_1, v_1, ..., u_3, v_3), row-major 8x8:
/// K = h * integral over the cell of B^T D B dA with D = E/(1 - nu^2) [[1, nu, 0], [nu, 1, 0],
/// [0, 0, (1 - nu)/2]] (A.18, engineering shear strain) and B from the bilinear shape functions
/// N_a = (1 + xi xi_a)(1 + eta eta_a)/4. 2x2 Gauss points (+-1/sqrt 3) integrate it exactly for a
/// square (the paper's "exact integration" [81]); for a square K does not depend on the edge length.
inline std::array<double, 64> q4_plane_stress_stiffness(double E, double nu, double thickness) {
  const double s[4] = {-1, 1, 1, -1}, t[4] = {-1, -1, 1, 1};
  const double f = E / (1.0 - nu * nu);
  const double D[3][3] = {{f, f * nu, 0}, {f * nu, f, 0}, {0, 0, f * (1.0 - nu) / 2.0}};
  const double g = 1.0 / std::sqrt(3.0);
  std::array<double, 64> K{};
  // Edge a: dN/dx = (2/a) dN/dxi, dA = (a^2/4) dxi deta; a cancels, so take a = 2.
  for (double xi : {-g, g})
    for (double eta : {-g, g}) {
      double B[3][8] = {};
      for (int a = 0; a < 4; ++a) {
        const double dNx = 0.25 * s[a] * (1 + eta * t[a]);
        const double dNy = 0.25 * t[a] * (1 + xi * s[a]);
        B[0][2 * a] = dNx;
        B[1][2 * a + 1] = dNy;
        B[2][2 * a] = dNy;
        B[2][2 * a + 1] = dNx;
      }
      for (int p = 0; p < 8; ++p)
        for (int q = 0; q < 8; ++q) {
          double v = 0;
          for (int k = 0; k < 3; ++k)
            for (int l = 0; l < 3; ++l) v += B[k][p] * D[k][l] * B[l][q];
          K[static_cast<std::size_t>(8 * p + q)] += thickness * v;  // Gauss weights 1, |J| = 1
        }
    }
  return K;
}

}  // namespace ccmpd
