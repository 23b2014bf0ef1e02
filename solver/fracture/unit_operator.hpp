#pragma once
// One typing's operator for the unit load (the loaded dof prescribed to its unit value) and its
// solution u, with the reactions F = K u on every dof. The base: K0 (unconstrained, kept for the
// reactions), its reduced system and the backend's solve. A later bond state or typing changes only
// the rows of the nodes that the change reaches; with fracture.update "woodbury" those rows are
// recomputed from the laws (assemble_row), and their differences to K0 enter a Woodbury update of
// the base LU until their number exceeds fracture.update_rank, when K is assembled and factorized
// again. Otherwise every change assembles K and hands K_ff to the backend (which may try GMRES on
// its last LU first). With solver.type "petsc" each rank assembles only the rows of the nodes it
// owns and hands them to the distributed backend (system_solver.hpp), which solves the whole
// system; u and F = K u are gathered on every rank.
//
// Model: lps::Model (2D) or lps3d::Model (3D), with dim, nodes(), S(), kind, alive, bond_row(p),
// neighbour(p, s), and found by argument-dependent lookup assemble(m) and assemble_row(m, p, blocks).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <tuple>
#include <vector>

#include "linalg/constraints.hpp"
#include "core/elapsed.hpp"
#include "fracture/rank_split.hpp"
#include "fracture/reduced_solver.hpp"
#include "fracture/system_solver.hpp"
#include "linalg/woodbury.hpp"

namespace ccmpd::fracture {

/// The rows of nodes [p0, p1) of K for a new bond state or typing, from the same rows of the last
/// one (CSR with ascending columns; row i is dof dim * p0 + i, ptr0[0] may be any offset): the rows
/// of the nodes `mark` names are computed again from the laws (assemble_row, in parallel), the
/// others copied. One algorithm for both backends: the direct one refreshes its whole K0, the
/// distributed one each rank's owned rows. A 3D break event reaches a few hundred of the coarse
/// Brokenshire model's 4,961 nodes; assembling all of them took a fifth of the run.
template <class Model, class Block>
class RefreshedRows {
 public:
  static constexpr std::size_t dim = Model::dim;

  RefreshedRows(const Model& m, const std::vector<std::uint8_t>& mark, std::size_t p0, std::size_t p1, const int* ptr0)
      : p0_(p0), p1_(p1), ptr0_(ptr0) {
    for (std::size_t p = p0; p < p1; ++p)
      if (mark[p] != 0) changed_.push_back(p);
    fresh_.resize(changed_.size());
#pragma omp parallel for schedule(dynamic, 16)
    for (long long k = 0; k < static_cast<long long>(changed_.size()); ++k)
      assemble_row(m, changed_[static_cast<std::size_t>(k)], fresh_[static_cast<std::size_t>(k)]);
    // Entries per row: a node's dim rows share its blocks' columns.
    start_.assign(dim * (p1 - p0) + 1, 0);
    for (std::size_t p = p0, k = 0; p < p1; ++p) {
      const bool is_new = k < changed_.size() && changed_[k] == p;
      for (std::size_t a = 0; a < dim; ++a) {
        const std::size_t i = dim * (p - p0) + a;
        start_[i + 1] = start_[i] + (is_new ? static_cast<long long>(dim * fresh_[k].size()) : ptr0[i + 1] - ptr0[i]);
      }
      if (is_new) ++k;
    }
  }

  std::size_t rows_recomputed() const { return changed_.size(); }

  /// Writes the recomputed rows over `rows` (the last rows, which ptr0 indexes) when each of them
  /// keeps within its old columns, as a break does (a broken bond's block leaves the rows): an entry
  /// no block fills holds an explicit zero, and rows.vacant[i] counts those of row i. `rows.changed`
  /// lists the rows written. False, with nothing written, when a block reaches a new column (a node
  /// switched to PD reaches further): then write() copies into new arrays.
  bool write_in_place(OwnedRows& rows) const {
    for (std::size_t k = 0; k < changed_.size(); ++k) {
      // A node's dim rows share its blocks' columns: its first row decides.
      const std::size_t i = dim * (changed_[k] - p0_);
      const int* c = rows.cols.data() + ptr0_[i];
      const int* ce = rows.cols.data() + ptr0_[i + 1];
      for (const Block& blk : fresh_[k])
        for (std::size_t b = 0; b < dim; ++b) {
          const auto col = static_cast<int>(dim * blk.q + b);
          while (c != ce && *c < col) ++c;
          if (c == ce || *c != col) return false;
        }
    }
    rows.changed.clear();
    for (std::size_t k = 0; k < changed_.size(); ++k)
      for (std::size_t a = 0; a < dim; ++a) {
        const std::size_t i = dim * (changed_[k] - p0_) + a;
        auto pos = static_cast<std::size_t>(ptr0_[i]);
        const auto end = static_cast<std::size_t>(ptr0_[i + 1]);
        std::fill(rows.vals.begin() + static_cast<std::ptrdiff_t>(pos), rows.vals.begin() + static_cast<std::ptrdiff_t>(end), 0.0);
        for (const Block& blk : fresh_[k])
          for (std::size_t b = 0; b < dim; ++b) {
            const auto col = static_cast<int>(dim * blk.q + b);
            while (rows.cols[pos] != col) ++pos;
            rows.vals[pos++] = blk.b[dim * a + b];
          }
        rows.vacant[i] = static_cast<int>(end - static_cast<std::size_t>(ptr0_[i])) - static_cast<int>(dim * fresh_[k].size());
        rows.changed.push_back(i);
      }
    return true;
  }
  long long nonzeros() const { return start_.back(); }
  /// The recomputed rows hold no explicit zeros after write(): the others keep their count.
  void clear_vacant(std::vector<int>& vacant) const {
    for (std::size_t p : changed_)
      for (std::size_t a = 0; a < dim; ++a) vacant[dim * (p - p0_) + a] = 0;
  }

