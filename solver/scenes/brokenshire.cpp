#include "scenes/brokenshire.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "linalg/constraints.hpp"
#include "core/elapsed.hpp"
#include "fracture/sequentially_linear.hpp"
#include "laws/hex8_element.hpp"
#include "mesh/mesh3d.hpp"
#include "spec/sections.hpp"

namespace ccmpd::brokenshire {

using nlohmann::json;

namespace {

double dist2(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  return (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]);
}

// A changed K is solved by GMRES on the last LU by default (fracture.update "gmres"), with the LU
// solves refined to rounding: e_r (91) of a pure-FEM model must be ~1e-13.
constexpr fracture::Defaults kDefaults{.final_displacement = 0.001,
                                       .steps = 7000,
                                       .seed_radius = 0.0,  // 2 delta, set in params_from_spec
                                       .update = fracture::UpdateMode::gmres,
                                       .update_iterations = 20,
                                       .snapshot_count = 7,
                                       .lu_residual_tol = 1e-15,
                                       .metis = true};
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
  fracture::Defaults defaults = kDefaults;
  defaults.seed_radius = 2.0 * p.delta;
  const double G0 = d["material"].value("G0", 0.0);
  fracture::read_params(d, defaults, lps3d::critical_stretch(G0, spec.material.E, spec.material.nu, p.delta), p);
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
  const auto reach = lps3d::make_stencil(radius, m.mesh.dx);
  return fracture::grow_pd_region(kind, has_broken, allowed, [&](std::size_t p, auto&& visit) {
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
      if (m.node_active[q] != 0) visit(q);
    }
  }, blocked);
}

std::vector<Error> check(const Spec& spec) {
  std::vector<Error> errors;
  if (spec.pd_model.type != PdModelType::state_based)
    errors.push_back({"/pd_model/type", "brokenshire uses the linearized state-based model: set \"state_based\""});
  const json& d = spec.doc;
  if (spec.size.size() != 3) return errors;  // reported by the common checks
  const Params p = params_from_spec(spec);
  for (auto& e : fracture::check_params(d, p, "brokenshire")) errors.push_back(std::move(e));
  if (spec.material.nu >= 0.5 - 1e-12) errors.push_back({"/material/nu", "must be below 1/2 in 3D"});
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
  return errors;
}

namespace {

// What the driver needs of this scene: the four corner supports (A loaded), the seed zone around
// the notch tip line, the PD-capable core, the crack front (farthest broken-bond midpoint from the
// notch tip line) and e_r (91).
struct Scene {
  static constexpr std::size_t reaction_component = 2;  // (91): the vertical reactions
  const lps3d::Model& model;
  const Params& P;
  std::vector<DofConstraint> bc{};
  std::vector<std::size_t> seed_zone{};
  std::vector<std::uint8_t> allowed{};
  std::array<std::size_t, 4> cn{};
  double crack_front = 0.0, first_break = -1.0;  // distances of broken-bond midpoints from the notch tip line

  std::vector<NodeKind> switch_nodes(const std::vector<NodeKind>& kind, const std::vector<std::uint8_t>& has_broken, double radius,
                                     std::size_t& blocked) const {
    return brokenshire::switch_nodes(model, kind, has_broken, allowed, radius, blocked);
  }
  /// The nodes one grid step from p (the 3 x 3 x 3 block without p) in the uniform core, active.
  template <class Visit>
  void layer(std::size_t p, Visit&& visit) const {
    const auto q0 = model.mesh.ijk(p);
    for (long dk = -1; dk <= 1; ++dk)
      for (long dj = -1; dj <= 1; ++dj)
        for (long di = -1; di <= 1; ++di) {
          if (di == 0 && dj == 0 && dk == 0) continue;
          const long o[3] = {di, dj, dk};
          std::array<std::size_t, 3> t{};
          bool inside = true;
          for (std::size_t a = 0; a < 3; ++a) {
            const long v = static_cast<long>(q0[a]) + o[a];
            inside = inside && v >= static_cast<long>(model.mesh.core_lo[a]) && v <= static_cast<long>(model.mesh.core_hi[a]);
            t[a] = static_cast<std::size_t>(std::max(0L, v));
          }
          if (!inside) continue;
          const std::size_t q = model.mesh.index(t[0], t[1], t[2]);
          if (model.node_active[q] != 0) visit(q);
        }
  }
  void on_break(std::size_t p, std::size_t q) {
    const auto xp = model.mesh.x(p), xq = model.mesh.x(q);
    const double d = distance_to_notch_tip(P, {0.5 * (xp[0] + xq[0]), 0.5 * (xp[1] + xq[1]), 0.5 * (xp[2] + xq[2])});
    crack_front = std::max(crack_front, d);
    if (first_break < 0.0) first_break = d;
  }
  std::vector<double> support_reactions(const std::vector<double>& F, double lam) const {
    return {lam * F[3 * cn[0] + 2], lam * F[3 * cn[1] + 2], lam * F[3 * cn[2] + 2], lam * F[3 * cn[3] + 2]};
  }
  void record(json& h, double lam, const std::vector<double>& F1, const std::vector<double>* F2) const {
    const auto R = support_reactions(F1, lam);
    h["u_A"] = -lam;
    h["F_A"] = R[0];
    h["F_B"] = R[1];
    h["F_C"] = R[2];
    h["F_D"] = R[3];
    h["crack_front"] = crack_front;
    if (F2 != nullptr) h["F_A_scheme2"] = lam * (*F2)[3 * cn[0] + 2];
  }
  std::vector<double> damage(const lps3d::Model& m) const { return m.damage(); }
  std::string tip_text() const { return std::string(); }
};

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
  const std::size_t n = model.nodes();
  const auto reach = static_cast<std::size_t>(std::ceil(P.delta / P.dx - 1e-9));
  Scene scene{.model = model, .P = P};

