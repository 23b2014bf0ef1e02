// Verification of the 3D linearized state-based PD law and its Hex8 coupling (issue 7): energy
// equivalence under uniform strain, patch tests in the coupled model (rigid motions, uniform and
// general linear strain: no ghost forces), assembled tangent against the laws and finite
// differences, the coupling rule in the rows, and the critical stretch.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "models/state_based_3d.hpp"

using namespace ccmpd;
using namespace ccmpd::lps3d;

namespace {

constexpr double kE = 35e9, kNu = 0.2;

// Graded cube [0, 0.2]^3 with a uniform core [0.03, 0.17]^3 (dx = 0.01) and a PD box
// [0.09, 0.11]^3 (m = 3, delta = 0.03): the PD nodes are 2 delta inside the core.
Model coupled_model(double dx = 0.01, double m = 3.0) {
  const auto mesh = mesh3d::make_graded_box({0.2, 0.2, 0.2}, {0.03, 0.03, 0.03}, {0.17, 0.17, 0.17}, dx, 1.3, 0.02);
  Model model = Model::make(mesh, kE, kNu, m * dx, 1.0, nullptr, nullptr);
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    const auto x = mesh.x(p);
    bool in = true;
    for (double v : x) in = in && v > 0.09 - 1e-9 && v < 0.11 + 1e-9;
    if (in) model.kind[p] = NodeKind::pd;
  }
  return model;
}

std::vector<double> linear_field(const Model& m, const double A[3][3], const double c[3]) {
  std::vector<double> u(3 * m.nodes());
  for (std::size_t p = 0; p < m.nodes(); ++p) {
    const auto x = m.mesh.x(p);
    for (int a = 0; a < 3; ++a) u[3 * p + static_cast<std::size_t>(a)] = c[a] + A[a][0] * x[0] + A[a][1] * x[1] + A[a][2] * x[2];
  }
  return u;
}

bool on_surface(const Model& m, std::size_t p) {
  const auto q = m.mesh.ijk(p);
  for (int a = 0; a < 3; ++a)
    if (q[static_cast<std::size_t>(a)] == 0 || q[static_cast<std::size_t>(a)] + 1 == m.mesh.n(a)) return true;
  return false;
}

std::vector<double> multiply(const CsrMatrix& K, const std::vector<double>& u) {
  Eigen::Map<const Eigen::VectorXd> U(u.data(), static_cast<Eigen::Index>(u.size()));
  const Eigen::VectorXd F = K * U;
  return {F.data(), F.data() + F.size()};
}

}  // namespace

TEST(StateBased3d, StencilOfMThreeHas122Neighbours) {
  const auto st = make_stencil(0.0075, 0.0025);
  EXPECT_EQ(st.size(), 122u);  // integer points with i^2 + j^2 + k^2 <= 9, minus the origin
  for (std::size_t s = 0; s < st.size(); ++s) EXPECT_EQ(st.opposite[static_cast<std::size_t>(st.opposite[s])], static_cast<int>(s));
}

