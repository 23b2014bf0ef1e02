#include "brokenshire.hpp"

#include <Eigen/IterativeLinearSolvers>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <numbers>
#include <optional>
#include <set>

#include "constraints.hpp"
#include "elapsed.hpp"
#include "hex8_element.hpp"
#include "mesh3d.hpp"
#include "pddo.hpp"
#include "sparse_solver.hpp"
#include "stepped_run.hpp"

namespace ccmpd::brokenshire {

using nlohmann::json;

namespace {

double dist2(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  return (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]);
}
}  // namespace

Params params_from_spec(const Spec& spec) {
  Params p;
  const json& d = spec.doc;
  for (std::size_t a = 0; a < 3; ++a) p.size[a] = spec.size.size() == 3 ? spec.size[a] : 0.1;
  const double L = p.size[0], W = p.size[1], H = p.size[2];
  const auto disc = resolved_discretisation(spec);
  p.dx = disc.dx;
  p.delta = disc.horizon;
  const json& mesh = object_or_empty(d, "mesh");
  p.core_min = point_or<3>(mesh, "core_min", {std::max(0.0, 0.5 * L - W), 0.0, 0.0});
  p.core_max = point_or<3>(mesh, "core_max", {std::min(L, 0.5 * L + W), W, H});
  p.growth = mesh.value("growth", 1.2);
  p.h_max = mesh.value("h_max", 4.0 * p.dx);
  const json& notch = object_or_empty(d, "notch");
  p.notch_centre = {notch.value("x", 0.5 * L), notch.value("y", 0.5 * W), H};
  p.notch_angle_deg = notch.value("angle_deg", 45.0);
  p.notch_depth = notch.value("depth", 0.025);
  p.notch_width = notch.value("width", 0.005);
  const json& c = object_or_empty(d, "corners");
  p.corner[0] = point_or<3>(c, "A", {L, W, 0.0});
  p.corner[1] = point_or<3>(c, "B", {L, 0.0, 0.0});
  p.corner[2] = point_or<3>(c, "C", {0.0, 0.0, 0.0});
  p.corner[3] = point_or<3>(c, "D", {0.0, W, 0.0});
  const json& load = object_or_empty(d, "loading");
  p.final_displacement = load.value("final_displacement", 0.001);
  p.steps = static_cast<int>(load.value("steps", 7000.0));
  p.G0 = d["material"].value("G0", 0.0);
  const json& fr = object_or_empty(d, "fracture");
  p.s0 = fr.contains("s0") ? fr["s0"].get<double>() : lps3d::critical_stretch(p.G0, spec.material.E, spec.material.nu, p.delta);
  p.break_tolerance = fr.value("break_tolerance", 1e-9);
  p.max_events = static_cast<int>(fr.value("max_events", 100000.0));
  p.seed_radius = fr.value("seed_radius", 2.0 * p.delta);
  p.seed_fraction = fr.value("seed_fraction", 0.5);
  p.scheme2 = fr.value("scheme2", true);
  p.update_iterations = fr.value("update", std::string("gmres")) == "refactorize" ? 0 : static_cast<int>(fr.value("update_iterations", 20.0));
  const json& so = object_or_empty(d, "solver");
  p.solver = so.value("type", std::string("direct")) == "bicgstab" ? SolverKind::bicgstab : SolverKind::direct;
  p.preconditioner = so.value("preconditioner", std::string("jacobi")) == "ilut" ? Preconditioner::ilut : Preconditioner::jacobi;
  p.solver_tolerance = so.value("tolerance", 1e-10);
  p.max_iterations = static_cast<int>(so.value("max_iterations", 5000.0));
  p.snapshot_steps = snapshot_steps(d, p.steps, 7);
  return p;
}

Discretisation resolved_discretisation(const Spec& spec) {
  const json& d = spec.doc;
  const double resolution = d.contains("grid") ? d["grid"].value("resolution", 1.0) : 1.0;
  Discretisation r;
  r.dx = spec.dx / resolution;
  r.horizon = d.contains("m") ? d["m"].get<double>() * r.dx : spec.horizon;
  r.m = r.horizon / r.dx;
  return r;
}

std::array<double, 3> notch_normal(const Params& p) {
  const double a = p.notch_angle_deg * std::numbers::pi / 180.0;
  return {std::sin(a), std::cos(a), 0.0};
}

double notch_distance(const Params& p, const std::array<double, 3>& x) {
  const auto n = notch_normal(p);
  return n[0] * (x[0] - p.notch_centre[0]) + n[1] * (x[1] - p.notch_centre[1]);
}