  // Where PD nodes may go: active core nodes two horizons inside the core (where it ends inside
  // the body), so that every family and every dilatation stays on the uniform grid.
  scene.allowed.assign(n, 0);
  for (std::size_t p = 0; p < n; ++p) scene.allowed[p] = model.node_active[p] != 0 && mesh.in_core(p, 2 * reach) ? 1 : 0;

  // Supports: the active node nearest to each corner. A: u_z = -lambda; B: u_z = 0; C: pinned;
  // D: u_z = 0 and the horizontal component across CD (no in-plane rigid motion is left).
  auto& cn = scene.cn;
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
  auto& bc = scene.bc;
  bc = {{3 * cn[0] + 2, -1.0}, {3 * cn[1] + 2, 0.0}, {3 * cn[2], 0.0}, {3 * cn[2] + 1, 0.0},
        {3 * cn[2] + 2, 0.0},  {3 * cn[3] + 2, 0.0}, {3 * cn[3] + d_comp, 0.0}};
  for (std::size_t p = 0; p < n; ++p)
    if (model.node_active[p] == 0)
      for (std::size_t c = 0; c < 3; ++c) bc.push_back({3 * p + c, 0.0});
  std::sort(bc.begin(), bc.end(), [](const DofConstraint& a, const DofConstraint& b) { return a.dof < b.dof; });

  // Seed zone around the notch tip line.
  for (std::size_t p = 0; p < n; ++p)
    if (scene.allowed[p] != 0 && distance_to_notch_tip(P, mesh.x(p)) <= P.seed_radius + 1e-9 * P.dx) scene.seed_zone.push_back(p);

  Result r;
  if (auto e = fracture::run_sequentially_linear<lps3d::Model, lps3d::RowBlock>(model, scene, P, progress, r)) return *e;

  r.scene = spec.scene;
  r.horizon = P.delta;
  r.m = P.delta / P.dx;
  r.dx = P.dx;
  r.coordinates.resize(3 * n);
  for (std::size_t p = 0; p < n; ++p) {
    const auto x = mesh.x(p);
    for (std::size_t a = 0; a < 3; ++a) r.coordinates[3 * p + a] = x[a];
  }
  for (std::size_t c = 0; c < mesh.cells(); ++c) {
    if (model.cell_active[c] == 0) continue;
    const auto q = mesh.cell_ijk(c);
    for (const auto& o : hex8_corners)
      r.cells.push_back(static_cast<long long>(mesh.index(q[0] + static_cast<std::size_t>(o[0]), q[1] + static_cast<std::size_t>(o[1]),
                                                          q[2] + static_cast<std::size_t>(o[2]))));
  }
  std::size_t active_cells = 0;
  for (auto a : model.cell_active) active_cells += a;
  r.extra["critical_stretch_bond_based"] = lps3d::critical_stretch_bond_based(P.G0, spec.material.E, spec.material.nu, P.delta);
  r.extra["first_break_tip_distance"] = scene.first_break < 0.0 ? json(nullptr) : json(scene.first_break);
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
      {"fracture", fracture::describe(P)},
      {"switching", fracture::describe_switching(P.switching)},
      {"snapshot_steps", P.snapshot_steps}};
  r.timings.total_s = seconds_since(t0);
  progress.report(1.0, "done");
  return r;
}

}  // namespace ccmpd::brokenshire