  /// Writes the new rows: ptr (rows + 1 offsets from 0), cols and vals (nonzeros() each), from the
  /// last rows' cols0 and vals0 (indexed by ptr0).
  void write(const int* cols0, const double* vals0, int* ptr, int* cols, double* vals) const {
    for (std::size_t i = 0; i < start_.size(); ++i) ptr[i] = static_cast<int>(start_[i]);
    for (std::size_t p = p0_, k = 0; p < p1_; ++p) {
      const bool is_new = k < changed_.size() && changed_[k] == p;
      for (std::size_t a = 0; a < dim; ++a) {
        const std::size_t i = dim * (p - p0_) + a;
        long long pos = start_[i];
        if (is_new) {
          for (const Block& blk : fresh_[k])
            for (std::size_t b = 0; b < dim; ++b) {
              cols[pos] = static_cast<int>(dim * blk.q + b);
              vals[pos++] = blk.b[dim * a + b];
            }
        } else {
          std::copy(cols0 + ptr0_[i], cols0 + ptr0_[i + 1], cols + pos);
          std::copy(vals0 + ptr0_[i], vals0 + ptr0_[i + 1], vals + pos);
        }
      }
      if (is_new) ++k;
    }
  }

 private:
  std::size_t p0_, p1_;
  const int* ptr0_;
  std::vector<std::size_t> changed_;
  std::vector<std::vector<Block>> fresh_;
  std::vector<long long> start_;
};

template <class Model, class Block>
class UnitOperator {
 public:
  static constexpr std::size_t dim = Model::dim;

  UnitOperator(const SolverParams& p, Progress& progress) : P_(p) {
    if (p.type == SolverType::petsc) system_ = make_system_solver(p, static_cast<int>(dim), progress);
    else backend_ = make_reduced_solver(p, progress);
  }

  std::optional<std::vector<Error>> solve(const Model& model, const std::vector<DofConstraint>& bc, double fraction, SolveCounters& c);

  /// The other operator's solution, for the same K and constraints (its own factorization and
  /// preconditioner stay as they are: a later solve updates from them).
  void adopt(const UnitOperator& other) {
    u = other.u;
    F = other.F;
    last = other.last;
    u_free_ = other.u_free_;
  }
  /// The other typing's solution as the warm start of an iterative backend.
  void warm_start_from(const UnitOperator& other) {
    u_free_ = other.u_free_;
    if (system_) u = other.u;
  }

  std::vector<double> u, F;
  LastSolve last;
  long long nnz() const { return system_ ? nnz_ : K0_.nonZeros(); }
  std::size_t free_dofs() const { return system_ ? free_dofs_ : sys_.free_dofs.size(); }
  std::string backend_name() const { return system_ ? system_->name() : backend_->name(); }
  /// `v` summed over the MPI ranks (the distributed backend's counters are per rank; v otherwise).
  long long sum_over_ranks(long long v) const { return system_ ? system_->sum(v) : v; }
  /// A per-node field of all `nodes`, `field(first, last)` giving nodes [first, last): on the
  /// distributed backend each rank computes the nodes it owns and the parts are joined on every
  /// rank (the driver is replicated: all ranks need the whole field); otherwise computed whole here.
  template <class Field>
  std::vector<double> node_field(std::size_t nodes, Field&& field) const {
    if (!system_) return field(std::size_t{0}, nodes);
    const auto [p0, p1] = system_->owned_nodes(nodes);
    return system_->concatenate(field(p0, p1));
  }
  /// The distributed backend's numerics block (null for the others).
  nlohmann::json system_numerics() const { return system_ ? system_->numerics() : nlohmann::json(nullptr); }
  /// Column sums of one component's rows of the current K (K0 plus the changed rows):
  /// c_k = sum_i K_(dim i + component), k. With F = K u, sum_i F_(dim i + component) = sum_k c_k u_k,
  /// so c_k u_k is dof k's share of that component's out-of-balance (the adaptive switching law).
  /// Distributed: each rank sums its own rows, then the sums are added over the ranks (collective).
  std::vector<double> column_sums(std::size_t component) const;