bool notch_removes_cell(const Params& p, const std::array<double, 3>& centre, const std::array<double, 3>& h) {
  if (!(centre[2] > p.size[2] - p.notch_depth)) return false;
  const auto n = notch_normal(p);
  const double half = std::max(0.5 * p.notch_width, 0.5 * (h[0] * std::fabs(n[0]) + h[1] * std::fabs(n[1])));
  return std::fabs(notch_distance(p, centre)) <= half * (1.0 + 1e-9);
}

bool notch_cuts_bond(const Params& p, const std::array<double, 3>& a, const std::array<double, 3>& b) {
  const double sa = notch_distance(p, a), sb = notch_distance(p, b);
  if ((sa < 0.0) == (sb < 0.0)) return false;
  const double t = sa / (sa - sb);
  const double z = a[2] + t * (b[2] - a[2]);
  return z > p.size[2] - p.notch_depth;
}

double distance_to_notch_tip(const Params& p, const std::array<double, 3>& x) {
  const double a = p.notch_angle_deg * std::numbers::pi / 180.0;
  const std::array<double, 3> t{std::cos(a), -std::sin(a), 0.0};
  const std::array<double, 3> c{p.notch_centre[0], p.notch_centre[1], p.size[2] - p.notch_depth};
  // The tip segment: c + tau t with 0 <= y <= W.
  double lo = -1e300, hi = 1e300;
  if (std::fabs(t[1]) > 1e-12) {
    const double t0 = (0.0 - c[1]) / t[1], t1 = (p.size[1] - c[1]) / t[1];
    lo = std::min(t0, t1);
    hi = std::max(t0, t1);
  }
  const double tau = std::clamp((x[0] - c[0]) * t[0] + (x[1] - c[1]) * t[1], lo, hi);
  const std::array<double, 3> q{c[0] + tau * t[0], c[1] + tau * t[1], c[2]};
  return std::sqrt(dist2(x, q));
}

std::vector<NodeKind> switch_nodes(const lps3d::Model& m, const std::vector<NodeKind>& kind, const std::vector<std::uint8_t>& has_broken,
                                   const std::vector<std::uint8_t>& allowed, double radius, std::size_t& blocked) {
  std::vector<NodeKind> out = kind;
  const auto reach = lps3d::make_stencil(radius, m.mesh.dx);
  std::vector<std::size_t> todo;
  std::vector<std::uint8_t> done(m.nodes(), 0), refused(m.nodes(), 0);
  for (std::size_t p = 0; p < m.nodes(); ++p)
    if (out[p] == NodeKind::pd && has_broken[p] != 0) todo.push_back(p);
  blocked = 0;
  while (!todo.empty()) {
    const std::size_t p = todo.back();
    todo.pop_back();
    if (done[p] != 0) continue;
    done[p] = 1;
    const auto q0 = m.mesh.ijk(p);
    for (const auto& o : reach.off) {
      std::array<std::size_t, 3> t{};
      bool inside = true;
      for (std::size_t a = 0; a < 3; ++a) {
        const long v = static_cast<long>(q0[a]) + o[a];
        inside = inside && v >= static_cast<long>(m.mesh.core_lo[a]) && v <= static_cast<long>(m.mesh.core_hi[a]);
        t[a] = static_cast<std::size_t>(std::max(0L, v));
      }
      if (!inside) continue;
      const std::size_t q = m.mesh.index(t[0], t[1], t[2]);
      if (out[q] == NodeKind::pd || m.node_active[q] == 0) continue;
      if (allowed[q] == 0) {
        if (refused[q] == 0) ++blocked;
        refused[q] = 1;
        continue;
      }
      out[q] = NodeKind::pd;
      if (has_broken[q] != 0) todo.push_back(q);  // a new PD node with broken bonds switches its own
    }
  }
  return out;
}

double out_of_balance_91(double FA, double FB, double FC, double FD) {
  const double d = std::fabs(FA) + std::fabs(FB) + std::fabs(FC) + std::fabs(FD);
  return d > 0.0 ? std::fabs(FA + FB + FC + FD) / d : 0.0;
}

