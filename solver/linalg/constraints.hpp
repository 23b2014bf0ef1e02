#pragma once
// Boundary conditions on node sets and the constrained solve (MFEM-style: the unconstrained
// operator K is kept; the free block K_ff is solved with the prescribed values moved to the
// right-hand side, and the reactions are K u on the constrained dofs from the full K).
#include <array>
#include <cstddef>
#include <vector>

#include "core/error.hpp"
#include "mesh/grid.hpp"
#include "linalg/sparse_solver.hpp"

namespace ccmpd {

/// One prescribed dof: u[dof] = value (value 0: fixed).
struct DofConstraint {
  std::size_t dof = 0;
  double value = 0.0;
};

/// 2D node sets on a uniform grid (dofs 2 p, 2 p + 1 of node p).
/// The node nearest to (x, y) (ties: lowest index).
std::size_t nearest_node(const UniformGrid& grid, double x, double y);
/// Nodes with min <= (x, y) <= max (tolerance 1e-9 dx).
std::vector<std::size_t> nodes_in_box(const UniformGrid& grid, std::array<double, 2> min, std::array<double, 2> max);
/// Constraints for a node set: component 0 (x), 1 (y); value for each.
void constrain(std::vector<DofConstraint>& out, const std::vector<std::size_t>& nodes, int component, double value);

/// The reduced system of K under the constraints: free dofs in ascending order.
struct ConstrainedSystem {
  std::vector<long> free_of_dof;       // dof -> index among the free dofs, -1 when constrained
  std::vector<std::size_t> free_dofs;  // free index -> dof
  std::vector<DofConstraint> constraints;
  CsrMatrix Kff;                       // K restricted to free rows and columns
  CsrMatrix Kfc;                       // free rows, constrained columns (column c = constraints[c])
};

/// Splits K by the constraints (each dof at most once; a repeated dof is an internal error).
Outcome<ConstrainedSystem> reduce(const CsrMatrix& K, const std::vector<DofConstraint>& constraints);

/// Right-hand side of K_ff u_f = f_f - K_fc u_c, with scale multiplying every prescribed value
/// and f the external load on the free dofs (may be empty = 0).
std::vector<double> reduced_rhs(const ConstrainedSystem& sys, double scale, const std::vector<double>& f_free = {});

/// The full displacement vector from the free part and the (scaled) prescribed values.
std::vector<double> expand(const ConstrainedSystem& sys, const std::vector<double>& u_free, double scale, std::size_t ndofs);

/// F = K u (all dofs, from the unconstrained operator): the reactions on constrained dofs and the
/// residual (external load) on free ones.
std::vector<double> apply_operator(const CsrMatrix& K, const std::vector<double>& u);

}  // namespace ccmpd