 private:
  const SolverParams& P_;
  std::unique_ptr<ReducedSolver> backend_;
  std::unique_ptr<SystemSolver> system_;
  OwnedRows rows_;                                    // system_: this rank's rows of K
  long long nnz_ = 0;
  std::size_t free_dofs_ = 0;
  CsrMatrix K0_;
  ConstrainedSystem sys_;
  std::unique_ptr<WoodburyRowUpdate> upd_;
  std::vector<double> rhs0_, value_of_dof_, u_free_;  // base right-hand side; prescribed value per dof (NaN: free)
  std::vector<std::uint8_t> alive_seen_;              // the bond state and typing the rows describe
  std::vector<NodeKind> kind_seen_;
  std::map<std::size_t, SparseRow> patch_;            // dof -> (K - K0) row, full indexing

  std::optional<std::vector<Error>> assemble_and_solve(const Model& model, const std::vector<DofConstraint>& bc, double fraction,
                                                       SolveCounters& c);
  bool update_rows(const Model& model, SolveCounters& c);  // false: refactorize (rank or new-row budget spent)
  std::vector<std::uint8_t> changed_nodes(const Model& model) const;  // nodes whose rows differ from the last solve's
  /// K of the model's state from K0_ (the state alive_seen_/kind_seen_ describes): RefreshedRows
  /// over all nodes.
  CsrMatrix refreshed_operator(const Model& model, SolveCounters& c) const;
  void finish(const std::vector<double>& x, std::size_t ndofs);
  std::optional<std::vector<Error>> solve_system(const Model& model, const std::vector<DofConstraint>& bc, double fraction, SolveCounters& c);
  /// Rows balanced by weight: a PD row holds many times the non-zeros of a FEM row, and the PD zone
  /// sits together in the node numbering, so an equal count of nodes per rank left one rank with 2/3
  /// of the non-zeros of the full Brokenshire model. When the rank holding the most non-zeros holds
  /// more than kMaxRowShare times the mean, new bounds at equal shares of the cumulative non-zeros
  /// (collective; nullopt: keep the split).
  std::optional<std::vector<std::size_t>> balanced_split(std::size_t n, std::size_t p0, std::size_t p1);
  /// The largest rank's non-zeros over the mean, from every rank's owned rows (collective).
  double owned_rows_share() const;
  /// What this rank's products read: the entries of its split rows when there are (L, H, G),
  /// else of its rows of K.
  double rows_weight() const {
    const SplitRows& sp = rows_.split;
    if (sp.present) return static_cast<double>(sp.l_cols.size() + sp.h_cols.size() + sp.g_cols.size());
    return static_cast<double>(rows_.nonzeros());
  }
  static constexpr double kMaxRowShare = 1.2;
  double row_share_ = 1.0;  // the largest rank's non-zeros over the mean, at the last solve

 public:
  /// The largest rank's share of the non-zeros over the mean at the last solve (1: balanced; the
  /// backend's numerics count the splits).
  double row_share() const { return row_share_; }
};

/// The rows of nodes [p0, p1) of K as CSR (two passes over assemble_row: count, then fill).
template <class Model, class Block>
void assemble_owned_rows(const Model& m, std::size_t p0, std::size_t p1, OwnedRows& out) {
  constexpr std::size_t dim = Model::dim;
  const std::size_t n = p1 - p0;
  std::vector<long long> count(n, 0);
#pragma omp parallel
  {
    std::vector<Block> row;
#pragma omp for schedule(dynamic, 256)
    for (long long i = 0; i < static_cast<long long>(n); ++i) {
      assemble_row(m, p0 + static_cast<std::size_t>(i), row);
      count[static_cast<std::size_t>(i)] = static_cast<long long>(row.size());
    }
  }
  std::vector<long long> start(n + 1, 0);
  for (std::size_t i = 0; i < n; ++i) start[i + 1] = start[i] + static_cast<long long>(dim * dim) * count[i];
  out.first_dof = dim * p0;
  out.kept_pattern = false;
  out.changed.clear();
  out.vacant.assign(dim * n, 0);
  out.ptr.assign(dim * n + 1, 0);
  out.cols.resize(static_cast<std::size_t>(start[n]));
  out.vals.resize(static_cast<std::size_t>(start[n]));
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t r = 0; r < dim; ++r) out.ptr[dim * i + r] = static_cast<int>(start[i] + static_cast<long long>(r * dim) * count[i]);
  out.ptr[dim * n] = static_cast<int>(start[n]);
#pragma omp parallel
  {
    std::vector<Block> row;
#pragma omp for schedule(dynamic, 256)
    for (long long ii = 0; ii < static_cast<long long>(n); ++ii) {
      const auto i = static_cast<std::size_t>(ii);
      assemble_row(m, p0 + i, row);
      for (std::size_t r = 0; r < dim; ++r) {
        auto pos = static_cast<std::size_t>(start[i] + static_cast<long long>(r * dim) * count[i]);
        for (const Block& e : row)
          for (std::size_t t = 0; t < dim; ++t) {
            out.cols[pos] = static_cast<int>(dim * e.q + t);
            out.vals[pos++] = e.b[dim * r + t];
          }
      }
    }
  }
}