std::vector<Error> check(const Spec& spec) {
  std::vector<Error> errors;
  if (spec.pd_model.type != PdModelType::state_based)
    errors.push_back({"/pd_model/type", "brokenshire uses the linearized state-based model: set \"state_based\""});
  const json& d = spec.doc;
  // The Woodbury row update is the 2D scene's (its rows come from lps::assemble_row); here a
  // changed K is solved by GMRES on the last LU (update_iterations) or refactorized.
  const json& fr = object_or_empty(d, "fracture");
  if (fr.contains("update") && fr["update"] == "woodbury")
    errors.push_back({"/fracture/update", "brokenshire has no Woodbury update: use \"gmres\" (GMRES on the last LU, fracture.update_iterations) or \"refactorize\""});
  for (const char* k : {"update_rank", "update_new_rows"})
    if (fr.contains(k)) errors.push_back({std::string("/fracture/") + k, "applies to fracture.update \"woodbury\", which brokenshire does not have"});
  const bool has_s0 = d.contains("fracture") && d["fracture"].contains("s0");
  if (!d["material"].contains("G0") && !has_s0)
    errors.push_back({"/material/G0", "brokenshire needs the fracture energy G0 (or fracture.s0)"});
  if (spec.size.size() != 3) return errors;  // reported by the common checks
  if (spec.material.nu >= 0.5 - 1e-12) errors.push_back({"/material/nu", "must be below 1/2 in 3D"});
  const Params p = params_from_spec(spec);
  const double tol = 1e-9 * p.dx;
  const char* names[4] = {"A", "B", "C", "D"};
  for (std::size_t k = 0; k < 4; ++k)
    for (std::size_t a = 0; a < 3; ++a)
      if (p.corner[k][a] < -tol || p.corner[k][a] > p.size[a] + tol) {
        errors.push_back({std::string("/corners/") + names[k], "lies outside the prism"});
        break;
      }
  for (std::size_t a = 0; a < 3; ++a) {
    if (p.core_min[a] < -tol || p.core_max[a] > p.size[a] + tol || p.core_max[a] - p.core_min[a] < 2.0 * p.dx - tol)
      errors.push_back({"/mesh/core_min", "the core [core_min, core_max] must lie inside the prism and span at least 2 dx per axis"});
    if (p.size[a] < 2.0 * p.dx - tol) errors.push_back({"/grid/dx", "the prism must be at least 2 dx along every axis"});
  }
  if (p.growth < 1.0) errors.push_back({"/mesh/growth", "must be at least 1"});
  if (p.h_max < p.dx - tol) errors.push_back({"/mesh/h_max", "must be at least the core spacing dx"});
  if (p.notch_depth >= p.size[2] - p.delta) errors.push_back({"/notch/depth", "must be below the height minus one horizon"});
  if (p.notch_centre[0] < 0 || p.notch_centre[0] > p.size[0]) errors.push_back({"/notch/x", "lies outside the prism"});
  if (p.delta < p.dx * (1.0 - 1e-9)) errors.push_back({"/m", "the horizon must be at least the core spacing (m >= 1)"});
  if (!(p.s0 > 0.0)) errors.push_back({"/fracture/s0", "the critical stretch must be positive"});
  // The PD zone (seeded around the notch tip and grown by switching) needs two horizons of uniform
  // core around it where the core ends inside the body.
  const double margin = 2.0 * p.delta + p.seed_radius;
  const auto n = notch_normal(p);
  const double half_x = 0.5 * p.size[1] * std::fabs(n[1] / std::max(1e-12, std::fabs(n[0])));  // x half-extent of the tip line
  const double ext = std::fabs(n[0]) > 1e-12 ? std::min(half_x, 0.5 * p.size[0]) : 0.0;
  if (p.core_min[0] > tol && p.notch_centre[0] - ext - margin < p.core_min[0] - tol)
    errors.push_back({"/mesh/core_min", "the core must reach 2 horizons plus the seed radius beyond the notch tip (x >= " +
                                            format_number(p.notch_centre[0] - ext - margin) + ")"});
  if (p.core_max[0] < p.size[0] - tol && p.notch_centre[0] + ext + margin > p.core_max[0] + tol)
    errors.push_back({"/mesh/core_max", "the core must reach 2 horizons plus the seed radius beyond the notch tip (x <= " +
                                            format_number(p.notch_centre[0] + ext + margin) + ")"});
  if (p.steps < 1) errors.push_back({"/loading/steps", "must be at least 1"});
  return errors;
}

