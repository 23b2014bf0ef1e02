#pragma once
// Eight-node trilinear hexahedron (isotropic linear elasticity) on an axis-aligned box cell of
// edges (hx, hy, hz): pure function -> 24x24 stiffness. Used by the 3D scenes, whose
// structured meshes are graded outside the uniform core, so the edges differ from cell to cell.
#include <array>
#include <cmath>
#include <cstddef>

namespace ccmpd {

/// Corner order of a hex cell with lowest node (i, j, k): 0 (0,0,0), 1 (1,0,0), 2 (1,1,0),
/// 3 (0,1,0), 4 (0,0,1), 5 (1,0,1), 6 (1,1,1), 7 (0,1,1) (offsets along x, y, z); natural
/// coordinates (xi, eta, zeta) = 2 * offset - 1.
inline constexpr std::array<std::array<int, 3>, 8> hex8_corners{
    {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}}};

/// Isotropic elasticity matrix in Voigt order (xx, yy, zz, xy, yz, zx), engineering shear strains:
/// D = lambda 1 1^T + mu diag(2, 2, 2, 1, 1, 1), lambda = E nu / ((1 + nu)(1 - 2 nu)),
/// mu = E / (2 (1 + nu)) (Navier equation of the CCM region, Ongaro et al. 2021 section 5).
inline std::array<std::array<double, 6>, 6> isotropic_elasticity_3d(double E, double nu) {
  const double lambda = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
  const double mu = E / (2.0 * (1.0 + nu));
  std::array<std::array<double, 6>, 6> D{};
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) D[a][b] = lambda;
    D[a][a] += 2.0 * mu;
    D[a + 3][a + 3] = mu;
  }
  return D;
}

/// Hex8 stiffness, dofs (u_0, v_0, w_0, u_1, ..., w_7), row-major 24x24:
/// K = integral over the box of B^T D B dV with the trilinear shape functions
/// N_a = (1 + xi xi_a)(1 + eta eta_a)(1 + zeta zeta_a) / 8, 2x2x2 Gauss points (+-1/sqrt 3),
/// which integrate it exactly on a box (Jacobian diag(hx, hy, hz)/2, constant).
inline std::array<double, 576> hex8_stiffness(double E, double nu, double hx, double hy, double hz) {
  const auto D = isotropic_elasticity_3d(E, nu);
  const double g = 1.0 / std::sqrt(3.0);
  const double jx = 2.0 / hx, jy = 2.0 / hy, jz = 2.0 / hz;  // d(natural)/d(physical)
  const double detJ = hx * hy * hz / 8.0;                      // Gauss weights are 1
  std::array<double, 576> K{};
  for (double xi : {-g, g})
    for (double eta : {-g, g})
      for (double zeta : {-g, g}) {
        double B[6][24] = {};
        for (int a = 0; a < 8; ++a) {
          const double sa = 2.0 * hex8_corners[static_cast<std::size_t>(a)][0] - 1.0;
          const double ta = 2.0 * hex8_corners[static_cast<std::size_t>(a)][1] - 1.0;
          const double ra = 2.0 * hex8_corners[static_cast<std::size_t>(a)][2] - 1.0;
          const double dx = 0.125 * sa * (1 + eta * ta) * (1 + zeta * ra) * jx;
          const double dy = 0.125 * ta * (1 + xi * sa) * (1 + zeta * ra) * jy;
          const double dz = 0.125 * ra * (1 + xi * sa) * (1 + eta * ta) * jz;
          B[0][3 * a] = dx;
          B[1][3 * a + 1] = dy;
          B[2][3 * a + 2] = dz;
          B[3][3 * a] = dy;
          B[3][3 * a + 1] = dx;
          B[4][3 * a + 1] = dz;
          B[4][3 * a + 2] = dy;
          B[5][3 * a] = dz;
          B[5][3 * a + 2] = dx;
        }
        double DB[6][24];
        for (int k = 0; k < 6; ++k)
          for (int q = 0; q < 24; ++q) {
            double v = 0;
            for (int l = 0; l < 6; ++l) v += D[static_cast<std::size_t>(k)][static_cast<std::size_t>(l)] * B[l][q];
            DB[k][q] = v;
          }
        for (int p = 0; p < 24; ++p)
          for (int q = 0; q < 24; ++q) {
            double v = 0;
            for (int k = 0; k < 6; ++k) v += B[k][p] * DB[k][q];
            K[static_cast<std::size_t>(24 * p + q)] += detJ * v;
          }
      }
  return K;
}

}  // namespace ccmpd
