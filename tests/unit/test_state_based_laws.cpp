// Linearized state-based PD (2D plane stress LPS): energy under uniform strain, patch tests,
// assembled K against the laws and against finite differences of the internal force, s0, PDDO.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

#include "models/pddo.hpp"
#include "models/state_based.hpp"

using namespace ccmpd;

namespace {
// 25 x 25 nodes, dx = 1, delta = 3 (m = 3); kinds: PD inside the box [6, 18]^2 ("coupled") or all.
lps::Model make_model(bool all_pd, double nu = 0.25, double m = 3.0) {
  const auto g = UniformGrid::make(2, {24.0, 24.0}, 1.0);
  auto model = lps::Model::make(g, 2.0, nu, 0.5, m);
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    const double x = model.x(p), y = model.y(p);
    if (all_pd || (x >= 6 && x <= 18 && y >= 6 && y <= 18)) model.kind[p] = NodeKind::pd;
  }
  return model;
}

std::vector<double> linear_field(const lps::Model& m, double exx, double eyy, double exy, double rot) {
  std::vector<double> u(2 * m.nodes());
  for (std::size_t p = 0; p < m.nodes(); ++p) {
    const double x = m.x(p) - 12, y = m.y(p) - 12;
    u[2 * p] = exx * x + (exy - rot) * y + 0.3;
    u[2 * p + 1] = (exy + rot) * x + eyy * y - 0.2;
  }
  return u;
}

double max_abs(const std::vector<double>& v) {
  double a = 0;
  for (double x : v) a = std::max(a, std::fabs(x));
  return a;
}
}  // namespace

TEST(StateBasedLaws, CriticalStretchReducesToBondBasedForNuOneThird) {
  EXPECT_NEAR(lps::critical_stretch(500, 2.4e9, 1.0 / 3.0, 0.15) / lps::critical_stretch_bond_based(500, 2.4e9, 0.15), 1.0, 1e-14);
  // nu = 0.25 (section 5.1): kappa' - 2 mu < 0 lowers the denominator, s0 rises a little.
  const double s = lps::critical_stretch(500, 2.4e9, 0.25, 0.15);
  EXPECT_NEAR(s, 1.37006e-3, 1e-8);  // by hand: sqrt(500 / (1.77582e9 * 0.15))
}

TEST(StateBasedLaws, ForceScalarIsTheDerivativeOfTheEnergy) {
  // One-bond check of t = dW/de at fixed theta-consistent state: W(e) with theta = (2/m) w r e A.
  const double kappa = 1.3, mu = 0.7, r = 1.5, A = 0.8, w = 1.0;
  const double m = lps::weighted_volume_term(w, r, A);  // the family is this one bond
  auto W = [&](double e) {
    const double th = lps_law::dilatation_term<2>(m, w, r, e, A);
    const double d = e - 0.5 * th * r;
    return lps_law::energy_density<2>(kappa, mu, m, th, w * d * d * A);
  };
  const double e = 0.01, h = 1e-6;
  const double th = lps_law::dilatation_term<2>(m, w, r, e, A);
  const double dWde = (W(e + h) - W(e - h)) / (2 * h);
  EXPECT_NEAR(dWde, lps_law::force_scalar<2>(kappa, mu, m, w, th, r, e) * A, 1e-9);
}