/// Does the model split its rows as L + H G (assemble_row_split, dilatation_terms)?
template <class Model>
constexpr bool splits_rows = requires { typename Model::Weight; typename Model::Term; };

/// Node p's rows of L and H and its row of G (G_k: the dilatation theta_p), each as (column, value)
/// in ascending columns: L over dofs, H over nodes, G over dofs.
template <class Model, class Block>
struct SplitNodeRows {
  static constexpr std::size_t dim = Model::dim;
  std::vector<Block> local;
  std::vector<typename Model::Weight> weights;
  std::vector<typename Model::Term> terms;
  void compute(const Model& m, std::size_t p) {
    assemble_row_split(m, p, local, weights);
    // theta_p enters only PD rows: its own and its family's (H's columns); G holds no other row.
    terms.clear();
    bool used = m.kind[p] == NodeKind::pd;
    if (const long row = m.bond_row(p); row >= 0)
      for (std::size_t s = 0; s < m.S() && !used; ++s)
        if (const long q = m.neighbour(p, s); q >= 0) used = m.kind[static_cast<std::size_t>(q)] == NodeKind::pd;
    if (used) dilatation_terms(m, p, terms);
  }
  template <class Each>
  void l_row(std::size_t r, Each&& each) const {
    for (const Block& b : local)
      for (std::size_t t = 0; t < dim; ++t) each(static_cast<int>(dim * b.q + t), b.b[dim * r + t]);
  }
  template <class Each>
  void h_row(std::size_t r, Each&& each) const {
    for (const auto& w : weights) each(static_cast<int>(w.k), w.a[r]);
  }
  template <class Each>
  void g_row(Each&& each) const {
    for (const auto& e : terms)
      for (std::size_t t = 0; t < dim; ++t) each(static_cast<int>(dim * e.l + t), e.g[t]);
  }
};

/// The rows of nodes [p0, p1) as L + H G (SplitRows), from the model's laws.
template <class Model, class Block>
void assemble_owned_split(const Model& m, std::size_t p0, std::size_t p1, SplitRows& out) {
  constexpr std::size_t dim = Model::dim;
  out = SplitRows{};
  out.present = true;
  SplitNodeRows<Model, Block> rows;
  for (std::size_t p = p0; p < p1; ++p) {
    rows.compute(m, p);
    for (std::size_t r = 0; r < dim; ++r) {
      rows.l_row(r, [&](int c, double v) {
        out.l_cols.push_back(c);
        out.l_vals.push_back(v);
      });
      out.l_ptr.push_back(static_cast<int>(out.l_cols.size()));
      rows.h_row(r, [&](int c, double v) {
        out.h_cols.push_back(c);
        out.h_vals.push_back(v);
      });
      out.h_ptr.push_back(static_cast<int>(out.h_cols.size()));
    }
    rows.g_row([&](int c, double v) {
      out.g_cols.push_back(c);
      out.g_vals.push_back(v);
    });
    out.g_ptr.push_back(static_cast<int>(out.g_cols.size()));
  }
}

/// Writes row (c, v) over the kept CSR row [ptr[i], ptr[i+1]) when its columns are among the kept
/// ones (the others become explicit zeros); false, with nothing written, else.
template <class Row>
bool write_row_over(std::vector<int>& ptr, std::vector<int>& cols, std::vector<double>& vals, std::size_t i, const Row& row) {
  const auto b = static_cast<std::size_t>(ptr[i]), e = static_cast<std::size_t>(ptr[i + 1]);
  std::size_t pos = b;
  bool fits = true;
  row([&](int c, double) {
    while (pos < e && cols[pos] < c) ++pos;
    if (pos == e || cols[pos] != c) fits = false;
  });
  if (!fits) return false;
  std::fill(vals.begin() + static_cast<std::ptrdiff_t>(b), vals.begin() + static_cast<std::ptrdiff_t>(e), 0.0);
  pos = b;
  row([&](int c, double v) {
    while (cols[pos] != c) ++pos;
    vals[pos] = v;
  });
  return true;
}

