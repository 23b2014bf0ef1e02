#include "scenes/bar1d.hpp"

#include <chrono>
#include <cmath>

#include "core/elapsed.hpp"
#include "laws/bond_law.hpp"
#include "laws/coupling.hpp"
#include "core/expression.hpp"
#include "laws/fem_element.hpp"
#include "laws/micromodulus.hpp"
#include "core/stability.hpp"

namespace ccmpd::bar1d {

namespace {


// Calls sink(col, value) for every entry of row i of the coupled stiffness, columns ascending.
// Row-oriented so that matrix-free products and CSR assembly share one loop and rows never conflict.
template <class Sink>
void visit_row(const Model& model, std::size_t i, Sink&& sink) {
  const std::size_t n = model.nodes();
  if (fem_term_enters_row(model.kind[i])) {
    // Two-node bar elements (i-1, i) and (i, i+1); each acts only on its FEM end nodes.
    const auto k = bar_element_stiffness(model.E, model.A, model.grid.dx);
    double diagonal = 0.0;
    if (i > 0) { sink(i - 1, k[2]); diagonal += k[3]; }
    if (i + 1 < n) diagonal += k[0];
    sink(i, diagonal);
    if (i + 1 < n) sink(i + 1, k[1]);
  } else if (pd_term_enters_row(model.kind[i])) {
    // Bond-based PD row: F_i = sum_j c(|xi|) (u_i - u_j) dx_j^(i) dx A^2, family FEM or PD; every
    // node shares the stencil bond_weight, clipped at the bar ends.
    double diagonal = 0.0;
    for (std::size_t s = std::min(model.reach, i); s >= 1; --s) {
      sink(i - s, -model.bond_weight[s]);
      diagonal += model.bond_weight[s];
    }
    for (std::size_t s = 1; s <= model.reach && i + s < n; ++s) diagonal += model.bond_weight[s];
    sink(i, diagonal);
    for (std::size_t s = 1; s <= model.reach && i + s < n; ++s) sink(i + s, -model.bond_weight[s]);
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
  m.c = micromodulus_1d(spec.material.E_pd.value_or(m.E), m.delta, m.alpha);
  while (partial_length(static_cast<double>(m.reach + 1) * m.grid.dx, m.grid.dx, m.delta) > 1e-12 * m.grid.dx) ++m.reach;
  m.bond_weight.assign(m.reach + 1, 0.0);
  for (std::size_t s = 1; s <= m.reach; ++s) {
    const double r = static_cast<double>(s) * m.grid.dx;
    m.bond_weight[s] = micromodulus_at(m.c, m.alpha, r) * partial_length(r, m.grid.dx, m.delta) * m.grid.dx * m.A * m.A;
  }
  return m;
}

double abs_product_sum(const Model& model, const std::vector<double>& u) {
  double acc = 0.0;
  for (std::size_t i = 0; i < model.nodes(); ++i)
    visit_row(model, i, [&](std::size_t j, double v) { acc += std::fabs(v * u[j]); });
  return acc;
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
  // CSR written row by row into the matrix's own arrays (no triplets): one pass counts, one fills.
  // The visitor gives each row's columns in ascending order.
  const std::size_t n = model.nodes();
  const auto N = static_cast<Eigen::Index>(n);
  Eigen::SparseMatrix<double, Eigen::RowMajor> K(N, N);
  auto* outer = K.outerIndexPtr();
  outer[0] = 0;
  for (std::size_t i = 0; i < n; ++i) {
    int count = 0;
    visit_row(model, i, [&](std::size_t, double) { ++count; });
    outer[i + 1] = outer[i] + count;
  }
  K.resizeNonZeros(outer[n]);
  auto* inner = K.innerIndexPtr();
  auto* values = K.valuePtr();
  for (std::size_t i = 0; i < n; ++i) {
    auto pos = static_cast<std::size_t>(outer[i]);
    visit_row(model, i, [&](std::size_t j, double v) {
      inner[pos] = static_cast<int>(j);
      values[pos++] = v;
    });
  }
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
  if (lo < -tol || lo > L + tol) errors.push_back({"/pd_region/min/0", "lies outside the grid [0, " + format_number(L) + "]"});
  if (hi < -tol || hi > L + tol) errors.push_back({"/pd_region/max/0", "lies outside the grid [0, " + format_number(L) + "]"});
  if (!errors.empty()) return errors;
  if (hi - lo < delta - tol)
    errors.push_back({"/pd_region", "the PD region must be at least one horizon long (section 3.1: x_IR - x_IL >= delta)"});
  // pd_region.allow_boundary (docs/stability.md) lifts the two rules below: the PD region may then
  // reach the bar ends, where its families are cut short (PD surface effect, no CCM beyond).
  if (lo - delta < -tol && !spec.pd_allow_boundary)
    errors.push_back({"/pd_region/min/0", "needs at least one horizon of CCM to its left (section 3.1: x_IL - delta >= 0)"});
  if (hi + delta > L + tol && !spec.pd_allow_boundary)
    errors.push_back({"/pd_region/max/0", "needs at least one horizon of CCM to its right (section 3.1: x_IR + delta <= L)"});
  // Some node i dx lies in [lo, hi] (checked arithmetically: the grid may be too large to build).
  if (errors.empty() && std::ceil((lo - tol) / spec.dx) > std::floor((hi + tol) / spec.dx))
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
  for (std::size_t i = 0; i < model.nodes(); ++i) {
    u[i] = field->value(0, model.x(i));
    if (!std::isfinite(u[i]))
      return Error{"/displacement/u/0", "the field is not finite at x = " + format_number(model.x(i))};
  }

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
  if (spec.material.E_pd) r.extra["E_pd"] = *spec.material.E_pd;
  if (model.kind.front() == NodeKind::pd || model.kind.back() == NodeKind::pd)
    r.warnings.push_back("pd_region.allow_boundary: the PD region reaches a bar end, where its families are cut short "
                         "(PD surface effect); the out-of-balance there is not the coupling's alone");
  r.extra["numerics"] = no_solve_numerics(abs_product_sum(model, u), r.sum_abs_F[0], 2 * model.reach + 1);
  r.timings.assemble_s = apply_s;
  r.timings.more["apply_s"] = apply_s;
  r.extra["operator"] = "matrix-free";
  r.timings.total_s = seconds_since(t0);
  progress.report(1.0, "done");
  return r;
}

}  // namespace ccmpd::bar1d
