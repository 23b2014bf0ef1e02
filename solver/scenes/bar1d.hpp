#pragma once
// Scene bar1d: the 1D coupled bar of section 4.1 (two-node bar FEM + bond-based PD).
#include <Eigen/SparseCore>

#include <vector>

#include "mesh/grid.hpp"
#include "core/progress.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd::bar1d {

/// The discrete 1D coupled model: grid, node kinds, micromodulus.
struct Model {
  UniformGrid grid;
  std::vector<NodeKind> kind;
  double E = 1.0;
  double A = 1.0;
  double delta = 1.0;
  double alpha = 1.0;
  double c = 0.0;  // micromodulus constant (A.12)
  std::size_t reach = 0;  // neighbours on each side whose cells meet the horizon
  std::vector<double> bond_weight;  // [s]: c(s dx) dx_j^(i) dx A^2 for the neighbour s away (one stencil)

  static Model from_spec(const Spec& spec);
  std::size_t nodes() const { return grid.n[0]; }
  double x(std::size_t i) const { return grid.coord(i); }
};

/// F = K u without forming K (row by row; the coupling rule picks the terms of each row).
std::vector<double> apply_stiffness(const Model& model, const std::vector<double>& u);

/// sum_i sum_j |K_ij u_j|: the scale of the rounding error of F = K u (docs/stability.md).
double abs_product_sum(const Model& model, const std::vector<double>& u);

/// The assembled coupled stiffness K (CSR, written row by row).
Eigen::SparseMatrix<double, Eigen::RowMajor> assemble_stiffness(const Model& model);

/// Numerical nonlocal traction (B.15) across the interface at x0 with normal n (outward from the PD
/// side): PD nodes within delta on the PD side, FEM nodes across it.
double tau_num(const Model& model, const std::vector<double>& u, double x0, int n);

/// Numerical local traction (80) on the CCM side of the interface at x0 (n outward from PD):
/// t = -n E (u_right - u_left) / dx with the two nodes next to x0.
double t_num(const Model& model, const std::vector<double>& u, double x0, int n);

std::vector<Error> check(const Spec& spec);
Outcome<Result> run(const Spec& spec, Progress& progress);

}  // namespace ccmpd::bar1d