TEST(StateBasedLaws, EnergyDensityUnderUniformStrainMatchesPlaneStress) {
  // W_classical = 1/2 eps : C : eps (plane stress) = kappa' (tr eps)^2 / 2 + mu eps_d : eps_d.
  for (double m : {3.0, 6.0}) {
    const auto model = make_model(true, 0.25, m);
    const std::size_t p = model.grid.index(12, 12);
    const double exx = 1e-3, eyy = -4e-4, exy = 3e-4;  // engineering shear 2 exy
    const auto u = linear_field(model, exx, eyy, exy, 0.0);
    const double E = model.E, nu = model.nu;
    const double Wc = 0.5 * E / (1 - nu * nu) * (exx * exx + eyy * eyy + 2 * nu * exx * eyy) + 0.5 * E / (2 * (1 + nu)) * 4 * exy * exy;
    const double W = lps::node_energy_density(model, u, p);
    // Discrete families on a square lattice are not exactly isotropic (shear part): 1.0103 at m = 3.
    EXPECT_NEAR(W / Wc, 1.0, m == 3.0 ? 2e-2 : 1e-2) << "m = " << m;
    std::cout << "[ report ] 2D LPS energy density / classical, m = " << m << ": " << W / Wc << "\n";
    // Pure dilatation: the dilatation is exact on any symmetric family, so is W.
    const auto ud = linear_field(model, 1e-3, 1e-3, 0.0, 0.0);
    const double Wd = 0.5 * E / (1 - nu * nu) * (2e-6 + 2 * nu * 1e-6);
    EXPECT_NEAR(lps::node_energy_density(model, ud, p) / Wd, 1.0, 1e-12);
  }
}

