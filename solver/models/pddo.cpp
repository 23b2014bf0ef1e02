#include "models/pddo.hpp"

#include <Eigen/Dense>

#include <cmath>

namespace ccmpd::pddo {

namespace {

// The second-order monomial bases on s = xi / delta: first the Dim first-order terms, then the
// second-order ones (2D: s1^2/2, s1 s2, s2^2/2; 3D: s1^2/2, s2^2/2, s3^2/2, s1 s2, s2 s3, s3 s1).
Eigen::Matrix<double, 5, 1> basis(const std::array<double, 2>& s) {
  Eigen::Matrix<double, 5, 1> P;
  P << s[0], s[1], 0.5 * s[0] * s[0], s[0] * s[1], 0.5 * s[1] * s[1];
  return P;
}
Eigen::Matrix<double, 9, 1> basis(const std::array<double, 3>& s) {
  Eigen::Matrix<double, 9, 1> P;
  P << s[0], s[1], s[2], 0.5 * s[0] * s[0], 0.5 * s[1] * s[1], 0.5 * s[2] * s[2], s[0] * s[1], s[1] * s[2], s[2] * s[0];
  return P;
}

/// The PDDO of one family, written once for both bases: with P(s) on s = xi / delta (so that the
/// monomials are O(1) and A is well scaled whatever the units), A = sum_j w_j P P^T and
/// d = A^-1 sum_j w_j P (u_j - u_i); derivatives of order k are d / delta^k. `family(visit)` calls
/// visit(xi, w, q) for every alive bond of the node. Zeros where A is singular.
template <std::size_t Dim, int Nb, class Family>
std::array<double, Dim * Nb> family_derivatives(Family&& family, const std::vector<double>& u, std::size_t p, double delta) {
  Eigen::Matrix<double, Nb, Nb> A = Eigen::Matrix<double, Nb, Nb>::Zero();
  Eigen::Matrix<double, Nb, static_cast<int>(Dim)> b = Eigen::Matrix<double, Nb, static_cast<int>(Dim)>::Zero();
  family([&](const std::array<double, Dim>& xi, double w, std::size_t q) {
    std::array<double, Dim> s{};
    for (std::size_t a = 0; a < Dim; ++a) s[a] = xi[a] / delta;
    const Eigen::Matrix<double, Nb, 1> P = basis(s);
    A.noalias() += w * P * P.transpose();
    for (std::size_t k = 0; k < Dim; ++k) b.col(static_cast<Eigen::Index>(k)) += w * P * (u[Dim * q + k] - u[Dim * p + k]);
  });
  std::array<double, Dim * Nb> out{};
  Eigen::FullPivLU<Eigen::Matrix<double, Nb, Nb>> lu(A);
  if (lu.rank() < Nb) return out;
  const Eigen::Matrix<double, Nb, static_cast<int>(Dim)> d = lu.solve(b);
  for (std::size_t k = 0; k < Dim; ++k)
    for (int a = 0; a < Nb; ++a)
      out[Nb * k + static_cast<std::size_t>(a)] = d(a, static_cast<Eigen::Index>(k)) / (a < static_cast<int>(Dim) ? delta : delta * delta);
  return out;
}

// D2 (90) per node: the sum of |second derivatives| (entries Dim .. Nb-1 of each component).
template <std::size_t Dim, int Nb, class Derivatives>
std::vector<double> d2_of(std::size_t nodes, Derivatives&& derivatives_at) {
  std::vector<double> D(nodes, 0.0);
#pragma omp parallel for schedule(static)
  for (long long pp = 0; pp < static_cast<long long>(nodes); ++pp) {
    const auto p = static_cast<std::size_t>(pp);
    const auto d = derivatives_at(p);
    double sum = 0.0;
    for (std::size_t k = 0; k < Dim; ++k)
      for (std::size_t a = Dim; a < static_cast<std::size_t>(Nb); ++a) sum += std::fabs(d[Nb * k + a]);
    D[p] = sum;
  }
  return D;
}

}  // namespace

std::array<double, 10> derivatives(const lps::Model& m, const std::vector<double>& u, std::size_t p) {
  const std::size_t S = m.S();
  return family_derivatives<2, 5>(
      [&](auto&& visit) {
        for (std::size_t s = 0; s < S; ++s) {
          if (!m.bond_alive(p, s)) continue;
          const std::array<double, 2> xi{m.stencil[s].di * m.grid.dx, m.stencil[s].dj * m.grid.dx};
          visit(xi, gaussian_weight(m.r[s], m.delta) * m.stencil[s].area, static_cast<std::size_t>(m.neighbour(p, s)));
        }
      },
      u, p, m.delta);
}

std::vector<double> d2_indicator(const lps::Model& m, const std::vector<double>& u) {
  return d2_of<2, 5>(m.nodes(), [&](std::size_t p) { return derivatives(m, u, p); });
}

std::array<double, 27> derivatives_3d(const lps3d::Model& m, const std::vector<double>& u, std::size_t p) {
  if (m.core(p) < 0) return {};
  const std::size_t S = m.S();
  const double dx = m.mesh.dx;
  return family_derivatives<3, 9>(
      [&](auto&& visit) {
        for (std::size_t s = 0; s < S; ++s) {
          if (!m.bond_alive(p, s)) continue;
          const long q = m.neighbour(p, s);
          if (q < 0) continue;
          const auto& o = m.stencil.off[s];
          const std::array<double, 3> xi{o[0] * dx, o[1] * dx, o[2] * dx};
          visit(xi, gaussian_weight(m.stencil.r[s], m.delta) * m.V, static_cast<std::size_t>(q));
        }
      },
      u, p, m.delta);
}

std::vector<double> d2_indicator_3d(const lps3d::Model& m, const std::vector<double>& u) {
  return d2_of<3, 9>(m.nodes(), [&](std::size_t p) { return derivatives_3d(m, u, p); });
}

}  // namespace ccmpd::pddo
