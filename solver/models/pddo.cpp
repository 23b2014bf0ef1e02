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

/// P(xi / delta): the basis on the scaled offset (the monomials O(1) whatever the units).
template <std::size_t Dim, int Nb>
Eigen::Matrix<double, Nb, 1> scaled_basis(const std::array<double, Dim>& xi, double delta) {
  std::array<double, Dim> s{};
  for (std::size_t a = 0; a < Dim; ++a) s[a] = xi[a] / delta;
  return basis(s);
}

/// The moment matrix A = sum_j w_j P P^T over what `family(visit)` visits, in its order.
template <std::size_t Dim, int Nb, class Family>
Eigen::Matrix<double, Nb, Nb> moment_matrix(Family&& family, double delta) {
  Eigen::Matrix<double, Nb, Nb> A = Eigen::Matrix<double, Nb, Nb>::Zero();
  family([&](const std::array<double, Dim>& xi, double w, std::size_t) {
    const Eigen::Matrix<double, Nb, 1> P = scaled_basis<Dim, Nb>(xi, delta);
    A.noalias() += w * P * P.transpose();
  });
  return A;
}

/// The factorized moment matrix of a node whose family is the whole stencil (every bond alive,
/// every neighbour in the model): the same for every such node, so factorized once.
template <int Nb>
struct FullFamily {
  std::size_t bonds = 0;
  Eigen::FullPivLU<Eigen::Matrix<double, Nb, Nb>> lu;
};

/// FullFamily of a stencil, `stencil(visit)` visiting each of its bonds (xi, w) in stencil order.
template <std::size_t Dim, int Nb, class Stencil>
FullFamily<Nb> full_family(double delta, Stencil&& stencil) {
  FullFamily<Nb> f;
  stencil([&](const std::array<double, Dim>&, double, std::size_t) { ++f.bonds; });
  f.lu.compute(moment_matrix<Dim, Nb>(stencil, delta));
  return f;
}

/// The PDDO of one family, written once for both bases: with P(s) on s = xi / delta (so that the
/// monomials are O(1) and A is well scaled whatever the units), A = sum_j w_j P P^T and
/// d = A^-1 sum_j w_j P (u_j - u_i); derivatives of order k are d / delta^k. `family(visit)` calls
/// visit(xi, w, q) for every alive bond of the node. Zeros where A is singular. A node that visits
/// as many bonds as `full` has (the whole stencil, in stencil order) takes its factorization: the
/// same A summed in the same order, so the same numbers, without the Nb^2 work per bond.
template <std::size_t Dim, int Nb, class Family>
std::array<double, Dim * Nb> family_derivatives(Family&& family, const std::vector<double>& u, std::size_t p, double delta,
                                                const FullFamily<Nb>* full = nullptr) {
  Eigen::Matrix<double, Nb, static_cast<int>(Dim)> b = Eigen::Matrix<double, Nb, static_cast<int>(Dim)>::Zero();
  std::size_t bonds = 0;
  family([&](const std::array<double, Dim>& xi, double w, std::size_t q) {
    const Eigen::Matrix<double, Nb, 1> P = scaled_basis<Dim, Nb>(xi, delta);
    for (std::size_t k = 0; k < Dim; ++k) b.col(static_cast<Eigen::Index>(k)) += w * P * (u[Dim * q + k] - u[Dim * p + k]);
    ++bonds;
  });
  Eigen::FullPivLU<Eigen::Matrix<double, Nb, Nb>> own;
  const Eigen::FullPivLU<Eigen::Matrix<double, Nb, Nb>>* lu = &own;
  if (full && bonds == full->bonds)
    lu = &full->lu;
  else
    own.compute(moment_matrix<Dim, Nb>(family, delta));
  std::array<double, Dim * Nb> out{};
  if (lu->rank() < Nb) return out;
  const Eigen::Matrix<double, Nb, static_cast<int>(Dim)> d = lu->solve(b);
  for (std::size_t k = 0; k < Dim; ++k)
    for (int a = 0; a < Nb; ++a)
      out[Nb * k + static_cast<std::size_t>(a)] = d(a, static_cast<Eigen::Index>(k)) / (a < static_cast<int>(Dim) ? delta : delta * delta);
  return out;
}