/// The split rows of the marked nodes of [p0, p1) computed again and written over `split` in
/// place (a break keeps every row within its columns); false when a row reaches a new column (a
/// node switched to PD), with `split` then to be assembled anew.
template <class Model, class Block>
bool refresh_split_in_place(const Model& m, const std::vector<std::uint8_t>& mark, std::size_t p0, std::size_t p1, SplitRows& split) {
  constexpr std::size_t dim = Model::dim;
  split.changed_nodes.clear();
  SplitNodeRows<Model, Block> rows;
  for (std::size_t p = p0; p < p1; ++p) {
    if (mark[p] == 0) continue;
    rows.compute(m, p);
    const std::size_t i = p - p0;
    for (std::size_t r = 0; r < dim; ++r) {
      if (!write_row_over(split.l_ptr, split.l_cols, split.l_vals, dim * i + r, [&](auto&& each) { rows.l_row(r, each); })) return false;
      if (!write_row_over(split.h_ptr, split.h_cols, split.h_vals, dim * i + r, [&](auto&& each) { rows.h_row(r, each); })) return false;
    }
    if (!write_row_over(split.g_ptr, split.g_cols, split.g_vals, i, [&](auto&& each) { rows.g_row(each); })) return false;
    split.changed_nodes.push_back(i);
  }
  return true;
}

template <class Model, class Block>
std::optional<std::vector<Error>> UnitOperator<Model, Block>::solve_system(const Model& model, const std::vector<DofConstraint>& bc,
                                                                           double fraction, SolveCounters& c) {
  const std::size_t n = model.nodes(), ndofs = dim * n;
  auto [p0, p1] = system_->owned_nodes(n);
  auto t = Clock::now();
  std::vector<std::uint8_t> mark;
  if (rows_.rows() == dim * (p1 - p0) && rows_.first_dof == dim * p0 && alive_seen_.size() == model.alive.size()) {
    // Only the rows a change reaches are computed again from the laws: written over the last rows
    // when they keep within their columns (a break), else into new arrays with the others copied.
    mark = changed_nodes(model);
    const RefreshedRows<Model, Block> refreshed(model, mark, p0, p1, rows_.ptr.data());
    c.rows_recomputed += static_cast<long long>(refreshed.rows_recomputed());
    rows_.kept_pattern = refreshed.write_in_place(rows_);
    if (!rows_.kept_pattern) {
      OwnedRows fresh;
      fresh.first_dof = rows_.first_dof;
      fresh.ptr.resize(rows_.ptr.size());
      fresh.cols.resize(static_cast<std::size_t>(refreshed.nonzeros()));
      fresh.vals.resize(static_cast<std::size_t>(refreshed.nonzeros()));
      refreshed.write(rows_.cols.data(), rows_.vals.data(), fresh.ptr.data(), fresh.cols.data(), fresh.vals.data());
      fresh.vacant = std::move(rows_.vacant);
      refreshed.clear_vacant(fresh.vacant);
      rows_ = std::move(fresh);
    }
    c.rows_s += seconds_since(t);
  } else {
    assemble_owned_rows<Model, Block>(model, p0, p1, rows_);
    c.assemble_s += seconds_since(t);
  }
  // A node switched kind changes which dilatations the PD rows use (G's rows) beyond the marked
  // nodes: the split rows are then assembled anew.
  const bool kinds_changed = kind_seen_ != model.kind;
  alive_seen_ = model.alive;
  kind_seen_ = model.kind;
  rows_.has_pd_rows = std::find(model.kind.begin(), model.kind.end(), NodeKind::pd) != model.kind.end();
  // The PD rows as L + H G for the backend's products (with PD rows only: FEM rows gain nothing).
  // (The node range comes as arguments: clang before 16, which the fuzz build uses, refuses a
  // lambda that captures structured bindings, though C++20 allows it.)
  auto split_rows = [&](bool refresh, std::size_t q0, std::size_t q1) {
    if constexpr (splits_rows<Model>) {
      const auto ts = Clock::now();
      if (!(P_.split_dilatation && P_.block_operator && rows_.has_pd_rows)) {
        rows_.split = SplitRows{};
      } else {
        const bool same_nodes = refresh && !kinds_changed && rows_.split.present && rows_.split.g_ptr.size() == q1 - q0 + 1 && !mark.empty();
        rows_.split.kept_pattern = same_nodes && rows_.kept_pattern && refresh_split_in_place<Model, Block>(model, mark, q0, q1, rows_.split);
        if (!rows_.split.kept_pattern) assemble_owned_split<Model, Block>(model, q0, q1, rows_.split);
      }
      c.rows_s += seconds_since(ts);
    }
  };
  split_rows(true, p0, p1);
  if (auto bounds = balanced_split(n, p0, p1)) {
    system_->split_nodes(std::move(*bounds));
    std::tie(p0, p1) = system_->owned_nodes(n);
    t = Clock::now();
    assemble_owned_rows<Model, Block>(model, p0, p1, rows_);
    c.assemble_s += seconds_since(t);
    split_rows(false, p0, p1);
    row_share_ = owned_rows_share();
  }
  t = Clock::now();
  value_of_dof_.assign(ndofs, std::nan(""));
  for (const auto& k : bc) {
    if (k.dof >= ndofs || !std::isnan(value_of_dof_[k.dof]))
      return std::vector<Error>{{"", "dof " + std::to_string(k.dof) + " is constrained twice or does not exist", ErrorKind::internal}};
    value_of_dof_[k.dof] = k.value;
  }
  free_dofs_ = ndofs - bc.size();
  std::vector<double> coords(dim * (p1 - p0));
  for (std::size_t p = p0; p < p1; ++p) {
    const auto x = node_position(model, p);
    for (std::size_t a = 0; a < dim; ++a) coords[dim * (p - p0) + a] = x[a];
  }
  nnz_ = system_->sum(rows_.nonzeros());
  c.reduce_s += seconds_since(t);
  std::vector<double> x = u;  // the last solution (or the other typing's) as the warm start
  if (auto e = system_->solve(rows_, value_of_dof_, coords, x, fraction, c, last)) return e;
  u = std::move(x);
  // F = K u on the owned rows, gathered: the reactions from the unconstrained operator (the
  // backend's split copy of the rows when it has one: L + H G reads 27 M entries on the full
  // Brokenshire model's larger rank where the rows hold 54.6 M).
  std::vector<double> mine(rows_.rows(), 0.0);
  if (!system_->owned_product(u, mine)) {
    for (std::size_t i = 0; i < rows_.rows(); ++i) {
      double f = 0.0;
      for (int k = rows_.ptr[i]; k < rows_.ptr[i + 1]; ++k)
        f += rows_.vals[static_cast<std::size_t>(k)] * u[static_cast<std::size_t>(rows_.cols[static_cast<std::size_t>(k)])];
      mine[i] = f;
    }
  }
  F = system_->all_gather(mine, ndofs);
  return std::nullopt;
}