TEST(StateBased3d, UniformStrainEnergyEquivalence) {
  const Model model = coupled_model();
  const std::size_t p = model.mesh.index(model.mesh.core_lo[0] + 7, model.mesh.core_lo[1] + 7, model.mesh.core_lo[2] + 7);
  ASSERT_GE(model.core(p), 0);
  const double kappa = bulk_modulus(kE, kNu), mu = shear_modulus(kE, kNu);
  const double c[3] = {1e-3, -2e-3, 3e-4};
  // Pure dilatation: theta = tr(eps) and W = kappa theta^2/2 exactly (cubic-symmetric family).
  {
    const double A[3][3] = {{2e-4, 0, 0}, {0, 2e-4, 0}, {0, 0, 2e-4}};
    const auto u = linear_field(model, A, c);
    EXPECT_NEAR(dilatation(model, u, p), 6e-4, 1e-15);
    const double W = 0.5 * kappa * 6e-4 * 6e-4;
    EXPECT_NEAR(node_energy_density(model, u, p), W, 1e-12 * W);
  }
  // General strain: theta is still exact; the deviatoric part matches mu eps_d : eps_d to the
  // lattice's fourth-moment anisotropy (full volumes, m = 3).
  const double A[3][3] = {{1e-4, 3e-5, -2e-5}, {3e-5, -4e-5, 6e-5}, {-2e-5, 6e-5, 2.5e-5}};
  const auto u = linear_field(model, A, c);
  const double tr = A[0][0] + A[1][1] + A[2][2];
  EXPECT_NEAR(dilatation(model, u, p), tr, 1e-15);
  double dd = 0;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      const double d = A[a][b] - (a == b ? tr / 3.0 : 0.0);
      dd += d * d;
    }
  const double W_classical = 0.5 * kappa * tr * tr + mu * dd;
  const double W = node_energy_density(model, u, p);
  std::printf("3D LPS energy density / classical (m = 3, general strain): %.6f\n", W / W_classical);
  EXPECT_NEAR(W / W_classical, 1.0, 0.03);
  EXPECT_NE(W, W_classical);  // the discrete sum is not the integral: a real comparison
}

TEST(StateBased3d, PatchTestsLeaveNoGhostForces) {
  const Model model = coupled_model();
  const CsrMatrix K = assemble(model);
  struct Case { const char* name; double A[3][3]; double c[3]; bool rigid; };
  const Case cases[] = {
      {"translation", {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}}, {1e-3, -2e-3, 5e-4}, true},
      {"rotation", {{0, -1e-4, 2e-4}, {1e-4, 0, -3e-4}, {-2e-4, 3e-4, 0}}, {0, 0, 0}, true},
      {"uniform strain", {{1e-3, 0, 0}, {0, -2e-4, 0}, {0, 0, -2e-4}}, {0, 0, 0}, false},
      {"general linear", {{1e-3, 2e-4, -3e-4}, {5e-4, -7e-4, 1e-4}, {-2e-4, 3e-4, 4e-4}}, {1e-3, -2e-3, 5e-4}, false},
  };
  for (const auto& cs : cases) {
    const auto u = linear_field(model, cs.A, cs.c);
    const auto F = multiply(K, u);
    double interior = 0, boundary = 0, pd = 0;
    for (std::size_t p = 0; p < model.nodes(); ++p) {
      const double f = std::sqrt(F[3 * p] * F[3 * p] + F[3 * p + 1] * F[3 * p + 1] + F[3 * p + 2] * F[3 * p + 2]);
      if (on_surface(model, p)) boundary = std::fmax(boundary, f);
      else interior = std::fmax(interior, f);
      if (model.kind[p] == NodeKind::pd) pd = std::fmax(pd, f);
    }
    const double scale = kE * 1e-3 * 0.01;  // E |grad u| dx^2: the size of one element force
    if (cs.rigid) {
      EXPECT_LT(std::fmax(interior, boundary), 1e-12 * scale) << cs.name;
    } else {
      EXPECT_GT(boundary, 1e-3 * scale) << cs.name;
      EXPECT_LT(interior, 1e-11 * scale) << cs.name;
      EXPECT_LT(pd, 1e-11 * scale) << cs.name;
    }
  }
}

