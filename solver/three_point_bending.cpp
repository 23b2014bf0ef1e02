#include "three_point_bending.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <optional>
#include <set>

#include "constraints.hpp"
#include "elapsed.hpp"
#include "partial_area.hpp"
#include "pddo.hpp"
#include "sparse_solver.hpp"
#include "stability.hpp"
#include "stepped_run.hpp"
#include "woodbury.hpp"

namespace ccmpd::three_point_bending {

using nlohmann::json;

namespace {

double grid_extent(const Spec& spec, int axis) {
  const auto g = UniformGrid::make(2, spec.size, spec.dx);
  return g.coord(g.n[static_cast<std::size_t>(axis)] - 1);
}
}  // namespace

Params params_from_spec(const Spec& spec) {
  Params p;
  const json& d = spec.doc;
  const double Lx = grid_extent(spec, 0), Ly = grid_extent(spec, 1);
  const json& sup = object_or_empty(d, "supports");
  p.A = point_or<2>(sup, "A", {0.0, 0.0});
  p.B = point_or<2>(sup, "B", {Lx, 0.0});
  p.C = point_or<2>(sup, "C", {0.5 * spec.size[0], Ly});
  const json& load = object_or_empty(d, "loading");
  p.final_displacement = load.value("final_displacement", 0.012);
  p.steps = static_cast<int>(load.value("steps", 1000.0));
  const json& pc = object_or_empty(d, "precrack");
  p.crack_x = pc.value("x", 0.5 * spec.size[0]);
  p.crack_length = pc.value("length", 1.0);
  p.G0 = d["material"].value("G0", 0.0);
  const json& fr = object_or_empty(d, "fracture");
  p.s0 = fr.contains("s0") ? fr["s0"].get<double>()
                           : lps::critical_stretch(p.G0, spec.material.E, spec.material.nu, spec.horizon);
  p.break_tolerance = fr.value("break_tolerance", 1e-9);
  p.max_events = static_cast<int>(fr.value("max_events", 100000.0));
  p.seed_radius = fr.value("seed_radius", 3.0 * spec.horizon);
  p.seed_fraction = fr.value("seed_fraction", 0.5);
  p.scheme2 = fr.value("scheme2", true);
  p.update_iterations = static_cast<int>(fr.value("update_iterations", 8.0));
  const std::string mode = fr.value("update", std::string("woodbury"));
  p.update = mode == "gmres" ? UpdateMode::gmres : mode == "refactorize" ? UpdateMode::refactorize : UpdateMode::woodbury;
  p.update_rank = static_cast<int>(fr.value("update_rank", 600.0));
  p.update_new_rows = static_cast<int>(fr.value("update_new_rows", 0.0));
  p.snapshot_steps = snapshot_steps(d, p.steps, 10);
  return p;
}

double memory_bytes(const Spec& spec) {
  double n = 1.0;
  for (double L : spec.size) n *= std::floor(L / spec.dx + 1e-9) + 1.0;
  // Family sizes without building a stencil (the grid may be absurd): disk areas in cells, + ring.
  const double m = spec.horizon / spec.dx, pi = 3.14159265358979323846;
  const double S = pi * (m + 1.0) * (m + 1.0), S2 = pi * (2.0 * m + 1.0) * (2.0 * m + 1.0);
  const double nnz = 4.0 * n * S2;
  // A Woodbury update (fracture.update "woodbury") keeps W = K0^-1 E_R: 2n x update_rank doubles per operator.
  const json& fr = object_or_empty(spec.doc, "fracture");
  const bool woodbury = fr.value("update", std::string("woodbury")) == "woodbury";
  const double W = woodbury ? 2.0 * 2.0 * n * fr.value("update_rank", 600.0) * 8.0 : 0.0;
  return 2.0 * nnz * (40.0 + 4.0 * 8.0) + n * (2.0 * S + 30.0 * 8.0) + W;
}

bool crosses_precrack(double xp, double yp, double xq, double yq, double xc, double a) {
  if ((xp - xc) * (xq - xc) >= 0.0) return false;
  const double y = yp + (yq - yp) * (xc - xp) / (xq - xp);
  return y >= 0.0 && y <= a;
}

std::vector<NodeKind> switch_nodes(const lps::Model& m, const std::vector<NodeKind>& kind,
                                   const std::vector<std::uint8_t>& has_broken, double radius) {
  std::vector<NodeKind> out = kind;
  const auto reach = family_stencil(radius, m.grid.dx);  // nodes whose cell meets the disk
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  std::vector<std::size_t> todo;
  std::vector<std::uint8_t> done(m.nodes(), 0);
  for (std::size_t p = 0; p < m.nodes(); ++p)
    if (out[p] == NodeKind::pd && has_broken[p] != 0) todo.push_back(p);
  while (!todo.empty()) {
    const std::size_t p = todo.back();
    todo.pop_back();
    if (done[p] != 0) continue;
    done[p] = 1;
    const long i = static_cast<long>(p % m.nx()), j = static_cast<long>(p / m.nx());
    for (const auto& e : reach) {
      const long ii = i + e.di, jj = j + e.dj;
      if (ii < 0 || jj < 0 || ii >= nx || jj >= ny) continue;
      const auto q = static_cast<std::size_t>(jj * nx + ii);
      if (out[q] == NodeKind::pd) continue;
      out[q] = NodeKind::pd;
      if (has_broken[q] != 0) todo.push_back(q);  // a new PD node with broken bonds switches its own
    }
  }
  return out;
}

std::vector<Error> check(const Spec& spec) {
  std::vector<Error> errors;
  if (spec.pd_model.type != PdModelType::state_based)
    errors.push_back({"/pd_model/type", "three_point_bending uses the linearized state-based model: set \"state_based\""});
  const json& d = spec.doc;
  const double Lx = grid_extent(spec, 0), Ly = grid_extent(spec, 1), tol = 1e-9 * spec.dx;
  const bool has_s0 = d.contains("fracture") && d["fracture"].contains("s0");
  if (!d["material"].contains("G0") && !has_s0)
    errors.push_back({"/material/G0", "three_point_bending needs the fracture energy G0 (or fracture.s0)"});
  if (d.contains("supports"))
    for (const char* k : {"A", "B", "C"}) {
      if (!d["supports"].contains(k)) continue;
      const double x = d["supports"][k][0].get<double>(), y = d["supports"][k][1].get<double>();
      if (x < -tol || x > Lx + tol || y < -tol || y > Ly + tol)
        errors.push_back({std::string("/supports/") + k, "lies outside the grid [0, " + format_number(Lx) + "] x [0, " + format_number(Ly) + "]"});
    }
  if (errors.empty()) {
    const Params p = params_from_spec(spec);
    const auto g = UniformGrid::make(2, spec.size, spec.dx);
    const std::size_t a = nearest_node(g, p.A[0], p.A[1]), b = nearest_node(g, p.B[0], p.B[1]), c = nearest_node(g, p.C[0], p.C[1]);
    if (a == b || a == c || b == c) errors.push_back({"/supports", "A, B and C must be different nodes"});
    if (p.crack_x <= spec.dx || p.crack_x >= Lx - spec.dx)
      errors.push_back({"/precrack/x", "must lie inside the plate, at least one dx from its sides"});
    if (p.crack_length >= Ly - spec.horizon)
      errors.push_back({"/precrack/length", "must be shorter than the depth minus one horizon"});
    if (p.steps < 1) errors.push_back({"/loading/steps", "must be at least 1"});
    if (!(p.s0 > 0.0)) errors.push_back({"/fracture/s0", "the critical stretch must be positive"});
  }
  return errors;
}

namespace {

struct Counters {
  double assemble_s = 0, reduce_s = 0, analyse_s = 0, factor_s = 0, solve_s = 0, check_s = 0, post_s = 0, rows_s = 0, woodbury_s = 0;
  int factorizations = 0, symbolic_reused = 0, gmres_solves = 0, gmres_iterations = 0;
  int woodbury_solves = 0, woodbury_max_rank = 0;
  long long woodbury_columns = 0, rows_recomputed = 0;
  double worst_residual = 0, min_rcond = 1.0, min_capacitance_rcond = 1.0;
  int refinements = 0, max_refinements = 0;  // explicit refinement steps of the LU solves (total, most in one)
};

// Stability guards (docs/stability.md): a factorization whose condition estimate is below
// kMinRcond is singular to working precision (a rigid-body mode the supports leave free), and a
// solve whose residual stays above kMaxResidual after refinement is not trusted.
constexpr double kMinRcond = 1e-13;
constexpr double kMaxResidual = 1e-8;
// Residual target of a Woodbury or GMRES update (relative, ||K u - f|| / ||f||).
constexpr double kUpdateTol = 1e-12;

// One typing's operator for the unit load u_y(C) = -1 and its solution u, with the reactions
// F = K u on every dof. The base: K0 (unconstrained, kept for the reactions, MFEM-style), its
// reduced system and LU. A later bond state or typing changes only the rows of the nodes that the
// change reaches; those rows are recomputed from the laws, and their differences to K0 enter a
// Woodbury update of the base LU (fracture.update "woodbury") until their number exceeds
// fracture.update_rank, when K is assembled and factorized again.
class UnitOperator {
 public:
  std::optional<std::vector<Error>> solve(const lps::Model& model, const std::vector<DofConstraint>& bc, const Params& P, Counters& c);
  std::vector<double> u, F;
  long long nnz() const { return K0_.nonZeros(); }