template <class Model, class Block>
void UnitOperator<Model, Block>::finish(const std::vector<double>& x, std::size_t ndofs) {
  u = expand(sys_, x, 1.0, ndofs);
  F = apply_operator(K0_, u);
  for (const auto& [dof, row] : patch_)
    for (std::size_t t = 0; t < row.cols.size(); ++t) F[dof] += row.vals[t] * u[static_cast<std::size_t>(row.cols[t])];
}

template <class Model, class Block>
double UnitOperator<Model, Block>::owned_rows_share() const {
  std::vector<double> load(static_cast<std::size_t>(system_->ranks()), 0.0);
  load[static_cast<std::size_t>(system_->rank())] = rows_weight();
  return largest_share(system_->sum(load));
}

template <class Model, class Block>
std::optional<std::vector<std::size_t>> UnitOperator<Model, Block>::balanced_split(std::size_t n, std::size_t p0, std::size_t p1) {
  const int ranks = system_->ranks();
  if (ranks < 2) return std::nullopt;
  // Collective: every rank takes the same decision from the same sums.
  row_share_ = owned_rows_share();
  if (!(row_share_ > kMaxRowShare)) return std::nullopt;
  // The non-zeros of each node's rows, on every rank (one entry per node, at its first dof): the
  // entries its products read (L, H and G's when the rows are split).
  std::vector<double> mine(rows_.rows(), 0.0);
  const SplitRows& sp = rows_.split;
  for (std::size_t p = p0; p < p1; ++p) {
    const std::size_t r0 = dim * (p - p0);
    if (sp.present) {
      for (std::size_t a = 0; a < dim; ++a)
        mine[r0] += static_cast<double>(sp.l_ptr[r0 + a + 1] - sp.l_ptr[r0 + a] + sp.h_ptr[r0 + a + 1] - sp.h_ptr[r0 + a]);
      mine[r0] += static_cast<double>(sp.g_ptr[p - p0 + 1] - sp.g_ptr[p - p0]);
      continue;
    }
    for (std::size_t a = 0; a < dim; ++a) mine[r0] += static_cast<double>(rows_.ptr[r0 + a + 1] - rows_.ptr[r0 + a] - rows_.vacant[r0 + a]);
  }
  const std::vector<double> per_dof = system_->all_gather(mine, dim * n);
  std::vector<double> weight(n);
  for (std::size_t p = 0; p < n; ++p) weight[p] = per_dof[dim * p];
  return split_by_weight(weight, static_cast<std::size_t>(ranks));
}

template <class Model, class Block>
std::vector<double> UnitOperator<Model, Block>::column_sums(std::size_t component) const {
  if (system_) {
    std::vector<double> c(F.size(), 0.0);
    for (std::size_t i = 0; i < rows_.rows(); ++i)
      if ((rows_.first_dof + i) % dim == component)
        for (int k = rows_.ptr[i]; k < rows_.ptr[i + 1]; ++k)
          c[static_cast<std::size_t>(rows_.cols[static_cast<std::size_t>(k)])] += rows_.vals[static_cast<std::size_t>(k)];
    return system_->sum(c);
  }
  const auto rows = static_cast<std::size_t>(K0_.rows());
  std::vector<double> c(static_cast<std::size_t>(K0_.cols()), 0.0);
  const int* outer = K0_.outerIndexPtr();
  const int* ci = K0_.innerIndexPtr();
  const double* cv = K0_.valuePtr();
  for (std::size_t dof = component; dof < rows; dof += dim)
    for (int k = outer[dof]; k < outer[dof + 1]; ++k) c[static_cast<std::size_t>(ci[k])] += cv[k];
  for (const auto& [dof, row] : patch_)
    if (dof % dim == component)
      for (std::size_t t = 0; t < row.cols.size(); ++t) c[static_cast<std::size_t>(row.cols[t])] += row.vals[t];
  return c;
}

