#pragma once
// The distributed backend of the crack driver (solver.type "petsc"): it solves the whole system
// K u = f, the prescribed dofs kept as scaled Dirichlet rows, with the rows of K split over the MPI
// ranks by node ranges. Each rank assembles only the rows of the nodes it owns (OwnedRows); the
// driver itself (bond state, typing, stretch checks) is replicated on every rank and sees the whole
// u and F, gathered after each solve, so every rank takes the same decisions.
#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/error.hpp"
#include "core/progress.hpp"
#include "fracture/params.hpp"
#include "fracture/reduced_solver.hpp"

namespace ccmpd::fracture {

/// The same owned rows split as K = L + H G, for a model whose rows offer it (assemble_row_split:
/// the 3D state-based model). G's row k is the dilatation theta_k = G_k u of node k, H holds each
/// row's weights on the dilatations, L the rest (FEM blocks, PD pair terms). A state-based PD row
/// reaches 2 delta only through H G; L and G reach delta. CSR with ascending columns: L and H
/// rows are the owned dofs (as OwnedRows), G rows the owned nodes; H's columns are node indices.
struct SplitRows {
  bool present = false;
  std::vector<int> l_ptr{0}, l_cols;
  std::vector<double> l_vals;
  std::vector<int> h_ptr{0}, h_cols;
  std::vector<double> h_vals;
  std::vector<int> g_ptr{0}, g_cols;
  std::vector<double> g_vals;
  // The same ptr and cols as at the last solve, written over in place: only the rows of the
  // nodes in `changed_nodes` (ascending, local) may hold other values (explicit zeros where a
  // term vanished).
  bool kept_pattern = false;
  std::vector<std::size_t> changed_nodes;
};

/// The rows of K (unconstrained, full dof numbering) of the nodes this rank owns, as CSR with
/// ascending columns: row i is dof first_dof + i.
struct OwnedRows {
  std::size_t first_dof = 0;
  bool has_pd_rows = false;  // the operator couples PD rows (false: FEM rows only)
  // The same ptr and cols as at the last solve, written over in place: only the rows in `changed`
  // (ascending, local) may hold other values, and entries of vanished terms hold explicit zeros.
  bool kept_pattern = false;
  std::vector<std::size_t> changed;
  std::vector<int> ptr{0};
  std::vector<int> cols;
  std::vector<double> vals;
  std::vector<int> vacant;  // per row: its explicit zeros (entries of vanished terms)
  SplitRows split;          // the same rows as L + H G, when the driver builds them (solver.split_dilatation)
  std::size_t rows() const { return ptr.size() - 1; }
  /// The entries less the explicit zeros.
  long long nonzeros() const {
    long long v = 0;
    for (int z : vacant) v += z;
    return static_cast<long long>(vals.size()) - v;
  }
};

class SystemSolver {
 public:
  virtual ~SystemSolver() = default;
  /// The nodes [first, last) this rank owns out of `nodes`: the bounds of split_nodes when they
  /// were given for this many nodes, else an equal count per rank.
  virtual std::pair<std::size_t, std::size_t> owned_nodes(std::size_t nodes) const = 0;
  /// From the next solve on, rank r owns nodes [bounds[r], bounds[r+1]) (ranks() + 1 bounds, 0 to
  /// the node count); the matrix, vectors and preconditioner are then built for the new layout
  /// (a cold preconditioner setup). Every rank passes the same bounds.
  virtual void split_nodes(std::vector<std::size_t> bounds) = 0;
  virtual int rank() const = 0;
  virtual int ranks() const = 0;
  /// Solves K u = f where value_of_dof[i] is the prescribed value of dof i (NaN: free, no load).
  /// `coords` holds the owned nodes' coordinates (dim per node, for the rigid-body near-null
  /// space). u holds a warm start on entry (may be empty) and the whole solution on exit, on every rank.
  virtual std::optional<std::vector<Error>> solve(const OwnedRows& K, const std::vector<double>& value_of_dof,
                                                  const std::vector<double>& coords, std::vector<double>& u, double fraction,
                                                  SolveCounters& c, LastSolve& last) = 0;
  /// out = K u on this rank's rows (u whole, the prescribed values included) from the backend's
  /// own copy of the rows of the last solve, where it holds one that is cheaper to apply than the
  /// rows (false: the caller multiplies; collective, and every rank answers the same).
  virtual bool owned_product(const std::vector<double>& u, std::vector<double>& out) {
    (void)u;
    (void)out;
    return false;
  }
  /// Every rank's `mine` (its owned dofs' values, in rank order) as one vector of `total`, on every rank.
  virtual std::vector<double> all_gather(const std::vector<double>& mine, std::size_t total) = 0;
  /// Every rank's `mine` (any length) joined in rank order, on every rank: a field of the owned
  /// nodes (one value per node) becomes the field of all nodes.
  virtual std::vector<double> concatenate(const std::vector<double>& mine) = 0;
  /// The sum of `mine` over the ranks.
  virtual long long sum(long long mine) = 0;
  /// The element-wise sum of `mine` over the ranks (every rank passes a vector of the same size).
  virtual std::vector<double> sum(const std::vector<double>& mine) = 0;
  /// What the result's solver block calls this backend.
  virtual std::string name() const = 0;
  /// The solver block's `numerics`: iterations, residuals, preconditioner setups and times.
  virtual nlohmann::json numerics() const = 0;
};

/// The PETSc backend (solver/fracture/petsc_backend.cpp). Initializes PETSc (and MPI) on first use
/// when the program has not: the program then ends it with finalize_petsc().
std::unique_ptr<SystemSolver> make_system_solver(const SolverParams& p, int dim, Progress& progress);

/// The MPI world of this process (rank, size), initializing PETSc and MPI if needed.
struct MpiWorld {
  int rank = 0, size = 1;
};
MpiWorld init_petsc();
/// Ends PETSc and MPI if this process started them; call once, before exit.
void finalize_petsc();

}  // namespace ccmpd::fracture