TEST(StateBasedPatch, RigidMotionGivesNoForceAnywhere) {
  auto model = make_model(false);
  model.cut(model.grid.index(12, 12), 3);  // a broken bond does not matter for rigid motion
  model.cell_active[5] = 0;
  const auto u = linear_field(model, 0, 0, 0, 1e-3);
  const auto F = lps::reactions_from_laws(model, u);
  EXPECT_LT(max_abs(F), 1e-15);
  const auto K = lps::assemble(model);
  Eigen::Map<const Eigen::VectorXd> U(u.data(), static_cast<Eigen::Index>(u.size()));
  EXPECT_LT((K * U).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(StateBasedPatch, UniformStrainGivesNoForceAwayFromTheBoundary) {
  const auto model = make_model(false);  // coupled: PD box [6, 18]^2 inside FEM
  const auto u = linear_field(model, 1e-3, -4e-4, 3e-4, 0.0);
  const auto F = lps::reactions_from_laws(model, u);
  double interior = 0, boundary = 0;
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    const double x = model.x(p), y = model.y(p);
    const bool deep = x >= 7 && x <= 17 && y >= 7 && y <= 17;  // families of the family inside the grid
    const double f = std::max(std::fabs(F[2 * p]), std::fabs(F[2 * p + 1]));
    if (deep || (model.kind[p] == NodeKind::fem && x > 0 && y > 0 && x < 24 && y < 24)) interior = std::max(interior, f);
    else boundary = std::max(boundary, f);
  }
  EXPECT_LT(interior, 1e-10 * boundary);  // PD rows at the interface too: theta_j of FEM nodes over their own family
  EXPECT_GT(boundary, 1e-5);    // the free edges carry the tractions
}

TEST(StateBasedTangent, AssembledMatchesLawsAndFiniteDifferences) {
  auto model = make_model(false);
  const std::size_t S = model.S();
  for (std::size_t s = 0; s < S; s += 5) model.cut(model.grid.index(10, 11), s);  // some broken bonds
  model.kind[model.grid.index(5, 12)] = NodeKind::pd;                            // an isolated PD node
  std::mt19937 gen(7);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  std::vector<double> u(2 * model.nodes());
  for (auto& v : u) v = 1e-3 * d(gen);
  const auto K = lps::assemble(model);
  const auto F = lps::reactions_from_laws(model, u);
  Eigen::Map<const Eigen::VectorXd> U(u.data(), static_cast<Eigen::Index>(u.size()));
  const Eigen::VectorXd KU = K * U;
  double err = 0, scale = 0;
  for (std::size_t k = 0; k < F.size(); ++k) {
    err = std::max(err, std::fabs(KU[static_cast<Eigen::Index>(k)] - F[k]));
    scale = std::max(scale, std::fabs(F[k]));
  }
  EXPECT_LT(err, 1e-12 * scale);
  // Columns of K against central differences of the internal force (exact for a linear map, up
  // to rounding), for dofs of PD nodes, FEM nodes in PD families and FEM nodes 2 delta away.
  for (std::size_t node : {model.grid.index(12, 12), model.grid.index(5, 9), model.grid.index(3, 12), model.grid.index(10, 11)}) {
    for (std::size_t c = 0; c < 2; ++c) {
      const std::size_t dof = 2 * node + c;
      const double h = 1e-4;
      auto up = u, um = u;
      up[dof] += h;
      um[dof] -= h;
      const auto Fp = lps::reactions_from_laws(model, up), Fm = lps::reactions_from_laws(model, um);
      const CsrMatrix Kc = K.transpose();  // row dof of Kc = column dof of K
      std::vector<double> col(F.size(), 0.0);
      for (CsrMatrix::InnerIterator it(Kc, static_cast<Eigen::Index>(dof)); it; ++it) col[static_cast<std::size_t>(it.col())] = it.value();
      double e = 0, s = 0;
      for (std::size_t k = 0; k < F.size(); ++k) {
        e = std::max(e, std::fabs((Fp[k] - Fm[k]) / (2 * h) - col[k]));
        s = std::max(s, std::fabs(col[k]));
      }
      EXPECT_GT(s, 0.0);
      EXPECT_LT(e, 1e-8 * s) << "dof " << dof;
    }
  }
}

TEST(StateBasedTangent, PdRowsReachTwoHorizons) {
  const auto model = make_model(true);
  const auto K = lps::assemble(model);
  const std::size_t p = model.grid.index(12, 12);
  double reach = 0;
  for (CsrMatrix::InnerIterator it(K, static_cast<Eigen::Index>(2 * p)); it; ++it) {
    const auto q = static_cast<std::size_t>(it.col()) / 2;
    reach = std::max(reach, std::hypot(model.x(q) - model.x(p), model.y(q) - model.y(p)));
  }
  EXPECT_GT(reach, 1.5 * model.delta);
  EXPECT_LE(reach, 2 * (model.delta + 1.0));
}

TEST(Pddo, SecondDerivativesOfAQuadraticAreExact) {
  const auto model = make_model(false);
  std::vector<double> u(2 * model.nodes());
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    const double x = model.x(p), y = model.y(p);
    u[2 * p] = 0.5 * x * x - 2 * x * y + 3 * y;
    u[2 * p + 1] = 1.5 * y * y + 0.25 * x * y;
  }
  const auto d = pddo::derivatives(model, u, model.grid.index(12, 12));
  EXPECT_NEAR(d[2], 1.0, 1e-9);
  EXPECT_NEAR(d[3], -2.0, 1e-9);
  EXPECT_NEAR(d[4], 0.0, 1e-9);
  EXPECT_NEAR(d[7], 0.0, 1e-9);
  EXPECT_NEAR(d[8], 0.25, 1e-9);
  EXPECT_NEAR(d[9], 3.0, 1e-9);
  const auto D2 = pddo::d2_indicator(model, u);
  EXPECT_NEAR(D2[model.grid.index(0, 0)], 6.25, 1e-8);  // corner: a quarter family still fits a quadratic
}

TEST(StateBasedPlate, ImposedDisplacementEntryPointMatchesTheAssembledOperator) {
  // plate2d's state-based path: F = K u for a bilinear field across the PD box's lower interface.
  const auto model = make_model(false);
  std::vector<double> u(2 * model.nodes(), 0.0);
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    const double y = model.y(p);
    u[2 * p + 1] = y < 4 ? 0.0 : (y < 6 ? 0.25 * (y - 4) : 0.5 - 0.25 * std::min(2.0, y - 6));
  }
  const auto F = lps::imposed_displacement_reactions(model.grid, model.kind, model.E, model.nu, model.thickness, model.delta, u);
  const auto K = lps::assemble(model);
  Eigen::Map<const Eigen::VectorXd> U(u.data(), static_cast<Eigen::Index>(u.size()));
  const Eigen::VectorXd KU = K * U;
  double e = 0, s = 0;
  for (std::size_t k = 0; k < F.size(); ++k) {
    e = std::max(e, std::fabs(F[k] - KU[static_cast<Eigen::Index>(k)]));
    s = std::max(s, std::fabs(F[k]));
  }
  EXPECT_GT(s, 1e-3);
  EXPECT_LT(e, 1e-12 * s);
}