template <class Model, class Block>
std::optional<std::vector<Error>> UnitOperator<Model, Block>::solve(const Model& model, const std::vector<DofConstraint>& bc,
                                                                    double fraction, SolveCounters& c) {
  if (system_) return solve_system(model, bc, fraction, c);
  if (P_.update != UpdateMode::woodbury || upd_ == nullptr) return assemble_and_solve(model, bc, fraction, c);
  const auto tr = Clock::now();
  const bool fits = update_rows(model, c);
  c.rows_s += seconds_since(tr);
  if (!fits) return assemble_and_solve(model, bc, fraction, c);
  std::vector<double> rhs = rhs0_;
  for (const auto& [dof, row] : patch_) {
    const long f = sys_.free_of_dof[dof];
    if (f < 0) continue;
    for (std::size_t t = 0; t < row.cols.size(); ++t) {
      const double v = value_of_dof_[static_cast<std::size_t>(row.cols[t])];
      if (!std::isnan(v)) rhs[static_cast<std::size_t>(f)] -= row.vals[t] * v;
    }
  }
  const long long columns_before = upd_->stats().columns;  // W's columns are solved lazily, in solve()
  auto x = upd_->solve(rhs, kUpdateTol);
  c.woodbury_columns += upd_->stats().columns - columns_before;
  if (!x) return assemble_and_solve(model, bc, fraction, c);  // capacitance ill-conditioned or residual: start afresh
  const auto& st = upd_->stats();
  ++c.solves;
  ++c.woodbury_solves;
  c.woodbury_s += st.solve_s;
  c.woodbury_max_rank = std::max(c.woodbury_max_rank, static_cast<int>(upd_->rank()));
  c.min_capacitance_rcond = std::min(c.min_capacitance_rcond, st.capacitance_rcond);
  c.worst_residual = std::max(c.worst_residual, st.residual);
  last = {st.residual, 0};
  u_free_ = *x;
  finish(*x, dim * model.nodes());
  alive_seen_ = model.alive;
  kind_seen_ = model.kind;
  return std::nullopt;
}

template <class Model, class Block>
std::vector<std::uint8_t> UnitOperator<Model, Block>::changed_nodes(const Model& model) const {
  const std::size_t n = model.nodes(), S = model.S();
  // Rows a change can reach: a node's own kind; a bond (p, s) enters m_p, theta_p and the rows of p
  // and of every node whose family holds p (theta_p in their t_ji).
  std::vector<std::uint8_t> mark(n, 0);
  for (std::size_t p = 0; p < n; ++p) {
    if (model.kind[p] != kind_seen_[p]) mark[p] = 1;
    const long row = model.bond_row(p);
    if (row < 0) continue;
    bool bond_changed = false;
    for (std::size_t s = 0; s < S && !bond_changed; ++s)
      bond_changed = model.alive[static_cast<std::size_t>(row) + s] != alive_seen_[static_cast<std::size_t>(row) + s];
    if (!bond_changed) continue;
    mark[p] = 1;
    for (std::size_t s = 0; s < S; ++s)
      if (const long q = model.neighbour(p, s); q >= 0) mark[static_cast<std::size_t>(q)] = 1;
  }
  return mark;
}

template <class Model, class Block>
CsrMatrix UnitOperator<Model, Block>::refreshed_operator(const Model& model, SolveCounters& c) const {
  const std::size_t n = model.nodes();
  const RefreshedRows<Model, Block> refreshed(model, changed_nodes(model), 0, n, K0_.outerIndexPtr());
  c.rows_recomputed += static_cast<long long>(refreshed.rows_recomputed());
  CsrMatrix K(static_cast<Eigen::Index>(dim * n), static_cast<Eigen::Index>(dim * n));
  K.resizeNonZeros(static_cast<Eigen::Index>(refreshed.nonzeros()));
  refreshed.write(K0_.innerIndexPtr(), K0_.valuePtr(), K.outerIndexPtr(), K.innerIndexPtr(), K.valuePtr());
  return K;
}