namespace {

// The reduced-system solver: UMFPACK (direct) or BiCGSTAB with a Jacobi or ILUT preconditioner,
// warm-started from the previous solution.
class ReducedSolver {
 public:
  ReducedSolver(const Params& p, Progress& progress) : P_(p), progress_(progress) {}
  // Solves Kff x = b; x holds the initial guess on entry (iterative) and the solution on exit.
  // `fraction`: the run's fraction done, for the progress lines of a long iterative solve.
  std::optional<std::vector<Error>> solve(const CsrMatrix& Kff, const std::vector<double>& b, std::vector<double>& x, double fraction) {
    if (P_.solver == SolverKind::direct) {
      if (P_.update_iterations > 0 && lu_.factorized()) {
        // The bond state or the typing changed a little: GMRES right-preconditioned by the last
        // factorization (issue 4's SparseLU::solve_nearby); refactorize when it does not converge.
        const auto t = Clock::now();
        int it = 0;
        auto y = lu_.solve_nearby(Kff, b, 1e-12, P_.update_iterations, it);
        update_iterations += it;
        solve_s += seconds_since(t);
        if (y) {
          x = std::move(*y);
          last_residual = lu_.stats().residual;
          last_iterations = it;
          ++updates;
          worst_residual = std::max(worst_residual, last_residual);
          ++solves;
          return std::nullopt;
        }
      }
      auto f = lu_.factorize(Kff);
      if (!f) return f.errors();
      factor_s += lu_.stats().factor_s + lu_.stats().analyse_s;
      auto y = lu_.solve(b);
      if (!y) return y.errors();
      solve_s += lu_.stats().solve_s;
      x = std::move(*y);
      last_residual = lu_.stats().residual;
      last_iterations = 0;
      ++factorizations;
    } else {
      const auto t = Clock::now();
      Eigen::Map<const Eigen::VectorXd> B(b.data(), static_cast<Eigen::Index>(b.size()));
      Eigen::VectorXd X0 = x.size() == b.size() ? Eigen::Map<const Eigen::VectorXd>(x.data(), static_cast<Eigen::Index>(x.size())).eval()
                                                : Eigen::VectorXd::Zero(static_cast<Eigen::Index>(b.size()));
      Eigen::VectorXd X;
      int it = 0;
      bool ok = false;
      if (P_.preconditioner == Preconditioner::jacobi) {
        Eigen::BiCGSTAB<CsrMatrix, Eigen::DiagonalPreconditioner<double>> s;
        s.compute(Kff);
        ok = iterate(s, B, X0, X, it, fraction);
      } else {
        Eigen::BiCGSTAB<CsrMatrix, Eigen::IncompleteLUT<double>> s;
        s.preconditioner().setDroptol(1e-4);
        s.preconditioner().setFillfactor(10);
        s.compute(Kff);
        ok = iterate(s, B, X0, X, it, fraction);
      }
      x.assign(X.data(), X.data() + X.size());
      last_residual = relative_residual(Kff, x, b);
      last_iterations = it;
      total_iterations += it;
      solve_s += seconds_since(t);
      if (!ok && !(last_residual <= 10.0 * P_.solver_tolerance))
        return std::vector<Error>{{"/solver", "BiCGSTAB did not converge: relative residual " + format_number(last_residual) + " after " +
                                                   std::to_string(it) + " iterations",
                                   ErrorKind::numerical}};
    }
    worst_residual = std::max(worst_residual, last_residual);
    ++solves;
    return std::nullopt;
  }
  double factor_s = 0, solve_s = 0, last_residual = 0, worst_residual = 0;
  int last_iterations = 0, factorizations = 0, solves = 0, updates = 0;
  long long total_iterations = 0, update_iterations = 0;

 private:
  const Params& P_;
  Progress& progress_;
  SparseLU lu_{SolverOptions{1e-15, 3, true}};

