#include "scenes/three_point_bending.hpp"

#include <algorithm>
#include <cmath>

#include "linalg/constraints.hpp"
#include "core/elapsed.hpp"
#include "fracture/sequentially_linear.hpp"
#include "mesh/partial_area.hpp"
#include "spec/sections.hpp"

namespace ccmpd::three_point_bending {

using nlohmann::json;

namespace {

double grid_extent(const Spec& spec, int axis) {
  const auto g = UniformGrid::make(2, spec.size, spec.dx);
  return g.coord(g.n[static_cast<std::size_t>(axis)] - 1);
}

constexpr fracture::Defaults kDefaults{.final_displacement = 0.012,
                                       .steps = 1000,
                                       .seed_radius = 0.0,  // 3 delta, set in params_from_spec
                                       .update = fracture::UpdateMode::woodbury,
                                       .update_iterations = 8,
                                       .snapshot_count = 10,
                                       // Refinement only when the residual check fails (1e-10): refining
                                       // further lowers ||K u - f|| but not the sum of the free-node
                                       // residuals, which is what e_r (89) of a pure-FEM model measures
                                       // (129k dofs: 1.24e-12 unrefined, 1.2e-11 after two long-double
                                       // refinement steps).
                                       .lu_residual_tol = 1e-10,
                                       .metis = false};

}  // namespace

Params params_from_spec(const Spec& spec) {
  Params p;
  const json& d = spec.doc;
  const double Lx = grid_extent(spec, 0), Ly = grid_extent(spec, 1);
  const json& sup = object_or_empty(d, "supports");
  p.A = point_or<2>(sup, "A", {0.0, 0.0});
  p.B = point_or<2>(sup, "B", {Lx, 0.0});
  p.C = point_or<2>(sup, "C", {0.5 * spec.size[0], Ly});
  const json& pc = object_or_empty(d, "precrack");
  p.crack_x = pc.value("x", 0.5 * spec.size[0]);
  p.crack_length = pc.value("length", 1.0);
  fracture::Defaults defaults = kDefaults;
  defaults.seed_radius = 3.0 * spec.horizon;
  const double G0 = d["material"].value("G0", 0.0);
  fracture::read_params(d, defaults, lps::critical_stretch(G0, spec.material.E, spec.material.nu, spec.horizon), p);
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
  // An adaptive switching.scheme post-processes the scheme 1 typing with a third operator.
  const json& sw = object_or_empty(spec.doc, "switching");
  const double operators = sw.value("scheme", std::string("scheme1")) != "scheme1" && sw.value("post_scheme1", true) ? 3.0 : 2.0;
  return operators * (nnz * (40.0 + 4.0 * 8.0) + W / 2.0) + n * (2.0 * S + 30.0 * 8.0);
}

bool crosses_precrack(double xp, double yp, double xq, double yq, double xc, double a) {
  if ((xp - xc) * (xq - xc) >= 0.0) return false;
  const double y = yp + (yq - yp) * (xc - xp) / (xq - xp);
  return y >= 0.0 && y <= a;
}

std::vector<NodeKind> switch_nodes(const lps::Model& m, const std::vector<NodeKind>& kind,
                                   const std::vector<std::uint8_t>& has_broken, double radius) {
  const auto reach = family_stencil(radius, m.grid.dx);  // nodes whose cell meets the disk
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  const std::vector<std::uint8_t> allowed(m.nodes(), 1);
  std::size_t blocked = 0;
  return fracture::grow_pd_region(kind, has_broken, allowed, [&](std::size_t p, auto&& visit) {
    const long i = static_cast<long>(p % m.nx()), j = static_cast<long>(p / m.nx());
    for (const auto& e : reach) {
      const long ii = i + e.di, jj = j + e.dj;
      if (ii >= 0 && jj >= 0 && ii < nx && jj < ny) visit(static_cast<std::size_t>(jj * nx + ii));
    }
  }, blocked);
}

std::vector<Error> check(const Spec& spec) {
  std::vector<Error> errors;
  if (spec.pd_model.type != PdModelType::state_based)
    errors.push_back({"/pd_model/type", "three_point_bending uses the linearized state-based model: set \"state_based\""});
  const json& d = spec.doc;
  const double Lx = grid_extent(spec, 0), Ly = grid_extent(spec, 1), tol = 1e-9 * spec.dx;
  if (d.contains("supports"))
    for (const char* k : {"A", "B", "C"}) {
      if (!d["supports"].contains(k)) continue;
      const double x = d["supports"][k][0].get<double>(), y = d["supports"][k][1].get<double>();
      if (x < -tol || x > Lx + tol || y < -tol || y > Ly + tol)
        errors.push_back({std::string("/supports/") + k, "lies outside the grid [0, " + format_number(Lx) + "] x [0, " + format_number(Ly) + "]"});
    }
  const Params p = params_from_spec(spec);
  for (auto& e : fracture::check_params(d, p, "three_point_bending")) errors.push_back(std::move(e));
  if (errors.empty()) {
    const auto g = UniformGrid::make(2, spec.size, spec.dx);
    const std::size_t a = nearest_node(g, p.A[0], p.A[1]), b = nearest_node(g, p.B[0], p.B[1]), c = nearest_node(g, p.C[0], p.C[1]);
    if (a == b || a == c || b == c) errors.push_back({"/supports", "A, B and C must be different nodes"});
    if (p.crack_x <= spec.dx || p.crack_x >= Lx - spec.dx)
      errors.push_back({"/precrack/x", "must lie inside the plate, at least one dx from its sides"});
    if (p.crack_length >= Ly - spec.horizon)
      errors.push_back({"/precrack/length", "must be shorter than the depth minus one horizon"});
  }
  return errors;
}

namespace {

// What the driver needs of this scene: supports A (pinned), B (roller), the load at C, the seed
// zone around the pre-crack tip, the crack tip (highest broken-bond midpoint) and e_r (89).
struct Scene {
  static constexpr std::size_t reaction_component = 1;  // (89): the vertical reactions
  const lps::Model& model;
  std::vector<DofConstraint> bc{};
  std::vector<std::size_t> seed_zone{};
  std::vector<std::uint8_t> allowed{};  // every node may be PD
  std::size_t nA = 0, nB = 0, nC = 0;
  double tip_x = 0.0, tip_y = 0.0;
  std::vector<double> area0{};  // bond area inside the grid per node, for the damage

