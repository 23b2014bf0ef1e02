#include "bar1d.hpp"

#include <chrono>
#include <cmath>

#include "bond_law.hpp"
#include "coupling.hpp"
#include "expression.hpp"
#include "fem_element.hpp"
#include "micromodulus.hpp"

namespace ccmpd::bar1d {

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Calls sink(col, value) for every entry of row i of the coupled stiffness. Row-oriented so that
// matrix-free products and CSR assembly share one loop and rows never conflict.
template <class Sink>
void visit_row(const Model& model, std::size_t i, Sink&& sink) {
  const std::size_t n = model.nodes();
  const double dx = model.grid.dx;
  if (fem_term_enters_row(model.kind[i])) {
    // Two-node bar elements (i-1, i) and (i, i+1); each acts only on its FEM end nodes.
    const auto k = bar_element_stiffness(model.E, model.A, dx);
    if (i > 0) { sink(i, k[3]); sink(i - 1, k[2]); }
    if (i + 1 < n) { sink(i, k[0]); sink(i + 1, k[1]); }
  }
  if (pd_term_enters_row(model.kind[i])) {
    // Bond-based PD row: F_i = sum_j c(|xi|) (u_i - u_j) dx_j^(i) dx A^2, family FEM or PD.
    const double Vi = dx * model.A;
    double diagonal = 0.0;
    for (std::size_t s = 1; s <= model.reach; ++s) {
      const double r = static_cast<double>(s) * dx;
      const double w = micromodulus_at(model.c, model.alpha, r) * partial_length(r, dx, model.delta) * model.A * Vi;
      if (i >= s) { sink(i - s, -w); diagonal += w; }
      if (i + s < n) { sink(i + s, -w); diagonal += w; }
    }
    sink(i, diagonal);
  }
}

}  // namespace

Model Model::from_spec(const Spec& spec) {
  Model m;
  m.grid = UniformGrid::make(1, spec.size, spec.dx);
  m.kind = classify_box(m.grid, spec.pd_min, spec.pd_max);
  m.E = spec.material.E;
  m.delta = spec.horizon;
  m.alpha = spec.pd_model.alpha;
  m.c = micromodulus_1d(m.E, m.delta, m.alpha);
  while (partial_length(static_cast<double>(m.reach + 1) * m.grid.dx, m.grid.dx, m.delta) > 1e-12 * m.grid.dx) ++m.reach;
  return m;
}

std::vector<double> apply_stiffness(const Model& model, const std::vector<double>& u) {
  std::vector<double> F(model.nodes(), 0.0);
  for (std::size_t i = 0; i < model.nodes(); ++i) {
    double acc = 0.0;
    visit_row(model, i, [&](std::size_t j, double v) { acc += v * u[j]; });
    F[i] = acc;
  }
  return F;
}

