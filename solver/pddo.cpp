#include "pddo.hpp"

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

}  // namespace ccmpd::pddo
