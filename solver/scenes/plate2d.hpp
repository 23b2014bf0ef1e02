#pragma once
// Scene plate2d: the 2D plane-stress plate of section 4.2 — Q4 FEM everywhere, linear bond-based PD
// (or, with pd_model.type = "state_based", the LPS rows of state_based.hpp) in a rectangular PD
// region, coupled by the rule of solver/coupling.hpp; reactions F = K u for an imposed displacement
// field, the out-of-balance (86), the analytical leading terms (74)/(77), and the per-node
// out-of-balance map. docs/plate2d.md.
#include <Eigen/SparseCore>

#include <array>
#include <functional>
#include <vector>

#include "mesh/grid.hpp"
#include "core/progress.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd::lps {
struct Model;
}

namespace ccmpd::plate2d {

/// One bond of the (translation-invariant) family stencil with its 2x2 block
/// k = h A_i lambda(|xi|) A_j^(i) xi (x) xi (issue 3; lambda = gamma c / |xi|^alpha, (A.29), (A.31)).
struct Bond {
  int di = 0, dj = 0;
  double kxx = 0, kxy = 0, kyy = 0;
};

/// The discrete 2D coupled model.
struct Model {
  UniformGrid grid;
  std::vector<NodeKind> kind;
  double E = 1.0, nu = 1.0 / 3.0, thickness = 1.0;
  double delta = 1.0, alpha = 3.0;
  double gamma = 1.0;
  double c = 0.0;                      // (A.31) times gamma
  std::array<double, 64> ke{};         // Q4 element stiffness (q4_element.hpp)
  std::vector<Bond> bonds;             // full family stencil (every node whose cell meets the disk)
  std::array<std::size_t, 2> pd_lo{}, pd_hi{};  // PD node index box (inclusive), per axis

  /// gamma: the correction factor to use (see gamma_auto).
  static Model from_spec(const Spec& spec, double gamma);
  std::size_t nodes() const { return grid.nodes(); }
  std::size_t nx() const { return grid.n[0]; }
  std::size_t ny() const { return grid.n[1]; }
  double x(std::size_t node) const { return grid.coord(node % grid.n[0]); }
  double y(std::size_t node) const { return grid.coord(node / grid.n[0]); }
};

/// Numerical nonlocal traction (B.38) across a horizontal interface at x0 = (x0, y0), normal e2,
/// with the node sets (B.36) (PD column below) and (B.37) (FEM nodes above whose cells meet the
/// horizon): sum_i sum_j lambda(|xi|) xi (x) xi (u_j - u_i) A_j^(i) dx, with c from (A.31), no gamma.
/// normal_axis = 0: the vertical interface of Fig. B.28b (normal e1, PD row to the left).
std::array<double, 2> tau_num_b38(double E, double delta, double dx, double alpha,
                                  const std::function<std::array<double, 2>(double, double)>& u,
                                  double x0, double y0, int normal_axis = 1);

/// gamma = tau_2 / tau_2^num (B.39) for the linear field of table B.13 (u2 = d (y - Y1)/(YB - Y1),
/// d = 0.5, Y1 = 12.75, YB = 15) at x0 = (11.5, 24.125), where tau_2 = t_2 = 9E/8 du2/dy (B.29b,
/// nu = 1/3). Depends only on m = delta/dx and alpha; full double precision.
double gamma_auto(double delta, double dx, double alpha);

/// F = K u (2 values per node) without forming K; OpenMP over grid rows.
std::vector<double> apply_stiffness(const Model& model, const std::vector<double>& u);

/// The same product through the generic row visitor only (reference for tests).
std::vector<double> apply_stiffness_reference(const Model& model, const std::vector<double>& u);

/// Per component, sum over the rows of sum_q |B_pq u_q| (the scale of the rounding error of F = K u;
/// docs/stability.md).
std::array<double, 2> abs_product_sum(const Model& model, const std::vector<double>& u);

/// The assembled coupled stiffness (2 dofs per node, CSR written row by row).
Eigen::SparseMatrix<double, Eigen::RowMajor> assemble_stiffness(const Model& model);

/// Per-node out-of-balance map b (2 values per node): FEM node -> its share of the elements that
/// have both FEM and PD corners; PD node -> its bonds to FEM nodes. sum_i b_i = sum_i F_i exactly
/// (elements and PD-PD bonds are self-equilibrated), and b vanishes away from the interface.
std::vector<double> out_of_balance_map(const Model& model, const std::vector<double>& u);

/// The same map for the state-based rows: a PD node's share is -h A_i sum over FEM nodes j of
/// (t_ij + t_ji) M_ij A_j^(i) (the contract's state-based convention); FEM shares as above.
std::vector<double> out_of_balance_map_state_based(const Model& model, const lps::Model& lps_model,
                                                   const std::vector<double>& u);

/// Leading coefficient of the traction discrepancy (72)/(75): 2E/(5 pi) (6 - alpha)/(7 - alpha).
double traction_discrepancy_2d(double E, double alpha);

std::vector<Error> check(const Spec& spec);
Outcome<Result> run(const Spec& spec, Progress& progress);

/// Peak memory of run(), estimated before allocating (the resource guard of run.cpp): per node u,
/// F, coordinates and the out-of-balance map (2 doubles each), kinds; state-based adds the bond
/// state (one byte per family member), weighted volume and dilatation.
double memory_bytes(const Spec& spec);

}  // namespace ccmpd::plate2d
