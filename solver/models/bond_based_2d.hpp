#pragma once
// Linear bond-based peridynamics in 2D plane stress on a uniform grid, coupled to Q4 FEM by the rule
// of laws/coupling.hpp (section 4.2): the operator F = K u of the plate2d scene, matrix-free or
// assembled. Rows are visited once per node (visit_row); the product, the CSR assembly and the
// tests share the visitor.
#include <Eigen/SparseCore>

#include <array>
#include <cstddef>
#include <vector>

#include "mesh/grid.hpp"

namespace ccmpd::plate2d {

/// One bond of the (translation-invariant) family stencil with its 2x2 block
/// k = h A_i lambda(|xi|) A_j^(i) xi (x) xi (lambda = gamma c / |xi|^alpha, (A.29), (A.31)).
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
  std::array<double, 64> ke{};         // Q4 element stiffness (laws/q4_element.hpp)
  std::vector<Bond> bonds;             // full family stencil (every node whose cell meets the disk)
  std::array<std::size_t, 2> pd_lo{}, pd_hi{};  // PD node index box (inclusive), per axis

  /// The model on `grid` with node kinds `kind`; the PD micromodulus constant (A.31) from E_pd (the
  /// PD Young's modulus, usually E) times gamma, the correction factor (B.39).
  static Model make(const UniformGrid& grid, std::vector<NodeKind> kind, double E, double nu, double thickness, double delta,
                    double alpha, double gamma, double E_pd);
  std::size_t nodes() const { return grid.nodes(); }
  std::size_t nx() const { return grid.n[0]; }
  std::size_t ny() const { return grid.n[1]; }
  double x(std::size_t node) const { return grid.coord(node % grid.n[0]); }
  double y(std::size_t node) const { return grid.coord(node / grid.n[0]); }
};

/// Local corner index (q4_corners) of the node at (di, dj) in {0, 1}^2 relative to the cell origin.
constexpr int corner_of(int di, int dj) { return dj == 0 ? di : 3 - di; }

/// The largest |di|, |dj| of the family stencil.
int stencil_reach(const Model& m);

/// F = K u (2 values per node) without forming K; OpenMP over grid rows.
std::vector<double> apply_stiffness(const Model& model, const std::vector<double>& u);

/// The same product through the generic row visitor only (reference for tests).
std::vector<double> apply_stiffness_reference(const Model& model, const std::vector<double>& u);

/// Per component, sum over the rows of sum_q |B_pq u_q| (the scale of the rounding error of F = K u;
/// docs/stability.md).
std::array<double, 2> abs_product_sum(const Model& model, const std::vector<double>& u);

/// The assembled coupled stiffness (2 dofs per node, CSR written row by row).
Eigen::SparseMatrix<double, Eigen::RowMajor> assemble_stiffness(const Model& model);

}  // namespace ccmpd::plate2d