 private:
  CsrMatrix K0_;
  ConstrainedSystem sys_;
  // Refinement only when the residual check fails (1e-10): refining further lowers ||K u - f|| but
  // not the sum of the free-node residuals, which is what e_r (89) of a pure-FEM model measures
  // (129k dofs: 1.24e-12 unrefined, 1.2e-11 after two long-double refinement steps).
  SparseLU lu_;
  std::unique_ptr<WoodburyRowUpdate> upd_;
  std::vector<double> rhs0_, value_of_dof_;  // base right-hand side; prescribed value per dof (NaN: free)
  std::vector<std::uint8_t> alive_seen_;     // the bond state and typing the rows describe
  std::vector<NodeKind> kind_seen_;
  std::map<std::size_t, SparseRow> patch_;   // dof -> (K - K0) row, full indexing

  std::optional<std::vector<Error>> assemble_and_solve(const lps::Model& model, const std::vector<DofConstraint>& bc, const Params& P,
                                                       Counters& c);
  bool update_rows(const lps::Model& model, const Params& P, Counters& c);  // false: refactorize (rank or new-row budget spent)
  void finish(const std::vector<double>& x, std::size_t ndofs);
};

void UnitOperator::finish(const std::vector<double>& x, std::size_t ndofs) {
  u = expand(sys_, x, 1.0, ndofs);
  F = apply_operator(K0_, u);
  for (const auto& [dof, row] : patch_)
    for (std::size_t t = 0; t < row.cols.size(); ++t) F[dof] += row.vals[t] * u[static_cast<std::size_t>(row.cols[t])];
}

std::optional<std::vector<Error>> UnitOperator::solve(const lps::Model& model, const std::vector<DofConstraint>& bc, const Params& P,
                                                      Counters& c) {
  if (P.update != UpdateMode::woodbury || upd_ == nullptr) return assemble_and_solve(model, bc, P, c);
  const auto tr = Clock::now();
  const bool fits = update_rows(model, P, c);
  c.rows_s += seconds_since(tr);
  if (!fits) return assemble_and_solve(model, bc, P, c);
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
  if (!x) return assemble_and_solve(model, bc, P, c);  // capacitance ill-conditioned or residual: start afresh
  const auto& st = upd_->stats();
  ++c.woodbury_solves;
  c.woodbury_s += st.solve_s;
  c.woodbury_max_rank = std::max(c.woodbury_max_rank, static_cast<int>(upd_->rank()));
  c.min_capacitance_rcond = std::min(c.min_capacitance_rcond, st.capacitance_rcond);
  c.worst_residual = std::max(c.worst_residual, st.residual);
  finish(*x, 2 * model.nodes());
  alive_seen_ = model.alive;
  kind_seen_ = model.kind;
  return std::nullopt;
}

bool UnitOperator::update_rows(const lps::Model& model, const Params& P, Counters& c) {
  const std::size_t n = model.nodes(), S = model.S();
  // Rows a change can reach: a node's own kind; a bond (p, s) enters m_p, theta_p and the rows of p
  // and of every node whose family holds p (theta_p in their t_ji).
  std::vector<std::uint8_t> mark(n, 0);
  for (std::size_t p = 0; p < n; ++p) {
    if (model.kind[p] != kind_seen_[p]) mark[p] = 1;
    bool bond_changed = false;
    for (std::size_t s = 0; s < S && !bond_changed; ++s) bond_changed = model.alive[p * S + s] != alive_seen_[p * S + s];
    if (!bond_changed) continue;
    mark[p] = 1;
    for (std::size_t s = 0; s < S; ++s)
      if (const long q = model.neighbour(p, s); q >= 0) mark[static_cast<std::size_t>(q)] = 1;
  }
  std::vector<lps::RowBlock> blocks;
  SparseRow full[2], reduced;
  std::vector<std::pair<int, SparseRow>> rows;  // reduced row -> its delta, applied below
  std::size_t fresh = 0;
  for (std::size_t p = 0; p < n; ++p) {
    if (mark[p] == 0) continue;
    ++c.rows_recomputed;
    lps::assemble_row(model, p, blocks);
    for (int a = 0; a < 2; ++a) {
      const std::size_t dof = 2 * p + static_cast<std::size_t>(a);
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
        for (int b = 0; b < 2; ++b) {
          const int col = static_cast<int>(2 * blk.q) + b;
          const double nv = blk.b[2 * a + b];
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
  const std::size_t budget = P.update_new_rows > 0 ? static_cast<std::size_t>(P.update_new_rows) : upd_->max_rank() / 2;
  if (fresh > budget) return false;
  for (auto& [f, d] : rows)
    if (!upd_->set_row(f, std::move(d))) return false;
  return true;
}

std::optional<std::vector<Error>> UnitOperator::assemble_and_solve(const lps::Model& model, const std::vector<DofConstraint>& bc,
                                                                   const Params& P, Counters& c) {
  const std::size_t ndofs = 2 * model.nodes();
  upd_.reset();
  patch_.clear();
  auto t = Clock::now();
  K0_ = lps::assemble(model);
  c.assemble_s += seconds_since(t);
  t = Clock::now();
  auto sys = reduce(K0_, bc);
  if (!sys) return sys.errors();
  sys_.free_of_dof = std::move(sys->free_of_dof);
  sys_.free_dofs = std::move(sys->free_dofs);
  sys_.constraints = std::move(sys->constraints);
  sys_.Kff = std::move(sys->Kff);
  sys_.Kfc = std::move(sys->Kfc);
  value_of_dof_.assign(ndofs, std::nan(""));
  for (const auto& k : sys_.constraints) value_of_dof_[k.dof] = k.value;
  c.reduce_s += seconds_since(t);
  rhs0_ = reduced_rhs(sys_, 1.0);
  alive_seen_ = model.alive;
  kind_seen_ = model.kind;
  if (P.update == UpdateMode::gmres && P.update_iterations > 0 && lu_.factorized()) {
    // The bond state changed a little: GMRES preconditioned by the last factorization.
    int it = 0;
    auto x = lu_.solve_nearby(sys_.Kff, rhs0_, kUpdateTol, P.update_iterations, it);
    c.gmres_iterations += it;
    c.solve_s += lu_.stats().solve_s;
    if (x) {
      ++c.gmres_solves;
      c.worst_residual = std::max(c.worst_residual, lu_.stats().residual);
      finish(*x, ndofs);
      return std::nullopt;
    }
  }
  auto f = lu_.factorize(sys_.Kff);
  if (!f) {
    auto errors = f.errors();
    for (auto& e : errors)
      if (e.pointer.empty()) {
        e.pointer = "/supports";
        e.reason += ": the supports leave a rigid-body motion free (supports.A_type \"roller\" fixes no x displacement)";
      }
    return errors;
  }
  const auto& st = lu_.stats();
  if (!(st.rcond >= kMinRcond))
    return std::vector<Error>{{"/supports", "the stiffness is singular to working precision (UMFPACK rcond " + format_number(st.rcond) +
                                                " < " + format_number(kMinRcond) +
                                                "): the supports leave a rigid-body motion free (supports.A_type \"roller\" fixes no x displacement)",
                               ErrorKind::numerical}};
  c.analyse_s += st.analyse_s;
  c.factor_s += st.factor_s;
  ++c.factorizations;
  c.symbolic_reused += st.reused_symbolic ? 1 : 0;
  c.min_rcond = std::min(c.min_rcond, st.rcond);
  auto x = lu_.solve(rhs0_);
  if (!x) return x.errors();
  c.refinements += lu_.stats().refinements;
  c.max_refinements = std::max(c.max_refinements, lu_.stats().refinements);
  if (!(lu_.stats().residual <= kMaxResidual))
    return std::vector<Error>{{"", "the solve did not reach ||K u - f|| / ||f|| <= " + format_number(kMaxResidual) + " (residual " +
                                       format_number(lu_.stats().residual) + " after " + std::to_string(lu_.stats().refinements) +
                                       " refinement steps, rcond " + format_number(lu_.stats().rcond) + ")",
                               ErrorKind::numerical}};
  c.solve_s += lu_.stats().solve_s;
  c.worst_residual = std::max(c.worst_residual, lu_.stats().residual);
  finish(*x, ndofs);
  if (P.update == UpdateMode::woodbury && P.update_rank > 0)
    upd_ = std::make_unique<WoodburyRowUpdate>(lu_, sys_.Kff, static_cast<std::size_t>(P.update_rank));
  return std::nullopt;
}

// The largest positive unit-load stretch over the alive bonds of PD nodes (or of the nodes in `only`).
struct Critical { double s1 = 0.0; std::vector<std::pair<std::size_t, std::size_t>> bonds; };
Critical most_stretched(const lps::Model& m, const std::vector<double>& u1, const std::vector<std::uint8_t>& include,
                        double tolerance) {
  Critical c;
  const std::size_t S = m.S();
  for (std::size_t p = 0; p < m.nodes(); ++p) {
    if (include[p] == 0) continue;
    for (std::size_t s = 0; s < S; ++s)
      if (m.alive[p * S + s] != 0) c.s1 = std::max(c.s1, lps::bond_stretch(m, u1, p, s));
  }
  if (c.s1 <= 0.0) return c;
  for (std::size_t p = 0; p < m.nodes(); ++p) {
    if (include[p] == 0) continue;
    for (std::size_t s = 0; s < S; ++s)
      if (m.alive[p * S + s] != 0 && lps::bond_stretch(m, u1, p, s) >= (1.0 - tolerance) * c.s1) c.bonds.push_back({p, s});
  }
  return c;
}

}  // namespace

Outcome<Result> run(const Spec& spec, Progress& progress) {
  const auto t0 = Clock::now();
  const Params P = params_from_spec(spec);
  const auto grid = UniformGrid::make(2, spec.size, spec.dx);
  lps::Model model = lps::Model::make(grid, spec.material.E, spec.material.nu, spec.material.thickness, spec.horizon);
  const std::size_t n = model.nodes(), S = model.S();
  const double dx = grid.dx;

  // Pre-crack: the cell-centre line x_c nearest above crack_x, from y = 0 to crack_length. FEM: its
  // column of cells is removed (a notch one cell wide); PD: every bond crossing the segment is cut.
  const auto ic = static_cast<std::size_t>(std::floor(P.crack_x / dx + 1e-9));
  const double xc = (static_cast<double>(ic) + 0.5) * dx, a0 = P.crack_length;
  for (std::size_t j = 0; j + 1 < grid.n[1]; ++j)
    if (grid.coord(j + 1) <= a0 + 1e-9 * dx) model.cell_active[j * (grid.n[0] - 1) + ic] = 0;
  std::vector<double> area0(n, 0.0);  // bond area inside the grid, for the damage
  for (std::size_t p = 0; p < n; ++p)
    for (std::size_t s = 0; s < S; ++s) {
      if (model.alive[p * S + s] == 0) continue;
      area0[p] += model.stencil[s].area;
      const auto q = static_cast<std::size_t>(model.neighbour(p, s));
      if (crosses_precrack(model.x(p), model.y(p), model.x(q), model.y(q), xc, a0)) model.alive[p * S + s] = 0;
    }
  model.update_weighted_volumes();

  // Supports: A pinned, B roller (u_y = 0), C: u_y = -lambda (unit value, scaled per step).
  const std::size_t nA = nearest_node(grid, P.A[0], P.A[1]), nB = nearest_node(grid, P.B[0], P.B[1]),
                    nC = nearest_node(grid, P.C[0], P.C[1]);
  // supports.A_type "roller" (docs/stability.md): A fixes u_y only, so nothing fixes the x translation.
  const bool a_roller = spec.doc.contains("supports") && spec.doc["supports"].value("A_type", std::string("pinned")) == "roller";
  std::vector<DofConstraint> bc = {{2 * nA, 0.0}, {2 * nA + 1, 0.0}, {2 * nB + 1, 0.0}, {2 * nC + 1, -1.0}};
  if (a_roller) bc.erase(bc.begin());

  // Seed zone around the pre-crack tip.
  std::vector<std::uint8_t> seed_zone(n, 0);
  for (std::size_t p = 0; p < n; ++p)
    seed_zone[p] = std::hypot(model.x(p) - xc, model.y(p) - a0) <= P.seed_radius + 1e-9 * dx ? 1 : 0;

  Result r;
  Counters cnt;
  UnitOperator s1, s2;
  std::vector<std::uint8_t> has_broken(n, 0);   // node has a bond broken during the run
  std::vector<NodeKind> kind2 = model.kind;
  bool seeded = false, changed = true, changed_since_s2 = true, stopped = false;
  int events = 0, growth_start = -1, seed_step = -1;
  long long broken_pairs = 0;
  double tip_x = xc, tip_y = a0;
  Critical crit, seed_crit;
  std::size_t next_snapshot = 0;
  auto t_loop = Clock::now();

  for (int step = 1; step <= P.steps && !stopped; ++step) {
    if (progress.cancel_requested()) return Error{"", "cancelled", ErrorKind::cancelled};
    const double lam = P.final_displacement * step / P.steps;
    int breaks_step = 0, solves_step = 0;
    while (true) {
      if (changed) {
        if (auto e = s1.solve(model, bc, P, cnt)) return *e;
        ++solves_step;
        const auto tc = Clock::now();
        std::vector<std::uint8_t> pd(n, 0);
        for (std::size_t p = 0; p < n; ++p) pd[p] = model.kind[p] == NodeKind::pd ? 1 : 0;
        crit = seeded ? most_stretched(model, s1.u, pd, P.break_tolerance) : Critical{};
        if (!seeded) seed_crit = most_stretched(model, s1.u, seed_zone, 0.0);
        cnt.check_s += seconds_since(tc);
        changed = false;
      }
      if (!seeded && lam * seed_crit.s1 >= P.seed_fraction * P.s0) {
        for (std::size_t p = 0; p < n; ++p)
          if (seed_zone[p] != 0) model.kind[p] = NodeKind::pd;
        seeded = true;
        seed_step = step;
        changed = changed_since_s2 = true;
        continue;
      }
      if (seeded && lam * crit.s1 > P.s0) {
        if (events >= P.max_events) {
          r.warnings.push_back("fracture.max_events (" + std::to_string(P.max_events) + ") reached at step " +
                               std::to_string(step) + ": the run stops here");
          stopped = true;
          break;
        }
        ++events;
        for (auto [p, s] : crit.bonds) {
          if (model.alive[p * S + s] == 0 || lam * lps::bond_stretch(model, s1.u, p, s) <= P.s0) continue;
          const auto q = static_cast<std::size_t>(model.neighbour(p, s));
          model.cut(p, s);
          has_broken[p] = has_broken[q] = 1;
          ++broken_pairs;
          ++breaks_step;
          const double my = 0.5 * (model.y(p) + model.y(q));
          if (my > tip_y) { tip_y = my; tip_x = 0.5 * (model.x(p) + model.x(q)); }
        }
        model.kind = switch_nodes(model, model.kind, has_broken, model.delta);
        if (growth_start < 0) growth_start = step;
        // Progress inside a step: an unstable crack run breaks hundreds of bonds at one load.
        progress.report(static_cast<double>(step - 1) / P.steps,
                        "step " + std::to_string(step) + "/" + std::to_string(P.steps) + ", break event " + std::to_string(events) +
                            ": broken " + std::to_string(broken_pairs) + ", crack tip y " + format_number(tip_y));
        changed = changed_since_s2 = true;
        continue;
      }
      break;
    }
    if (stopped && changed) break;
    // Scheme 2 typing of the same bond state, solved at the same load (post-processing).
    const auto tp = Clock::now();
    if (P.scheme2 && changed_since_s2) {
      std::vector<NodeKind> seedk(n, NodeKind::fem);
      for (std::size_t p = 0; p < n; ++p) seedk[p] = seeded && seed_zone[p] != 0 ? NodeKind::pd : NodeKind::fem;
      kind2 = switch_nodes(model, seedk, has_broken, 2.0 * model.delta);
      for (std::size_t p = 0; p < n; ++p)
        if (model.kind[p] == NodeKind::pd) kind2[p] = NodeKind::pd;
      lps::Model m2 = model;
      m2.kind = kind2;
      if (auto e = s2.solve(m2, bc, P, cnt)) return *e;
      changed_since_s2 = false;
    }
    cnt.post_s += seconds_since(tp);
    const double FA = lam * s1.F[2 * nA + 1], FB = lam * s1.F[2 * nB + 1], FC = lam * s1.F[2 * nC + 1];
    const double e1 = out_of_balance_89(FA, FB, FC);
    json er = {{"scheme1", e1}};
    json h = {{"step", step}, {"load", lam}, {"u_C", -lam}, {"F_A", FA}, {"F_B", FB}, {"F_C", FC},
              {"F_A_x", lam * s1.F[2 * nA]}, {"broken_bonds", broken_pairs}, {"breaks", breaks_step}, {"solves", solves_step},
              {"crack_tip", {tip_x, tip_y}}};
    std::size_t npd = 0, npd2 = 0;
    for (std::size_t p = 0; p < n; ++p) {
      npd += model.kind[p] == NodeKind::pd ? 1 : 0;
      npd2 += kind2[p] == NodeKind::pd ? 1 : 0;
    }
    h["pd_nodes"] = npd;
    if (P.scheme2) {
      const double e2 = out_of_balance_89(lam * s2.F[2 * nA + 1], lam * s2.F[2 * nB + 1], lam * s2.F[2 * nC + 1]);
      er["scheme2"] = e2;
      h["pd_nodes_scheme2"] = npd2;
      h["F_C_scheme2"] = lam * s2.F[2 * nC + 1];
    }
    h["e_r"] = er;
    r.history.push_back(h);
    if (next_snapshot < P.snapshot_steps.size() && P.snapshot_steps[next_snapshot] <= step) {
      while (next_snapshot < P.snapshot_steps.size() && P.snapshot_steps[next_snapshot] <= step) ++next_snapshot;
      const auto ts = Clock::now();
      FieldSnapshot snap;
      snap.step = step;
      snap.load = lam;
      snap.displacement.resize(2 * n);
      for (std::size_t k = 0; k < 2 * n; ++k) snap.displacement[k] = lam * s1.u[k];
      snap.d2 = pddo::d2_indicator(model, snap.displacement);
      snap.damage.resize(n);
      snap.node_kind.resize(n);
      for (std::size_t p = 0; p < n; ++p) {
        double a = 0;
        for (std::size_t s = 0; s < S; ++s)
          if (model.alive[p * S + s] != 0) a += model.stencil[s].area;
        snap.damage[p] = area0[p] > 0 ? 1.0 - a / area0[p] : 0.0;
        snap.node_kind[p] = static_cast<int>(model.kind[p]);
      }
      r.snapshots.push_back(std::move(snap));
      cnt.post_s += seconds_since(ts);
    }
    progress.report(static_cast<double>(step) / P.steps,
                    "step " + std::to_string(step) + "/" + std::to_string(P.steps) + ": broken " + std::to_string(broken_pairs) +
                        ", PD nodes " + std::to_string(npd) + ", crack tip y " + format_number(tip_y));
  }
  const double loop_s = seconds_since(t_loop);

  // Final state: reactions over all nodes (contract keys), node data for the files.
  const double lam_end = r.history.empty() ? 0.0 : r.history.back()["load"].get<double>();
  r.scene = spec.scene;
  r.nodes = n;
  r.horizon = spec.horizon;
  r.m = spec.m;
  r.dx = dx;
  r.reactions.resize(2 * n);
  for (std::size_t k = 0; k < 2 * n; ++k) r.reactions[k] = lam_end * s1.F[k];
  summarise_reactions(r, 2);
  r.coordinates.resize(2 * n);
  r.node_kind.resize(n);
  for (std::size_t p = 0; p < n; ++p) {
    r.coordinates[2 * p] = model.x(p);
    r.coordinates[2 * p + 1] = model.y(p);
    r.node_kind[p] = static_cast<int>(model.kind[p]);
  }
  r.pd_nodes = static_cast<std::size_t>(std::count(model.kind.begin(), model.kind.end(), NodeKind::pd));
  for (std::size_t j = 0; j + 1 < grid.n[1]; ++j)
    for (std::size_t i = 0; i + 1 < grid.n[0]; ++i) {
      if (model.cell_active[j * (grid.n[0] - 1) + i] == 0) continue;
      const auto p = static_cast<long long>(grid.index(i, j));
      const auto nx = static_cast<long long>(grid.n[0]);
      r.cells.insert(r.cells.end(), {p, p + 1, p + 1 + nx, p + nx});
    }
  r.extra["growth_start_step"] = growth_start < 0 ? json(nullptr) : json(growth_start);
  r.extra["seed_step"] = seed_step < 0 ? json(nullptr) : json(seed_step);
  r.extra["critical_stretch"] = P.s0;
  r.extra["crack_tip"] = {tip_x, tip_y};
  r.extra["broken_bonds"] = broken_pairs;
  r.extra["break_events"] = events;
  r.extra["family_size"] = S;
  r.extra["scene_parameters"] = {{"supports", {{"A", P.A}, {"B", P.B}, {"C", P.C}}},
                                 {"support_nodes", {{"A", {model.x(nA), model.y(nA)}}, {"B", {model.x(nB), model.y(nB)}}, {"C", {model.x(nC), model.y(nC)}}}},
                                 {"loading", {{"final_displacement", P.final_displacement}, {"steps", P.steps}}},
                                 {"precrack", {{"x", P.crack_x}, {"x_line", xc}, {"length", a0}}},
                                 {"fracture", {{"s0", P.s0}, {"break_tolerance", P.break_tolerance}, {"max_events", P.max_events},
                                               {"seed_radius", P.seed_radius}, {"seed_fraction", P.seed_fraction}, {"scheme2", P.scheme2},
                                               {"update", update_mode_name(P.update)}, {"update_rank", P.update_rank},
                                               {"update_new_rows", P.update_new_rows},
                                               {"update_iterations", P.update_iterations}}},
                                 {"snapshot_steps", P.snapshot_steps}};
  r.extra["solver"] = {{"name", std::string("UMFPACK (umfpack_dl), IRSTEP 0, explicit residual check; changes of K: ") +
                                    (P.update == UpdateMode::woodbury ? "Woodbury row update of the last LU"
                                     : P.update == UpdateMode::gmres  ? "GMRES preconditioned by the last LU"
                                                                      : "refactorization")},
                       {"update", update_mode_name(P.update)},
                       {"woodbury_solves", cnt.woodbury_solves},
                       {"woodbury_columns", cnt.woodbury_columns},
                       {"woodbury_max_rank", cnt.woodbury_max_rank},
                       {"min_capacitance_rcond", cnt.min_capacitance_rcond},
                       {"rows_recomputed", cnt.rows_recomputed},
                       {"blas", blas_in_use()},
                       {"factorizations", cnt.factorizations},
                       {"gmres_solves", cnt.gmres_solves},
                       {"gmres_iterations", cnt.gmres_iterations},
                       {"symbolic_reused", cnt.symbolic_reused},
                       {"min_rcond", cnt.min_rcond},
                       {"worst_residual", cnt.worst_residual},
                       {"dofs", 2 * n},
                       {"nnz_last", s1.nnz()},
                       {"refinements", cnt.refinements}};
  r.extra["numerics"] = solve_numerics(cnt.min_rcond, cnt.worst_residual, cnt.refinements, cnt.max_refinements, 1e-10, kMinRcond);
  r.timings.assemble_s = cnt.assemble_s;
  r.timings.more["reduce_s"] = cnt.reduce_s;
  r.timings.more["analyse_s"] = cnt.analyse_s;
  r.timings.more["factor_s"] = cnt.factor_s;
  r.timings.more["solve_s"] = cnt.solve_s;
  r.timings.more["stretch_check_s"] = cnt.check_s;
  r.timings.more["rows_s"] = cnt.rows_s;
  r.timings.more["woodbury_s"] = cnt.woodbury_s;
  r.timings.more["postprocess_s"] = cnt.post_s;
  r.timings.more["steps_s"] = loop_s;
  r.timings.total_s = seconds_since(t0);
  progress.report(1.0, "done");
  return r;
}

}  // namespace ccmpd::three_point_bending