Eigen::SparseMatrix<double, Eigen::RowMajor> assemble_stiffness(const Model& model) {
  const auto n = static_cast<Eigen::Index>(model.nodes());
  Eigen::SparseMatrix<double, Eigen::RowMajor> K(n, n);
  K.reserve(Eigen::VectorXi::Constant(n, static_cast<int>(2 * model.reach + 3)));
  std::vector<std::pair<std::size_t, double>> row;
  for (std::size_t i = 0; i < model.nodes(); ++i) {
    row.clear();
    visit_row(model, i, [&](std::size_t j, double v) { row.emplace_back(j, v); });
    std::sort(row.begin(), row.end());
    for (std::size_t k = 0; k < row.size();) {
      double v = 0.0;
      const std::size_t j = row[k].first;
      for (; k < row.size() && row[k].first == j; ++k) v += row[k].second;
      K.insert(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = v;
    }
  }
  K.makeCompressed();
  return K;
}

double tau_num(const Model& model, const std::vector<double>& u, double x0, int n) {
  // (B.15): sum over PD nodes i on the PD side within delta of x0 and FEM nodes j across x0 with
  // |x_j - x_i| inside the horizon: c(|xi|) (u_j - u_i) dx_j^(i) dx.
  const double dx = model.grid.dx;
  double tau = 0.0;
  for (std::size_t i = 0; i < model.nodes(); ++i) {
    if (model.kind[i] != NodeKind::pd) continue;
    const double si = (model.x(i) - x0) * n;  // < 0 on the PD side
    if (si >= 0 || -si > model.delta) continue;
    for (std::size_t s = 1; s <= model.reach; ++s) {
      const std::size_t j = n > 0 ? i + s : (i >= s ? i - s : model.nodes());
      if (j >= model.nodes() || model.kind[j] != NodeKind::fem) continue;
      if ((model.x(j) - x0) * n <= 0) continue;
      const double r = static_cast<double>(s) * dx;
      tau += micromodulus_at(model.c, model.alpha, r) * (u[j] - u[i]) * partial_length(r, dx, model.delta) * dx * model.A * model.A;
    }
  }
  return tau;
}

double t_num(const Model& model, const std::vector<double>& u, double x0, int n) {
  const double dx = model.grid.dx;
  const auto left = static_cast<std::size_t>(std::floor(x0 / dx + 1e-9));
  const std::size_t right = left + 1;
  return -n * model.E * model.A * (u[right] - u[left]) / dx;
}

std::vector<Error> check(const Spec& spec) {
  std::vector<Error> errors;
  const double L = spec.size[0], lo = spec.pd_min[0], hi = spec.pd_max[0], delta = spec.horizon;
  const double tol = 1e-9 * spec.dx;
  if (lo > hi) errors.push_back({"/pd_region/max", "must not be below pd_region.min"});
  if (lo < -tol || lo > L + tol) errors.push_back({"/pd_region/min/0", "lies outside the grid [0, " + std::to_string(L) + "]"});
  if (hi < -tol || hi > L + tol) errors.push_back({"/pd_region/max/0", "lies outside the grid [0, " + std::to_string(L) + "]"});
  if (!errors.empty()) return errors;
  if (hi - lo < delta - tol)
    errors.push_back({"/pd_region", "the PD region must be at least one horizon long (section 3.1: x_IR - x_IL >= delta)"});
  if (lo - delta < -tol)
    errors.push_back({"/pd_region/min/0", "needs at least one horizon of CCM to its left (section 3.1: x_IL - delta >= 0)"});
  if (hi + delta > L + tol)
    errors.push_back({"/pd_region/max/0", "needs at least one horizon of CCM to its right (section 3.1: x_IR + delta <= L)"});
  const auto grid = UniformGrid::make(1, spec.size, spec.dx);
  const auto kinds = classify_box(grid, spec.pd_min, spec.pd_max);
  if (errors.empty() && std::none_of(kinds.begin(), kinds.end(), [](NodeKind k) { return k == NodeKind::pd; }))
    errors.push_back({"/pd_region", "contains no grid node"});
  return errors;
}

Outcome<Result> run(const Spec& spec, Progress& progress) {
  const auto t0 = Clock::now();
  const Model model = Model::from_spec(spec);
  auto field = ExpressionField::compile(spec.displacement.u, spec.displacement.params);
  if (!field) return field.errors();

  progress.report(0.1, "imposing the displacement field");
  std::vector<double> u(model.nodes());
  for (std::size_t i = 0; i < model.nodes(); ++i) u[i] = field->value(0, model.x(i));

  // An imposed-displacement scene needs only K u: no factorization, no solve.
  progress.report(0.3, "reactions F = K u");
  const auto ta = Clock::now();
  const std::vector<double> F = apply_stiffness(model, u);
  const double apply_s = seconds_since(ta);

  Result r;
  r.scene = spec.scene;
  r.nodes = model.nodes();
  r.horizon = model.delta;
  r.m = spec.m;
  r.dx = model.grid.dx;
  r.pd_nodes = static_cast<std::size_t>(std::count(model.kind.begin(), model.kind.end(), NodeKind::pd));
  r.reactions = F;
  r.coordinates.resize(model.nodes());
  r.node_kind.resize(model.nodes());
  for (std::size_t i = 0; i < model.nodes(); ++i) {
    r.coordinates[i] = model.x(i);
    r.node_kind[i] = static_cast<int>(model.kind[i]);
  }
  summarise_reactions(r, 1);

  // Interfaces: midway between neighbouring nodes of different kinds.
  progress.report(0.8, "interface tractions");
  const double K3 = traction_discrepancy_1d(model.E, model.alpha) * model.delta * model.delta;
  const double h = std::fmax(model.grid.dx / 4.0, 1e-4 * spec.size[0]);
  double F_total = 0.0;
  for (std::size_t i = 0; i + 1 < model.nodes(); ++i) {
    if (model.kind[i] == model.kind[i + 1]) continue;
    InterfaceReport itf;
    itf.position = 0.5 * (model.x(i) + model.x(i + 1));
    const int n = model.kind[i] == NodeKind::pd ? +1 : -1;
    itf.normal = {static_cast<double>(n)};
    itf.tau_num = tau_num(model, u, itf.position, n);
    itf.t_num = t_num(model, u, itf.position, n);
    // (38): F = K delta^2 (u'''(x_IL) - u'''(x_IR)); the interface with normal n adds -n K delta^2 u'''(x0).
    const double u3 = field->derivative(0, 0, 3, {itf.position, 0.0, 0.0}, h);
    itf.F_analytical = -n * K3 * u3;
    itf.extra["u3"] = u3;
    F_total += *itf.F_analytical;
    r.interfaces.push_back(itf);
  }
  r.F_analytical = std::vector<double>{F_total};
  r.extra["micromodulus_c"] = model.c;
  r.timings.assemble_s = apply_s;
  r.timings.more["apply_s"] = apply_s;
  r.extra["operator"] = "matrix-free";
  r.timings.total_s = seconds_since(t0);
  progress.report(1.0, "done");
  return r;
}

}  // namespace ccmpd::bar1d