  // BiCGSTAB in rounds of kRound iterations, each restarted from the last iterate, so that a long
  // cold solve of the full model reports its residual and can be cancelled. A restart discards the
  // Krylov recurrence (rounds of 500 tripled the iterations of the coarse model's cold solve, 882
  // unrestarted), so the rounds are long: solves below kRound iterations are not restarted.
  static constexpr int kRound = 5000;
  template <class Solver>
  bool iterate(Solver& s, const Eigen::VectorXd& B, const Eigen::VectorXd& X0, Eigen::VectorXd& X, int& it, double fraction) {
    X = X0;
    it = 0;
    s.setTolerance(P_.solver_tolerance);
    while (it < P_.max_iterations) {
      s.setMaxIterations(std::min(kRound, P_.max_iterations - it));
      X = s.solveWithGuess(B, X);
      it += static_cast<int>(s.iterations());
      if (s.info() == Eigen::Success) return true;
      if (s.iterations() == 0 || progress_.cancel_requested()) return false;
      progress_.report(fraction, "BiCGSTAB: " + std::to_string(it) + " iterations, relative residual " + format_number(s.error()));
    }
    return false;
  }  // refine to rounding: e_r (91) of a pure-FEM model must be ~1e-13
};

// One typing's operator and its solution for the unit load (u_z(A) = -1): K (unconstrained, kept),
// the reduced system and the reactions K u on every dof.
struct UnitSolution {
  CsrMatrix K;
  ConstrainedSystem sys;
  std::vector<double> u, F, u_free;
  UnitSolution(const Params& p, Progress& progress) : solver(p, progress) {}
  ReducedSolver solver;
};

std::optional<std::vector<Error>> solve_unit(const lps3d::Model& model, const std::vector<DofConstraint>& bc, UnitSolution& out,
                                             double& assemble_s, double fraction) {
  auto t = Clock::now();
  out.K = lps3d::assemble(model);
  assemble_s += seconds_since(t);
  auto sys = reduce(out.K, bc);
  if (!sys) return sys.errors();
  out.sys = std::move(*sys);
  if (auto e = out.solver.solve(out.sys.Kff, reduced_rhs(out.sys, 1.0), out.u_free, fraction)) return e;
  out.u = expand(out.sys, out.u_free, 1.0, 3 * model.nodes());
  out.F = apply_operator(out.K, out.u);
  return std::nullopt;
}

struct Critical {
  double s1 = 0.0;
  std::vector<std::pair<std::size_t, std::size_t>> bonds;
};

// The largest positive unit-load stretch over the alive bonds of the nodes in `include`.
Critical most_stretched(const lps3d::Model& m, const std::vector<double>& u1, const std::vector<std::size_t>& include, double tolerance) {
  Critical c;
  const std::size_t S = m.S();
  for (std::size_t p : include)
    for (std::size_t s = 0; s < S; ++s)
      if (m.bond_alive(p, s)) c.s1 = std::max(c.s1, lps3d::bond_stretch(m, u1, p, s));
  if (c.s1 <= 0.0) return c;
  for (std::size_t p : include)
    for (std::size_t s = 0; s < S; ++s)
      if (m.bond_alive(p, s) && lps3d::bond_stretch(m, u1, p, s) >= (1.0 - tolerance) * c.s1) c.bonds.push_back({p, s});
  return c;
}

std::vector<std::size_t> nodes_of(const std::vector<NodeKind>& kind) {
  std::vector<std::size_t> out;
  for (std::size_t p = 0; p < kind.size(); ++p)
    if (kind[p] == NodeKind::pd) out.push_back(p);
  return out;
}

}  // namespace

