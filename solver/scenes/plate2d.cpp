#include "scenes/plate2d.hpp"

#include "core/elapsed.hpp"
#include "core/stability.hpp"

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>

#ifdef _OPENMP
#include <omp.h>
#endif
#ifdef __linux__
#include <sys/mman.h>
#endif

#include "laws/bond_law.hpp"
#include "core/expression.hpp"
#include "laws/micromodulus.hpp"
#include "models/state_based.hpp"
#include "scenes/plate2d_interfaces.hpp"

namespace ccmpd::plate2d {

Model model_from_spec(const Spec& spec, double gamma) {
  return Model::make(UniformGrid::make(2, spec.size, spec.dx), classify_box(UniformGrid::make(2, spec.size, spec.dx), spec.pd_min, spec.pd_max),
                     spec.material.E, spec.material.nu, spec.material.thickness, spec.horizon, spec.pd_model.alpha, gamma,
                     spec.material.E_pd.value_or(spec.material.E));
}

std::vector<Error> check(const Spec& spec) {
  std::vector<Error> errors;
  const double delta = spec.horizon, tol = 1e-9 * spec.dx;
  const auto grid = UniformGrid::make(2, spec.size, spec.dx);
  auto num = [](double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.12g", v);
    return std::string(b);
  };
  const char* before_side[2] = {"to its left (x)", "below it (y)"};
  const char* after_side[2] = {"to its right (x)", "above it (y)"};
  for (std::size_t k = 0; k < 2; ++k) {
    const std::string ks = std::to_string(k);
    const double lo = spec.pd_min[k], hi = spec.pd_max[k];
    // The last node may fall short of L (contract): the family must fit inside the nodes.
    const double L = grid.coord(grid.n[k] - 1);
    const std::size_t before = errors.size();
    if (lo > hi) errors.push_back({"/pd_region/max/" + ks, "must not be below pd_region.min/" + ks});
    if (lo < -tol || lo > L + tol) errors.push_back({"/pd_region/min/" + ks, "lies outside the grid nodes [0, " + num(L) + "]"});
    if (hi < -tol || hi > L + tol) errors.push_back({"/pd_region/max/" + ks, "lies outside the grid nodes [0, " + num(L) + "]"});
    if (errors.size() != before) continue;
    if (hi - lo < delta - tol)
      errors.push_back({"/pd_region/max/" + ks, "the PD region must be at least one horizon (" + num(delta) + ") long along axis " + ks});
    if (lo - delta < -tol)
      errors.push_back({"/pd_region/min/" + ks, std::string("needs at least one horizon (") + num(delta) + ") of CCM " + before_side[k]});
    if (hi + delta > L + tol)
      errors.push_back({"/pd_region/max/" + ks, std::string("needs at least one horizon (") + num(delta) + ") of CCM " + after_side[k] +
                                                    "; the last node is at " + num(L)});
  }
  if (!errors.empty()) return errors;
  // Some node lies in the box on each axis (checked arithmetically, without building the grid: a
  // hostile or absurd grid must reach the resource guard, not allocate here).
  for (std::size_t k = 0; k < 2; ++k)
    if (std::ceil((spec.pd_min[k] - tol) / spec.dx) > std::floor((spec.pd_max[k] + tol) / spec.dx)) {
      errors.push_back({"/pd_region", "contains no grid node"});
      break;
    }
  return errors;
}

double memory_bytes(const Spec& spec) {
  const auto grid = UniformGrid::make(2, spec.size, spec.dx);
  const auto n = static_cast<double>(grid.nodes());
  double per_node = 4 * 2 * 8.0 + 3 * 4.0;  // u, F, coordinates, map; three kind arrays
  if (spec.pd_model.type == PdModelType::state_based) {
    const double S = static_cast<double>(family_stencil(spec.horizon, spec.dx).size());
    per_node += S + 3 * 8.0;  // alive bonds, m, theta, one more 2-vector of scratch
  }
  return n * per_node * 1.25;  // allocator slack
}
Outcome<Result> run(const Spec& spec, Progress& progress) {
  const auto t0 = Clock::now();
  Result r;
  const auto tg = Clock::now();
  const bool state_based = spec.pd_model.type == PdModelType::state_based;
  // gamma (B.39) belongs to the bond-based model; the state-based model has none (contract).
  const double gamma = state_based ? 1.0
                       : spec.pd_model.gamma ? *spec.pd_model.gamma
                                             : gamma_auto(spec.horizon, spec.dx, spec.pd_model.alpha);
  const double gamma_s = seconds_since(tg);
  const auto tm = Clock::now();
  const Model model = model_from_spec(spec, gamma);
  std::optional<lps::Model> lps_model;  // state-based: LPS rows (solver/state_based.hpp), omega = 1
  if (state_based) {
    lps_model = lps::Model::make(model.grid, model.E, model.nu, model.thickness, model.delta, 1.0);
    lps_model->kind = model.kind;
  }
  const double model_s = seconds_since(tm);
  auto field = ExpressionField::compile(spec.displacement.u, spec.displacement.params);
  if (!field) return field.errors();
  if (!state_based && std::fabs(model.nu - 1.0 / 3.0) > 1e-12) {
    char nu[32];
    std::snprintf(nu, sizeof nu, "%.17g", model.nu);
    r.warnings.push_back(std::string("bond-based PD in 2D has nu = 1/3 (A.20, A.28) but material.nu = ") + nu +
                         ": the PD and FEM models are inconsistent (tractions across a straight interface no longer "
                         "balance for linear fields, and solved linear patch tests fail)");
  }

  progress.report(0.05, "imposing the displacement field");
  const auto tu = Clock::now();
  const std::size_t n = model.nodes();
  std::vector<double> u(2 * n);
  int threads = 1;
#ifdef _OPENMP
  threads = omp_get_max_threads();
#endif
  std::vector<ExpressionField> copies;  // muparser is not thread-safe: one copy per thread
  for (int t = 0; t < threads; ++t) copies.push_back(field->clone());
#pragma omp parallel for schedule(static)
  for (long long p = 0; p < static_cast<long long>(n); ++p) {
    int t = 0;
#ifdef _OPENMP
    t = omp_get_thread_num();
#endif
    const ExpressionField& local = copies[static_cast<std::size_t>(t)];
    const auto sp = static_cast<std::size_t>(p);
    const double x = model.x(sp), y = model.y(sp);
    u[2 * sp] = local.value(0, x, y);
    u[2 * sp + 1] = local.value(1, x, y);
  }
  const double field_s = seconds_since(tu);

  // An imposed-displacement scene needs only K u: no factorization, no solve.
  progress.report(0.3, "reactions F = K u");
  const auto ta = Clock::now();
  std::vector<double> F = state_based ? lps::reactions_from_laws(*lps_model, u) : apply_stiffness(model, u);
  const double apply_s = seconds_since(ta);

  r.scene = spec.scene;
  r.nodes = n;
  r.horizon = model.delta;
  r.m = spec.m;
  r.dx = model.grid.dx;
  if (!state_based) r.gamma = gamma;
  r.pd_nodes = static_cast<std::size_t>(std::count(model.kind.begin(), model.kind.end(), NodeKind::pd));
  r.reactions = std::move(F);
  summarise_reactions(r, 2);

  progress.report(0.7, "out-of-balance map");
  const auto tb = Clock::now();
  std::vector<double> b = state_based ? out_of_balance_map_state_based(model, *lps_model, u) : out_of_balance_map(model, u);
  // Buckets: the four sides of Gamma and the four corner zones (within delta + dx of a corner).
  const double dx = model.grid.dx;
  const double X0 = model.grid.coord(model.pd_lo[0]) - dx / 2, X1 = model.grid.coord(model.pd_hi[0]) + dx / 2;
  const double Y0 = model.grid.coord(model.pd_lo[1]) - dx / 2, Y1 = model.grid.coord(model.pd_hi[1]) + dx / 2;
  const double zone = model.delta + dx;
  std::array<std::array<double, 2>, 4> side_sum{}, corner_sum{};  // sides: bottom, top, left, right
  std::array<std::size_t, 4> side_nodes{}, corner_nodes{};        // corners: ll, lr, ul, ur
  for (std::size_t p = 0; p < n; ++p) {
    if (b[2 * p] == 0.0 && b[2 * p + 1] == 0.0) continue;
    const double x = model.x(p), y = model.y(p);
    const bool nearX0 = std::fabs(x - X0) <= zone, nearX1 = std::fabs(x - X1) <= zone;
    const bool nearY0 = std::fabs(y - Y0) <= zone, nearY1 = std::fabs(y - Y1) <= zone;
    int corner = -1;
    if (nearY0 && nearX0) corner = 0;
    else if (nearY0 && nearX1) corner = 1;
    else if (nearY1 && nearX0) corner = 2;
    else if (nearY1 && nearX1) corner = 3;
    if (corner >= 0) {
      corner_sum[corner][0] += b[2 * p]; corner_sum[corner][1] += b[2 * p + 1]; ++corner_nodes[corner];
      continue;
    }
    const double d[4] = {std::fabs(y - Y0), std::fabs(y - Y1), std::fabs(x - X0), std::fabs(x - X1)};
    const int side = static_cast<int>(std::min_element(d, d + 4) - d);
    side_sum[side][0] += b[2 * p]; side_sum[side][1] += b[2 * p + 1]; ++side_nodes[side];
  }
  const double map_s = seconds_since(tb);

  progress.report(0.8, "interfaces and (74)/(77)");
  const auto ti = Clock::now();
  const double K = traction_discrepancy_2d(model.E, model.alpha);
  const char* side_names[4] = {"bottom", "top", "left", "right"};
  const double pos[4] = {Y0, Y1, X0, X1};
  const double nrm[4][2] = {{0, -1}, {0, 1}, {-1, 0}, {1, 0}};
  std::array<double, 2> F_total{0, 0};
  for (int s = 0; s < 4; ++s) {
    InterfaceReport itf;
    const int along = s < 2 ? 0 : 1;
    itf.position = pos[s];
    itf.normal = {nrm[s][0], nrm[s][1]};
    itf.extent = along == 0 ? std::vector<double>{X0, X1} : std::vector<double>{Y0, Y1};
    itf.extra["side"] = side_names[s];
    if (!state_based) {  // (74)/(77) are the bond-based leading terms
      const auto an = analytic_out_of_balance(*field, along, pos[s], itf.extent[0], itf.extent[1], K, model.delta,
                                              model.thickness, std::fmin(dx, model.delta) / 4);
      itf.extra["F_analytical"] = an.F;
      itf.extra["F_analytical_excluded_length"] = an.excluded;
      itf.extra["F_analytical_distributional"] = an.F_distributional;
      F_total[0] += an.F[0];
      F_total[1] += an.F[1];
    }
    itf.extra["out_of_balance"] = side_sum[static_cast<std::size_t>(s)];
    itf.extra["out_of_balance_nodes"] = side_nodes[static_cast<std::size_t>(s)];
    r.interfaces.push_back(itf);
  }
  if (!state_based) r.F_analytical = std::vector<double>{F_total[0], F_total[1]};
  nlohmann::json corners = nlohmann::json::array();
  const char* corner_names[4] = {"lower_left", "lower_right", "upper_left", "upper_right"};
  const double cpos[4][2] = {{X0, Y0}, {X1, Y0}, {X0, Y1}, {X1, Y1}};
  for (std::size_t c = 0; c < 4; ++c)
    corners.push_back({{"corner", corner_names[c]}, {"position", {cpos[c][0], cpos[c][1]}},
                       {"out_of_balance", corner_sum[c]}, {"nodes", corner_nodes[c]}});
  r.extra["corners"] = corners;
  const double interfaces_s = seconds_since(ti);

  r.coordinates.resize(2 * n);
  r.node_kind.resize(n);
  for (std::size_t p = 0; p < n; ++p) {
    r.coordinates[2 * p] = model.x(p);
    r.coordinates[2 * p + 1] = model.y(p);
    r.node_kind[p] = static_cast<int>(model.kind[p]);
  }
  r.node_out_of_balance = std::move(b);
  if (!state_based) r.extra["micromodulus_c"] = model.c;
  r.extra["pd_model"] = state_based ? "state_based (linearized LPS, omega = 1, solver/state_based.hpp)" : "bond_based";
  r.extra["operator"] = "matrix-free";
  r.extra["family_size"] = model.bonds.size();
  {
    // Rounding floor of e_r (docs/stability.md). The LPS rows are estimated with the bond-based
    // stencil of the same grid (same family; a row also reaches the families of its neighbours'
    // dilatations, hence 4 S terms instead of 2 S).
    const auto abs_terms = abs_product_sum(model, u);
    const std::size_t terms = (state_based ? 4 : 2) * model.bonds.size() + 18;
    r.extra["numerics"] = no_solve_numerics({abs_terms[0], abs_terms[1]}, r.sum_abs_F, terms);
    if (state_based) r.extra["numerics"]["e_r_floor_note"] = "state-based rows estimated with the bond-based stencil magnitudes";
  }
  if (spec.material.E_pd) r.extra["E_pd"] = *spec.material.E_pd;
  r.extra["thickness_convention"] = "FEM and PD rows both carry the thickness h (PD: h A_i sum_j ...)";
  r.timings.assemble_s = apply_s;
  r.timings.more["apply_s"] = apply_s;
  r.timings.more["gamma_s"] = gamma_s;
  r.timings.more["model_s"] = model_s;
  r.timings.more["field_s"] = field_s;
  r.timings.more["map_s"] = map_s;
  r.timings.more["interfaces_s"] = interfaces_s;
  r.timings.more["threads"] = threads;
  r.timings.total_s = seconds_since(t0);
  progress.report(1.0, "done");
  return r;
}

}  // namespace ccmpd::plate2d