  std::vector<NodeKind> switch_nodes(const std::vector<NodeKind>& kind, const std::vector<std::uint8_t>& has_broken, double radius,
                                     std::size_t& blocked) const {
    blocked = 0;
    return three_point_bending::switch_nodes(model, kind, has_broken, radius);
  }
  /// The nodes one grid step from p (the 3 x 3 block without p), inside the grid.
  template <class Visit>
  void layer(std::size_t p, Visit&& visit) const {
    const long nx = static_cast<long>(model.nx()), ny = static_cast<long>(model.ny());
    const long i = static_cast<long>(p) % nx, j = static_cast<long>(p) / nx;
    for (long dj = -1; dj <= 1; ++dj)
      for (long di = -1; di <= 1; ++di)
        if ((di != 0 || dj != 0) && i + di >= 0 && i + di < nx && j + dj >= 0 && j + dj < ny)
          visit(static_cast<std::size_t>((j + dj) * nx + i + di));
  }
  void on_break(std::size_t p, std::size_t q) {
    const double my = 0.5 * (model.y(p) + model.y(q));
    if (my > tip_y) {
      tip_y = my;
      tip_x = 0.5 * (model.x(p) + model.x(q));
    }
  }
  std::vector<double> support_reactions(const std::vector<double>& F, double lam) const {
    return {lam * F[2 * nA + 1], lam * F[2 * nB + 1], lam * F[2 * nC + 1]};
  }
  void record(json& h, double lam, const std::vector<double>& F1, const std::vector<double>* F2) const {
    h["u_C"] = -lam;
    h["F_A"] = lam * F1[2 * nA + 1];
    h["F_B"] = lam * F1[2 * nB + 1];
    h["F_C"] = lam * F1[2 * nC + 1];
    h["F_A_x"] = lam * F1[2 * nA];
    h["crack_tip"] = {tip_x, tip_y};
    if (F2 != nullptr) h["F_C_scheme2"] = lam * (*F2)[2 * nC + 1];
  }
  std::vector<double> damage(const lps::Model& m) const {
    const std::size_t n = m.nodes(), S = m.S();
    std::vector<double> out(n, 0.0);
    for (std::size_t p = 0; p < n; ++p) {
      double a = 0;
      for (std::size_t s = 0; s < S; ++s)
        if (m.bond_alive(p, s)) a += m.stencil[s].area;
      out[p] = area0[p] > 0 ? 1.0 - a / area0[p] : 0.0;
    }
    return out;
  }
  std::string tip_text() const { return ", crack tip y " + format_number(tip_y); }
};

}  // namespace

Outcome<Result> run(const Spec& spec, Progress& progress) {
  const auto t0 = Clock::now();
  const Params P = params_from_spec(spec);
  const auto grid = UniformGrid::make(2, spec.size, spec.dx);
  lps::Model model = lps::Model::make(grid, spec.material.E, spec.material.nu, spec.material.thickness, spec.horizon);
  const std::size_t n = model.nodes(), S = model.S();
  const double dx = grid.dx;
  Scene scene{.model = model};
  scene.allowed.assign(n, 1);

  // Pre-crack: the cell-centre line x_c nearest above crack_x, from y = 0 to crack_length. FEM: its
  // column of cells is removed (a notch one cell wide); PD: every bond crossing the segment is cut.
  const auto ic = static_cast<std::size_t>(std::floor(P.crack_x / dx + 1e-9));
  const double xc = (static_cast<double>(ic) + 0.5) * dx, a0 = P.crack_length;
  for (std::size_t j = 0; j + 1 < grid.n[1]; ++j)
    if (grid.coord(j + 1) <= a0 + 1e-9 * dx) model.cell_active[j * (grid.n[0] - 1) + ic] = 0;
  scene.area0.assign(n, 0.0);
  for (std::size_t p = 0; p < n; ++p)
    for (std::size_t s = 0; s < S; ++s) {
      if (!model.bond_alive(p, s)) continue;
      scene.area0[p] += model.stencil[s].area;
      const auto q = static_cast<std::size_t>(model.neighbour(p, s));
      if (crosses_precrack(model.x(p), model.y(p), model.x(q), model.y(q), xc, a0)) model.alive[p * S + s] = 0;
    }
  model.update_weighted_volumes();
  scene.tip_x = xc;
  scene.tip_y = a0;

  // Supports: A pinned, B roller (u_y = 0), C: u_y = -lambda (unit value, scaled per step).
  scene.nA = nearest_node(grid, P.A[0], P.A[1]);
  scene.nB = nearest_node(grid, P.B[0], P.B[1]);
  scene.nC = nearest_node(grid, P.C[0], P.C[1]);
  // supports.A_type "roller" (docs/stability.md): A fixes u_y only, so nothing fixes the x translation.
  const bool a_roller = spec.doc.contains("supports") && spec.doc["supports"].value("A_type", std::string("pinned")) == "roller";
  scene.bc = {{2 * scene.nA, 0.0}, {2 * scene.nA + 1, 0.0}, {2 * scene.nB + 1, 0.0}, {2 * scene.nC + 1, -1.0}};
  if (a_roller) scene.bc.erase(scene.bc.begin());

  // Seed zone around the pre-crack tip.
  for (std::size_t p = 0; p < n; ++p)
    if (std::hypot(model.x(p) - xc, model.y(p) - a0) <= P.seed_radius + 1e-9 * dx) scene.seed_zone.push_back(p);

  Result r;
  if (auto e = fracture::run_sequentially_linear<lps::Model, lps::RowBlock>(model, scene, P, progress, r)) return *e;

  r.scene = spec.scene;
  r.horizon = spec.horizon;
  r.m = spec.m;
  r.dx = dx;
  r.coordinates.resize(2 * n);
  for (std::size_t p = 0; p < n; ++p) {
    r.coordinates[2 * p] = model.x(p);
    r.coordinates[2 * p + 1] = model.y(p);
  }
  for (std::size_t j = 0; j + 1 < grid.n[1]; ++j)
    for (std::size_t i = 0; i + 1 < grid.n[0]; ++i) {
      if (model.cell_active[j * (grid.n[0] - 1) + i] == 0) continue;
      const auto p = static_cast<long long>(grid.index(i, j));
      const auto nx = static_cast<long long>(grid.n[0]);
      r.cells.insert(r.cells.end(), {p, p + 1, p + 1 + nx, p + nx});
    }
  r.extra["crack_tip"] = {scene.tip_x, scene.tip_y};
  r.extra["scene_parameters"] = {
      {"supports", {{"A", P.A}, {"B", P.B}, {"C", P.C}}},
      {"support_nodes",
       {{"A", {model.x(scene.nA), model.y(scene.nA)}}, {"B", {model.x(scene.nB), model.y(scene.nB)}}, {"C", {model.x(scene.nC), model.y(scene.nC)}}}},
      {"loading", {{"final_displacement", P.final_displacement}, {"steps", P.steps}}},
      {"precrack", {{"x", P.crack_x}, {"x_line", xc}, {"length", a0}}},
      {"fracture", fracture::describe(P)},
      {"switching", fracture::describe_switching(P.switching)},
      {"snapshot_steps", P.snapshot_steps}};
  r.timings.total_s = seconds_since(t0);
  progress.report(1.0, "done");
  return r;
}

}  // namespace ccmpd::three_point_bending