// D2 (90) per node of [first, last): the sum of |second derivatives| (entries Dim .. Nb-1 of each component).
template <std::size_t Dim, int Nb, class Derivatives>
std::vector<double> d2_of(std::size_t first, std::size_t last, Derivatives&& derivatives_at) {
  std::vector<double> D(last - first, 0.0);
#pragma omp parallel for schedule(static)
  for (long long pp = static_cast<long long>(first); pp < static_cast<long long>(last); ++pp) {
    const auto p = static_cast<std::size_t>(pp);
    const auto d = derivatives_at(p);
    double sum = 0.0;
    for (std::size_t k = 0; k < Dim; ++k)
      for (std::size_t a = Dim; a < static_cast<std::size_t>(Nb); ++a) sum += std::fabs(d[Nb * k + a]);
    D[p - first] = sum;
  }
  return D;
}

// The alive bonds of node p, as family_derivatives visits them (stencil order).
auto family_2d(const lps::Model& m, std::size_t p) {
  return [&m, p](auto&& visit) {
    for (std::size_t s = 0; s < m.S(); ++s) {
      if (!m.bond_alive(p, s)) continue;
      const std::array<double, 2> xi{m.stencil[s].di * m.grid.dx, m.stencil[s].dj * m.grid.dx};
      visit(xi, gaussian_weight(m.r[s], m.delta) * m.stencil[s].area, static_cast<std::size_t>(m.neighbour(p, s)));
    }
  };
}
// w(s) = gaussian_weight(|xi_s|) V of each bond of the 3D stencil (the same for every node).
std::vector<double> bond_weights_3d(const lps3d::Model& m) {
  std::vector<double> w(m.S());
  for (std::size_t s = 0; s < w.size(); ++s) w[s] = gaussian_weight(m.stencil.r[s], m.delta) * m.V;
  return w;
}
auto family_3d(const lps3d::Model& m, const std::vector<double>& w, std::size_t p) {
  return [&m, &w, p](auto&& visit) {
    const double dx = m.mesh.dx;
    for (std::size_t s = 0; s < m.S(); ++s) {
      if (!m.bond_alive(p, s)) continue;
      const long q = m.neighbour(p, s);
      if (q < 0) continue;
      const auto& o = m.stencil.off[s];
      const std::array<double, 3> xi{o[0] * dx, o[1] * dx, o[2] * dx};
      visit(xi, w[s], static_cast<std::size_t>(q));
    }
  };
}

}  // namespace

std::array<double, 10> derivatives(const lps::Model& m, const std::vector<double>& u, std::size_t p) {
  return family_derivatives<2, 5>(family_2d(m, p), u, p, m.delta);
}

std::vector<double> d2_indicator(const lps::Model& m, const std::vector<double>& u) { return d2_indicator(m, u, 0, m.nodes()); }

std::vector<double> d2_indicator(const lps::Model& m, const std::vector<double>& u, std::size_t first, std::size_t last) {
  const auto full = full_family<2, 5>(m.delta, [&](auto&& visit) {
    for (std::size_t s = 0; s < m.S(); ++s)
      visit(std::array<double, 2>{m.stencil[s].di * m.grid.dx, m.stencil[s].dj * m.grid.dx}, gaussian_weight(m.r[s], m.delta) * m.stencil[s].area,
            std::size_t{0});
  });
  return d2_of<2, 5>(first, last, [&](std::size_t p) { return family_derivatives<2, 5>(family_2d(m, p), u, p, m.delta, &full); });
}

std::array<double, 27> derivatives_3d(const lps3d::Model& m, const std::vector<double>& u, std::size_t p) {
  if (m.core(p) < 0) return {};
  const std::vector<double> w = bond_weights_3d(m);
  return family_derivatives<3, 9>(family_3d(m, w, p), u, p, m.delta);
}

std::vector<double> d2_indicator_3d(const lps3d::Model& m, const std::vector<double>& u) { return d2_indicator(m, u, 0, m.nodes()); }

std::vector<double> d2_indicator(const lps3d::Model& m, const std::vector<double>& u, std::size_t first, std::size_t last) {
  const double dx = m.mesh.dx;
  const std::vector<double> w = bond_weights_3d(m);
  const auto full = full_family<3, 9>(m.delta, [&](auto&& visit) {
    for (std::size_t s = 0; s < m.S(); ++s) {
      const auto& o = m.stencil.off[s];
      visit(std::array<double, 3>{o[0] * dx, o[1] * dx, o[2] * dx}, w[s], std::size_t{0});
    }
  });
  return d2_of<3, 9>(first, last, [&](std::size_t p) {
    return m.core(p) < 0 ? std::array<double, 27>{} : family_derivatives<3, 9>(family_3d(m, w, p), u, p, m.delta, &full);
  });
}

}  // namespace ccmpd::pddo