Outcome<Result> run(const Spec& spec, Progress& progress) {
  const auto t0 = Clock::now();
  const Params P = params_from_spec(spec);
  const auto mesh = mesh3d::make_graded_box(P.size, P.core_min, P.core_max, P.dx, P.growth, P.h_max);
  auto cell_removed = [&](std::size_t c) {
    const auto q = mesh.cell_ijk(c);
    std::array<double, 3> centre{}, h{};
    for (std::size_t a = 0; a < 3; ++a) {
      centre[a] = 0.5 * (mesh.coord[a][q[a]] + mesh.coord[a][q[a] + 1]);
      h[a] = mesh.coord[a][q[a] + 1] - mesh.coord[a][q[a]];
    }
    return notch_removes_cell(P, centre, h);
  };
  auto bond_cut = [&](const std::array<double, 3>& a, const std::array<double, 3>& b) { return notch_cuts_bond(P, a, b); };
  progress.report(0.0, "building the mesh and the bonds");
  lps3d::Model model = lps3d::Model::make(mesh, spec.material.E, spec.material.nu, P.delta, 1.0, cell_removed, bond_cut);
  const std::size_t n = model.nodes(), S = model.S();
  const auto reach = static_cast<std::size_t>(std::ceil(P.delta / P.dx - 1e-9));

  // Where PD nodes may go: active core nodes two horizons inside the core (where it ends inside
  // the body), so that every family and every dilatation stays on the uniform grid.
  std::vector<std::uint8_t> allowed(n, 0);
  for (std::size_t p = 0; p < n; ++p) allowed[p] = model.node_active[p] != 0 && mesh.in_core(p, 2 * reach) ? 1 : 0;

  // Supports: the active node nearest to each corner. A: u_z = -lambda; B: u_z = 0; C: pinned;
  // D: u_z = 0 and the horizontal component across CD (no in-plane rigid motion is left).
  std::array<std::size_t, 4> cn{};
  for (std::size_t k = 0; k < 4; ++k) {
    double best = 1e300;
    for (std::size_t p = 0; p < n; ++p) {
      if (model.node_active[p] == 0) continue;
      const double d2 = dist2(mesh.x(p), P.corner[k]);
      if (d2 < best) { best = d2; cn[k] = p; }
    }
  }
  for (std::size_t a = 0; a < 4; ++a)
    for (std::size_t b = a + 1; b < 4; ++b)
      if (cn[a] == cn[b]) return Error{"/corners", "the corners A, B, C and D must be different nodes"};
  const auto xC = mesh.x(cn[2]), xD = mesh.x(cn[3]);
  const std::size_t d_comp = std::fabs(xD[1] - xC[1]) >= std::fabs(xD[0] - xC[0]) ? 0 : 1;
  std::vector<DofConstraint> bc = {{3 * cn[0] + 2, -1.0}, {3 * cn[1] + 2, 0.0}, {3 * cn[2], 0.0}, {3 * cn[2] + 1, 0.0},
                                   {3 * cn[2] + 2, 0.0},  {3 * cn[3] + 2, 0.0}, {3 * cn[3] + d_comp, 0.0}};
  for (std::size_t p = 0; p < n; ++p)
    if (model.node_active[p] == 0)
      for (std::size_t c = 0; c < 3; ++c) bc.push_back({3 * p + c, 0.0});
  std::sort(bc.begin(), bc.end(), [](const DofConstraint& a, const DofConstraint& b) { return a.dof < b.dof; });

  // Seed zone around the notch tip line.
  std::vector<std::size_t> seed_zone;
  for (std::size_t p = 0; p < n; ++p)
    if (allowed[p] != 0 && distance_to_notch_tip(P, mesh.x(p)) <= P.seed_radius + 1e-9 * P.dx) seed_zone.push_back(p);

  Result r;
  double assemble_s = 0, check_s = 0, post_s = 0;
  UnitSolution s1(P, progress), s2(P, progress);
  std::vector<std::uint8_t> has_broken(n, 0);
  std::vector<NodeKind> kind2 = model.kind;
  bool seeded = false, changed = true, changed_since_s2 = true, stopped = false;
  int events = 0, growth_start = -1, seed_step = -1;
  long long broken_pairs = 0;
  std::size_t blocked_total = 0;
  double crack_front = 0.0, first_break = -1.0;  // distances of broken-bond midpoints from the notch tip line
  Critical crit, seed_crit;
  std::size_t next_snapshot = 0;
  const auto t_loop = Clock::now();

  for (int step = 1; step <= P.steps && !stopped; ++step) {
    if (progress.cancel_requested()) return Error{"", "cancelled", ErrorKind::cancelled};
    const double lam = P.final_displacement * step / P.steps;
    int breaks_step = 0, solves_step = 0;
    while (true) {
      if (changed) {
        // A solve of the full model takes minutes: say which one runs.
        progress.report(static_cast<double>(step - 1) / P.steps, "step " + std::to_string(step) + "/" + std::to_string(P.steps) +
                                                                      ": solving (" + (P.solver == SolverKind::direct ? std::string("UMFPACK") : std::string("BiCGSTAB")) + ", " +
                                                                      std::to_string(3 * n) + " dofs, " + std::to_string(nodes_of(model.kind).size()) +
                                                                      " PD nodes)");
        if (auto e = solve_unit(model, bc, s1, assemble_s, static_cast<double>(step - 1) / P.steps)) return *e;
        ++solves_step;
        const auto tc = Clock::now();
        crit = seeded ? most_stretched(model, s1.u, nodes_of(model.kind), P.break_tolerance) : Critical{};
        if (!seeded) seed_crit = most_stretched(model, s1.u, seed_zone, 0.0);
        check_s += seconds_since(tc);
        changed = false;
      }
      if (!seeded && lam * seed_crit.s1 >= P.seed_fraction * P.s0) {
        for (std::size_t p : seed_zone) model.kind[p] = NodeKind::pd;
        seeded = true;
        seed_step = step;
        changed = changed_since_s2 = true;
        continue;
      }
      if (seeded && lam * crit.s1 > P.s0) {
        if (events >= P.max_events) {
          r.warnings.push_back("fracture.max_events (" + std::to_string(P.max_events) + ") reached at step " + std::to_string(step) +
                               ": the run stops here");
          stopped = true;
          break;
        }
        ++events;
        for (auto [p, s] : crit.bonds) {
          if (!model.bond_alive(p, s) || lam * lps3d::bond_stretch(model, s1.u, p, s) <= P.s0) continue;
          const auto q = static_cast<std::size_t>(model.neighbour(p, s));
          model.cut(p, s);
          has_broken[p] = has_broken[q] = 1;
          ++broken_pairs;
          ++breaks_step;
          const auto xp = mesh.x(p), xq = mesh.x(q);
          const double d = distance_to_notch_tip(P, {0.5 * (xp[0] + xq[0]), 0.5 * (xp[1] + xq[1]), 0.5 * (xp[2] + xq[2])});
          crack_front = std::max(crack_front, d);
          if (first_break < 0.0) first_break = d;
        }
        std::size_t blocked = 0;
        model.kind = switch_nodes(model, model.kind, has_broken, allowed, P.delta, blocked);
        blocked_total = std::max(blocked_total, blocked);
        if (growth_start < 0) growth_start = step;
        progress.report(static_cast<double>(step - 1) / P.steps, "step " + std::to_string(step) + "/" + std::to_string(P.steps) +
                                                                      ", break event " + std::to_string(events) + ": broken " +
                                                                      std::to_string(broken_pairs));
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
      if (seeded)
        for (std::size_t p : seed_zone) seedk[p] = NodeKind::pd;
      std::size_t blocked = 0;
      kind2 = switch_nodes(model, seedk, has_broken, allowed, 2.0 * P.delta, blocked);
      for (std::size_t p = 0; p < n; ++p)
        if (model.kind[p] == NodeKind::pd) kind2[p] = NodeKind::pd;
      lps3d::Model m2 = model;
      m2.kind = kind2;
      s2.u_free = s1.u_free;  // warm start (iterative)
      progress.report(static_cast<double>(step - 1) / P.steps, "step " + std::to_string(step) + "/" + std::to_string(P.steps) +
                                                                    ": solving the scheme 2 typing (" + (P.solver == SolverKind::direct ? std::string("UMFPACK") : std::string("BiCGSTAB")) + ")");
      if (auto e = solve_unit(m2, bc, s2, assemble_s, static_cast<double>(step - 1) / P.steps)) return *e;
      changed_since_s2 = false;
    }
    post_s += seconds_since(tp);
    auto Fz = [&](const UnitSolution& s, std::size_t k) { return lam * s.F[3 * cn[k] + 2]; };
    const double FA = Fz(s1, 0), FB = Fz(s1, 1), FC = Fz(s1, 2), FD = Fz(s1, 3);
    json er = {{"scheme1", out_of_balance_91(FA, FB, FC, FD)}};
    json h = {{"step", step},        {"load", lam},           {"u_A", -lam},           {"F_A", FA},
              {"F_B", FB},           {"F_C", FC},             {"F_D", FD},             {"broken_bonds", broken_pairs},
              {"breaks", breaks_step}, {"solves", solves_step}, {"residual", s1.solver.last_residual},
              {"crack_front", crack_front}};
    if (P.solver == SolverKind::bicgstab) h["iterations"] = s1.solver.last_iterations;
    const auto pd1 = nodes_of(model.kind);
    h["pd_nodes"] = pd1.size();
    if (P.scheme2) {
      er["scheme2"] = out_of_balance_91(Fz(s2, 0), Fz(s2, 1), Fz(s2, 2), Fz(s2, 3));
      h["pd_nodes_scheme2"] = nodes_of(kind2).size();
      h["F_A_scheme2"] = Fz(s2, 0);
    }
    h["e_r"] = er;
    r.history.push_back(h);
    if ((next_snapshot < P.snapshot_steps.size() && P.snapshot_steps[next_snapshot] <= step) || stopped) {
      while (next_snapshot < P.snapshot_steps.size() && P.snapshot_steps[next_snapshot] <= step) ++next_snapshot;
      const auto ts = Clock::now();
      FieldSnapshot snap;
      snap.step = step;
      snap.load = lam;
      snap.displacement.resize(3 * n);
      for (std::size_t k = 0; k < 3 * n; ++k) snap.displacement[k] = lam * s1.u[k];
      snap.damage = model.damage();
      snap.d2 = pddo::d2_indicator_3d(model, snap.displacement);  // D^2(u), (90) in 3D, alive bonds (0 outside the core)
      snap.node_kind.resize(n);
      for (std::size_t p = 0; p < n; ++p) snap.node_kind[p] = static_cast<int>(model.kind[p]);
      r.snapshots.push_back(std::move(snap));
      post_s += seconds_since(ts);
    }
    progress.report(static_cast<double>(step) / P.steps, "step " + std::to_string(step) + "/" + std::to_string(P.steps) + ": broken " +
                                                             std::to_string(broken_pairs) + ", PD nodes " + std::to_string(pd1.size()));
  }
  const double loop_s = seconds_since(t_loop);

  const double lam_end = r.history.empty() ? 0.0 : r.history.back()["load"].get<double>();
  r.scene = spec.scene;
  r.nodes = n;
  r.horizon = P.delta;
  r.m = P.delta / P.dx;
  r.dx = P.dx;
  r.reactions.resize(3 * n);
  for (std::size_t k = 0; k < 3 * n; ++k) r.reactions[k] = lam_end * s1.F[k];
  summarise_reactions(r, 3);
  r.coordinates.resize(3 * n);
  r.node_kind.resize(n);
  for (std::size_t p = 0; p < n; ++p) {
    const auto x = mesh.x(p);
    for (std::size_t a = 0; a < 3; ++a) r.coordinates[3 * p + a] = x[a];
    r.node_kind[p] = static_cast<int>(model.kind[p]);
  }
  r.pd_nodes = nodes_of(model.kind).size();
  for (std::size_t c = 0; c < mesh.cells(); ++c) {
    if (model.cell_active[c] == 0) continue;
    const auto q = mesh.cell_ijk(c);
    for (const auto& o : hex8_corners)
      r.cells.push_back(static_cast<long long>(mesh.index(q[0] + static_cast<std::size_t>(o[0]), q[1] + static_cast<std::size_t>(o[1]),
                                                          q[2] + static_cast<std::size_t>(o[2]))));
  }
  if (blocked_total > 0)
    r.warnings.push_back("switching refused " + std::to_string(blocked_total) +
                         " nodes outside the PD-capable core (two horizons inside mesh.core_min/core_max): enlarge the core");
  std::size_t active_cells = 0;
  for (auto a : model.cell_active) active_cells += a;
  r.extra["growth_start_step"] = growth_start < 0 ? json(nullptr) : json(growth_start);
  r.extra["seed_step"] = seed_step < 0 ? json(nullptr) : json(seed_step);
  r.extra["critical_stretch"] = P.s0;
  r.extra["critical_stretch_bond_based"] = lps3d::critical_stretch_bond_based(P.G0, spec.material.E, spec.material.nu, P.delta);
  r.extra["broken_bonds"] = broken_pairs;
  r.extra["first_break_tip_distance"] = first_break < 0.0 ? json(nullptr) : json(first_break);
  r.extra["break_events"] = events;
  r.extra["family_size"] = S;
  r.extra["seed_nodes"] = seed_zone.size();
  r.extra["mesh"] = {{"nodes", n},
                     {"cells", active_cells},
                     {"nodes_per_axis", {mesh.n(0), mesh.n(1), mesh.n(2)}},
                     {"core_nodes_per_axis", {model.nc[0], model.nc[1], model.nc[2]}},
                     {"dx", P.dx},
                     {"volume_scheme", "full volumes dx^3 for every family node with |xi| <= delta (no partial-volume correction) [44]"}};
  r.extra["support_nodes"] = {{"A", mesh.x(cn[0])}, {"B", mesh.x(cn[1])}, {"C", mesh.x(cn[2])}, {"D", mesh.x(cn[3])}};
  r.extra["scene_parameters"] = {
      {"size", P.size},
      {"notch", {{"x", P.notch_centre[0]}, {"y", P.notch_centre[1]}, {"angle_deg", P.notch_angle_deg}, {"depth", P.notch_depth}, {"width", P.notch_width}}},
      {"corners", {{"A", P.corner[0]}, {"B", P.corner[1]}, {"C", P.corner[2]}, {"D", P.corner[3]}}},
      {"mesh", {{"core_min", P.core_min}, {"core_max", P.core_max}, {"growth", P.growth}, {"h_max", P.h_max}}},
      {"loading", {{"final_displacement", P.final_displacement}, {"steps", P.steps}}},
      {"fracture", {{"s0", P.s0}, {"break_tolerance", P.break_tolerance}, {"max_events", P.max_events}, {"seed_radius", P.seed_radius},
                    {"seed_fraction", P.seed_fraction}, {"scheme2", P.scheme2}}},
      {"snapshot_steps", P.snapshot_steps}};
  const bool direct = P.solver == SolverKind::direct;
  r.extra["solver"] = {
      {"name", direct ? "UMFPACK (umfpack_dl, METIS ordering), IRSTEP 0, explicit residual check"
                      : std::string("BiCGSTAB + ") + (P.preconditioner == Preconditioner::jacobi ? "Jacobi" : "ILUT") + ", warm-started"},
      {"blas", direct ? blas_in_use() : std::string("(not used)")},
      {"solves", s1.solver.solves + s2.solver.solves},
      {"iterations", s1.solver.total_iterations + s2.solver.total_iterations},
      {"factorizations", s1.solver.factorizations + s2.solver.factorizations},
      {"lu_updates", s1.solver.updates + s2.solver.updates},
      {"lu_update_iterations", s1.solver.update_iterations + s2.solver.update_iterations},
      {"worst_residual", std::max(s1.solver.worst_residual, s2.solver.worst_residual)},
      {"dofs", 3 * n},
      {"free_dofs", s1.sys.free_dofs.size()},
      {"nnz_last", s1.K.nonZeros()}};
  r.timings.assemble_s = assemble_s;
  r.timings.more["factor_s"] = s1.solver.factor_s + s2.solver.factor_s;
  r.timings.more["solve_s"] = s1.solver.solve_s + s2.solver.solve_s;
  r.timings.more["stretch_check_s"] = check_s;
  r.timings.more["postprocess_s"] = post_s;
  r.timings.more["steps_s"] = loop_s;
  r.timings.total_s = seconds_since(t0);
  progress.report(1.0, "done");
  return r;
}

}  // namespace ccmpd::brokenshire