TEST(StateBased3d, TangentMatchesLawsAndFiniteDifferences) {
  Model model = coupled_model();
  // Break a few bonds so that m_i and theta_i vary from node to node.
  const std::size_t p0 = model.mesh.index(model.mesh.core_lo[0] + 7, model.mesh.core_lo[1] + 7, model.mesh.core_lo[2] + 7);
  for (std::size_t s = 0; s < model.S(); s += 5) model.cut(p0, s);
  const CsrMatrix K = assemble(model);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-1e-4, 1e-4);
  std::vector<double> u(3 * model.nodes());
  for (auto& v : u) v = U(rng);
  const auto Ku = multiply(K, u);
  const auto Fl = reactions_from_laws(model, u);
  double diff = 0, top = 0;
  for (std::size_t d = 0; d < u.size(); ++d) {
    diff = std::fmax(diff, std::fabs(Ku[d] - Fl[d]));
    top = std::fmax(top, std::fabs(Fl[d]));
  }
  EXPECT_GT(top, 0.0);
  EXPECT_LT(diff, 1e-12 * top);
  // Columns of K against central differences of the law-evaluated force, for dofs of a PD node,
  // a FEM node in a PD family and a FEM node two horizons out.
  const std::size_t probes[] = {3 * p0 + 1, 3 * (p0 + 3) + 2, 3 * (p0 + 6)};
  const double h = 1e-6;
  for (std::size_t d : probes) {
    auto up = u, um = u;
    up[d] += h;
    um[d] -= h;
    const auto Fp = reactions_from_laws(model, up), Fm = reactions_from_laws(model, um);
    double err = 0, col = 0;
    for (std::size_t r = 0; r < u.size(); ++r) {
      const double fd = (Fp[r] - Fm[r]) / (2 * h);
      const double k = K.coeff(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(d));
      err = std::fmax(err, std::fabs(fd - k));
      col = std::fmax(col, std::fabs(k));
    }
    EXPECT_GT(col, 0.0) << "dof " << d;
    EXPECT_LT(err, 1e-6 * col) << "dof " << d;
  }
}

TEST(StateBased3d, RowsSplitIntoPairTermsAndDilatationWeights) {
  // K = L + H G: assemble_row_split's pair blocks (L) and weights on the dilatations (H), with
  // dilatation_terms (G), give K u to rounding; the dilatations are the law's; L of a PD row
  // stays within delta and H holds one weight per alive neighbour and the node itself.
  Model model = coupled_model();
  const std::size_t p0 = model.mesh.index(model.mesh.core_lo[0] + 7, model.mesh.core_lo[1] + 7, model.mesh.core_lo[2] + 7);
  for (std::size_t s = 0; s < model.S(); s += 5) model.cut(p0, s);
  const std::size_t n = model.nodes();
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-1e-4, 1e-4);
  std::vector<double> u(3 * n);
  for (auto& v : u) v = U(rng);
  std::vector<double> theta(n, 0.0);
  std::vector<DilatationTerm> terms;
  for (std::size_t k = 0; k < n; ++k) {
    dilatation_terms(model, k, terms);
    for (const auto& t : terms)
      for (std::size_t c = 0; c < 3; ++c) theta[k] += t.g[c] * u[3 * t.l + c];
  }
  double theta_diff = 0, theta_top = 0;
  for (std::size_t k = 0; k < n; ++k) {
    theta_diff = std::fmax(theta_diff, std::fabs(theta[k] - dilatation(model, u, k)));
    theta_top = std::fmax(theta_top, std::fabs(theta[k]));
  }
  EXPECT_GT(theta_top, 0.0);
  EXPECT_LT(theta_diff, 1e-12 * theta_top);
  const auto Ku = multiply(assemble(model), u);
  std::vector<RowBlock> local;
  std::vector<DilatationWeight> weights;
  double diff = 0, top = 0;
  std::size_t pd_rows = 0;
  for (std::size_t p = 0; p < n; ++p) {
    assemble_row_split(model, p, local, weights);
    std::array<double, 3> f{0, 0, 0};
    for (const auto& b : local)
      for (std::size_t r = 0; r < 3; ++r)
        for (std::size_t t = 0; t < 3; ++t) f[r] += b.b[3 * r + t] * u[3 * b.q + t];
    for (const auto& w : weights)
      for (std::size_t r = 0; r < 3; ++r) f[r] += w.a[r] * theta[w.k];
    for (std::size_t r = 0; r < 3; ++r) {
      diff = std::fmax(diff, std::fabs(f[r] - Ku[3 * p + r]));
      top = std::fmax(top, std::fabs(Ku[3 * p + r]));
    }
    if (model.kind[p] != NodeKind::pd) {
      EXPECT_TRUE(weights.empty()) << "FEM row " << p;
      continue;
    }
    ++pd_rows;
    std::size_t alive = 0;
    for (std::size_t s = 0; s < model.S(); ++s) alive += model.bond_alive(p, s) ? 1 : 0;
    EXPECT_EQ(weights.size(), alive + 1) << "PD row " << p;
    const auto xp = model.mesh.x(p);
    for (const auto& b : local) {
      const auto xq = model.mesh.x(b.q);
      const double d = std::hypot(xq[0] - xp[0], xq[1] - xp[1], xq[2] - xp[2]);
      EXPECT_LE(d, model.delta * (1 + 1e-9)) << "PD row " << p << " reaches " << b.q;
    }
  }
  EXPECT_GT(pd_rows, 0u);
  EXPECT_GT(top, 0.0);
  EXPECT_LT(diff, 1e-12 * top);
}