template <class Model, class Block>
bool UnitOperator<Model, Block>::update_rows(const Model& model, SolveCounters& c) {
  const std::size_t n = model.nodes();
  const std::vector<std::uint8_t> mark = changed_nodes(model);
  std::vector<Block> blocks;
  SparseRow full[dim], reduced;
  std::vector<std::pair<int, SparseRow>> rows;  // reduced row -> its delta, applied below
  std::size_t fresh = 0;
  for (std::size_t p = 0; p < n; ++p) {
    if (mark[p] == 0) continue;
    ++c.rows_recomputed;
    assemble_row(model, p, blocks);
    for (std::size_t a = 0; a < dim; ++a) {
      const std::size_t dof = dim * p + a;
      // delta = new row - K0 row over the union of both patterns (both ascending).
      SparseRow& d = full[a];
      d.cols.clear();
      d.vals.clear();
      const int* ci = K0_.innerIndexPtr() + K0_.outerIndexPtr()[dof];
      const double* cv = K0_.valuePtr() + K0_.outerIndexPtr()[dof];
      const int len = K0_.outerIndexPtr()[dof + 1] - K0_.outerIndexPtr()[dof];
      int k = 0;
      auto emit = [&](int col, double v) {
        if (v != 0.0) { d.cols.push_back(col); d.vals.push_back(v); }
      };
      for (const auto& blk : blocks)
        for (std::size_t b = 0; b < dim; ++b) {
          const int col = static_cast<int>(dim * blk.q + b);
          const double nv = blk.b[dim * a + b];
          while (k < len && ci[k] < col) { emit(ci[k], -cv[k]); ++k; }
          if (k < len && ci[k] == col) { emit(col, nv - cv[k]); ++k; }
          else emit(col, nv);
        }
      while (k < len) { emit(ci[k], -cv[k]); ++k; }
      if (d.cols.empty()) patch_.erase(dof); else patch_[dof] = d;
      const long f = sys_.free_of_dof[dof];
      if (f < 0) continue;  // a constrained row: only its reaction uses the patch
      reduced.cols.clear();
      reduced.vals.clear();
      for (std::size_t t = 0; t < d.cols.size(); ++t)
        if (const long fc = sys_.free_of_dof[static_cast<std::size_t>(d.cols[t])]; fc >= 0) {
          reduced.cols.push_back(static_cast<int>(fc));
          reduced.vals.push_back(d.vals[t]);
        }
      if (!reduced.cols.empty() && !upd_->has_row(static_cast<int>(f))) ++fresh;
      rows.emplace_back(static_cast<int>(f), reduced);
    }
  }
  // One change with more new rows than this (the PD seed: hundreds) is cheaper refactorized. The
  // rows of the first change after a factorization are all new, yet the events that follow reuse
  // them, so the budget is not a per-event cost comparison (that would refactorize every event).
  const std::size_t budget = P_.update_new_rows > 0 ? static_cast<std::size_t>(P_.update_new_rows) : upd_->max_rank() / 2;
  if (fresh > budget) return false;
  for (auto& [f, d] : rows)
    if (!upd_->set_row(f, std::move(d))) return false;
  return true;
}

template <class Model, class Block>
std::optional<std::vector<Error>> UnitOperator<Model, Block>::assemble_and_solve(const Model& model, const std::vector<DofConstraint>& bc,
                                                                                 double fraction, SolveCounters& c) {
  const std::size_t ndofs = dim * model.nodes();
  // K0_ is K of the last solve's state where no row patch is kept on it (gmres, refactorize): only
  // the rows a change reaches are computed again. (A Woodbury update leaves K0_ the base of its
  // rows, which the patch, partly rewritten by a failed update, no longer describes.)
  const bool refresh = P_.update != UpdateMode::woodbury && patch_.empty() && K0_.rows() == static_cast<Eigen::Index>(ndofs) &&
                       alive_seen_.size() == model.alive.size() && kind_seen_.size() == model.kind.size();
  upd_.reset();
  patch_.clear();
  auto t = Clock::now();
  if (refresh) {
    K0_ = refreshed_operator(model, c);  // the same K as assemble(): each row from the same law and state
    c.rows_s += seconds_since(t);
  } else {
    K0_ = assemble(model);
    c.assemble_s += seconds_since(t);
  }
  t = Clock::now();
  auto sys = reduce(K0_, bc);
  if (!sys) return sys.errors();
  sys_ = std::move(*sys);
  value_of_dof_.assign(ndofs, std::nan(""));
  for (const auto& k : sys_.constraints) value_of_dof_[k.dof] = k.value;
  c.reduce_s += seconds_since(t);
  rhs0_ = reduced_rhs(sys_, 1.0);
  alive_seen_ = model.alive;
  kind_seen_ = model.kind;
  if (auto e = backend_->solve(sys_.Kff, rhs0_, u_free_, fraction, c, last)) return e;
  finish(u_free_, ndofs);
  if (SparseLU* lu = backend_->factorization(); lu != nullptr && P_.update == UpdateMode::woodbury && P_.update_rank > 0)
    upd_ = std::make_unique<WoodburyRowUpdate>(*lu, sys_.Kff, static_cast<std::size_t>(P_.update_rank));
  return std::nullopt;
}

}  // namespace ccmpd::fracture
