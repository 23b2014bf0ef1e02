#include "models/pddo.hpp"

#include <Eigen/Dense>

#include <cmath>

namespace ccmpd::pddo {

std::array<double, 10> derivatives(const lps::Model& m, const std::vector<double>& u, std::size_t p) {
  const std::size_t S = m.S();
  Eigen::Matrix<double, 5, 5> A = Eigen::Matrix<double, 5, 5>::Zero();
  Eigen::Matrix<double, 5, 2> b = Eigen::Matrix<double, 5, 2>::Zero();
  for (std::size_t s = 0; s < S; ++s) {
    if (m.alive[p * S + s] == 0) continue;
    const auto q = static_cast<std::size_t>(m.neighbour(p, s));
    const double x1 = m.stencil[s].di * m.grid.dx, x2 = m.stencil[s].dj * m.grid.dx;
    Eigen::Matrix<double, 5, 1> P;
    P << x1, x2, 0.5 * x1 * x1, x1 * x2, 0.5 * x2 * x2;
    const double w = gaussian_weight(m.r[s], m.delta) * m.stencil[s].area;
    A += w * P * P.transpose();
    b.col(0) += w * P * (u[2 * q] - u[2 * p]);
    b.col(1) += w * P * (u[2 * q + 1] - u[2 * p + 1]);
  }
  std::array<double, 10> out{};
  Eigen::FullPivLU<Eigen::Matrix<double, 5, 5>> lu(A);
  if (lu.rank() < 5) return out;
  const Eigen::Matrix<double, 5, 2> d = lu.solve(b);
  for (int k = 0; k < 2; ++k)
    for (int a = 0; a < 5; ++a) out[static_cast<std::size_t>(5 * k + a)] = d(a, k);
  return out;
}

std::vector<double> d2_indicator(const lps::Model& m, const std::vector<double>& u) {
  std::vector<double> D(m.nodes(), 0.0);
#pragma omp parallel for schedule(static)
  for (long long pp = 0; pp < static_cast<long long>(m.nodes()); ++pp) {
    const auto p = static_cast<std::size_t>(pp);
    const auto d = derivatives(m, u, p);
    D[p] = std::fabs(d[2]) + std::fabs(d[3]) + std::fabs(d[4]) + std::fabs(d[7]) + std::fabs(d[8]) + std::fabs(d[9]);
  }
  return D;
}

std::array<double, 27> derivatives_3d(const lps3d::Model& m, const std::vector<double>& u, std::size_t p) {
  std::array<double, 27> out{};
  if (m.core(p) < 0) return out;
  const std::size_t S = m.S();
  const double dx = m.mesh.dx, h = m.delta;
  Eigen::Matrix<double, 9, 9> A = Eigen::Matrix<double, 9, 9>::Zero();
  Eigen::Matrix<double, 9, 3> b = Eigen::Matrix<double, 9, 3>::Zero();
  for (std::size_t s = 0; s < S; ++s) {
    if (!m.bond_alive(p, s)) continue;
    const long q = m.neighbour(p, s);
    if (q < 0) continue;
    const auto qq = static_cast<std::size_t>(q);
    const auto& o = m.stencil.off[s];
    // xi / delta: the monomials are O(1), so that A is well scaled.
    const double x1 = o[0] * dx / h, x2 = o[1] * dx / h, x3 = o[2] * dx / h;
    Eigen::Matrix<double, 9, 1> P;
    P << x1, x2, x3, 0.5 * x1 * x1, 0.5 * x2 * x2, 0.5 * x3 * x3, x1 * x2, x2 * x3, x3 * x1;
    const double w = gaussian_weight(m.stencil.r[s], m.delta) * m.V;
    A.noalias() += w * P * P.transpose();
    for (std::size_t k = 0; k < 3; ++k) b.col(static_cast<Eigen::Index>(k)) += w * P * (u[3 * qq + k] - u[3 * p + k]);
  }
  Eigen::FullPivLU<Eigen::Matrix<double, 9, 9>> lu(A);
  if (lu.rank() < 9) return out;
  const Eigen::Matrix<double, 9, 3> d = lu.solve(b);
  for (int k = 0; k < 3; ++k)
    for (int a = 0; a < 9; ++a) out[static_cast<std::size_t>(9 * k + a)] = d(a, k) / (a < 3 ? h : h * h);
  return out;
}

std::vector<double> d2_indicator_3d(const lps3d::Model& m, const std::vector<double>& u) {
  std::vector<double> D(m.nodes(), 0.0);
#pragma omp parallel for schedule(static)
  for (long long pp = 0; pp < static_cast<long long>(m.nodes()); ++pp) {
    const auto p = static_cast<std::size_t>(pp);
    const auto d = derivatives_3d(m, u, p);
    double sum = 0.0;
    for (std::size_t k = 0; k < 3; ++k)
      for (std::size_t a = 3; a < 9; ++a) sum += std::fabs(d[9 * k + a]);
    D[p] = sum;
  }
  return D;
}

}  // namespace ccmpd::pddo