TEST(StateBased3d, RowsFollowTheCouplingRule) {
  // FEM rows are the pure-FEM rows; PD rows have no element terms (their entries change with E
  // only through kappa and mu of the PD law, and they reach 2 delta).
  Model coupled = coupled_model();
  Model fem = coupled;
  std::fill(fem.kind.begin(), fem.kind.end(), NodeKind::fem);
  const CsrMatrix Kc = assemble(coupled), Kf = assemble(fem);
  std::size_t fem_rows = 0, pd_rows = 0;
  for (std::size_t p = 0; p < coupled.nodes(); ++p)
    for (int r = 0; r < 3; ++r) {
      const auto row = static_cast<Eigen::Index>(3 * p + static_cast<std::size_t>(r));
      if (coupled.kind[p] == NodeKind::fem) {
        ++fem_rows;
        ASSERT_EQ(Kc.outerIndexPtr()[row + 1] - Kc.outerIndexPtr()[row], Kf.outerIndexPtr()[row + 1] - Kf.outerIndexPtr()[row]);
        const int oc = Kc.outerIndexPtr()[row], of = Kf.outerIndexPtr()[row];
        for (int k = 0; k < Kc.outerIndexPtr()[row + 1] - oc; ++k) {
          ASSERT_EQ(Kc.innerIndexPtr()[oc + k], Kf.innerIndexPtr()[of + k]);
          ASSERT_EQ(Kc.valuePtr()[oc + k], Kf.valuePtr()[of + k]);
        }
      } else {
        ++pd_rows;
        // reach: 2 delta = 6 cells -> far more columns than the 81 of a Hex8 row
        EXPECT_GT(Kc.outerIndexPtr()[row + 1] - Kc.outerIndexPtr()[row], 3 * 400);
      }
    }
  EXPECT_EQ(pd_rows, 3u * 27u);
  EXPECT_GT(fem_rows, pd_rows);
}

TEST(StateBased3d, CriticalStretch) {
  // nu = 1/4: the state-based choice equals the bond-based s0 = sqrt(5 G0/(9 kappa delta)).
  EXPECT_NEAR(critical_stretch(80, 35e9, 0.25, 0.0075) / critical_stretch_bond_based(80, 35e9, 0.25, 0.0075), 1.0, 1e-14);
  // The Brokenshire values (E = 35 GPa, nu = 0.2, G0 = 80 J/m^2, delta = 7.5 mm).
  const double kappa = 35e9 / (3 * 0.6), mu = 35e9 / 2.4;
  EXPECT_NEAR(critical_stretch(80, 35e9, 0.2, 0.0075), std::sqrt(80 / ((3 * mu + 81.0 / 256.0 * (kappa - 5 * mu / 3)) * 0.0075)), 1e-18);
  EXPECT_NEAR(critical_stretch_bond_based(80, 35e9, 0.2, 0.0075), std::sqrt(5 * 80 / (9 * kappa * 0.0075)), 1e-18);
  EXPECT_LT(critical_stretch(80, 35e9, 0.2, 0.0075), critical_stretch_bond_based(80, 35e9, 0.2, 0.0075));
}
