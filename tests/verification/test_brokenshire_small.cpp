// The brokenshire scene on a tiny model (tests/specs/brokenshire_tiny.json: 200 x 50 x 50 mm,
// dx = 10 mm, m = 2, 20 steps, 3 break events; a few seconds): the 3D result file result.h5 and its
// XDMF sidecar written by `ccmpd run --out DIR` (cli::write_outputs), read back with the HDF5 C API.
#include <unistd.h>

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "scenes/brokenshire.hpp"
#include "io/result_file.hpp"
#include "output.hpp"
#include "test_support.hpp"

using namespace ccmpd;
using ccmpd::io::read_hdf5_doubles;
using ccmpd::testing::load_json;
using ccmpd::testing::parse_or_fail;
using ccmpd::testing::run_or_fail;

namespace {

const char* const tiny_spec = "tests/specs/brokenshire_tiny.json";

const Spec& tiny() {
  static const Spec s = parse_or_fail(load_json(tiny_spec));
  return s;
}

const Result& tiny_result() {
  static const Result r = run_or_fail(tiny());
  return r;
}

std::string step_name(int step) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%06d", step);
  return buf;
}

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t c = 0;
  for (auto pos = text.find(what); pos != std::string::npos; pos = text.find(what, pos + 1)) ++c;
  return c;
}

struct TempDir {
  std::filesystem::path path;
  TempDir() {
    path = std::filesystem::temp_directory_path() / ("ccmpd-brokenshire-" + std::to_string(::getpid()));
    std::filesystem::remove_all(path);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
};

}  // namespace

TEST(BrokenshireOutput, RunFileIsThreeDimensional) {
  const Result& r = tiny_result();
  const auto P = brokenshire::params_from_spec(tiny());
  const std::size_t n = r.nodes;
  ASSERT_EQ(r.coordinates.size(), 3 * n);
  ASSERT_GE(r.snapshots.size(), 3u);
  ASSERT_GT(r.pd_nodes, 0u) << "the tiny model should seed and switch PD nodes";
  ASSERT_GT(r.extra["broken_bonds"].get<double>(), 0.0) << "the tiny model should break bonds";
  TempDir dir;
  cli::RealDisk disk;
  auto written = cli::write_outputs(disk, dir.path.string(), r, tiny());
  ASSERT_TRUE(written.ok()) << format_errors(written.errors());
  const std::string h5 = (dir.path / "result.h5").string();
  ASSERT_TRUE(std::filesystem::exists(h5)) << "write_outputs must write result.h5 for a brokenshire run";
  ASSERT_TRUE(std::filesystem::exists(dir.path / "result.xdmf"));

  // Mesh: n x 3 coordinates equal to the result's, active cells x 8.
  std::vector<std::size_t> shape;
  auto xyz = read_hdf5_doubles(h5, "/nodes/coordinates", &shape);
  ASSERT_TRUE(xyz.ok()) << format_errors(xyz.errors());
  ASSERT_EQ(shape, (std::vector<std::size_t>{n, 3}));
  for (std::size_t k = 0; k < 3 * n; ++k) ASSERT_EQ((*xyz)[k], r.coordinates[k]) << "coordinate " << k;
  const auto& size = r.extra["scene_parameters"]["size"];
  double zmax = 0.0;
  for (std::size_t p = 0; p < n; ++p) zmax = std::max(zmax, (*xyz)[3 * p + 2]);
  EXPECT_DOUBLE_EQ(zmax, size[2].get<double>());
  auto cells = read_hdf5_doubles(h5, "/mesh/cells", &shape);
  ASSERT_TRUE(cells.ok()) << format_errors(cells.errors());
  const auto ncell = r.extra["mesh"]["cells"].get<std::size_t>();
  ASSERT_EQ(shape, (std::vector<std::size_t>{ncell, 8}));
  // 20 x 5 x 5 cells less the notch band.
  EXPECT_LT(ncell, 500u);
  EXPECT_GT(ncell, 450u);
  // Hexahedron order (VTK/XDMF): 0-1 along +x, 0-3 along +y, 0-4 along +z, 6 opposite 0, and the
  // top face (4..7) the bottom face (0..3) lifted.
  auto X = [&](double id, std::size_t a) { return (*xyz)[3 * static_cast<std::size_t>(id) + a]; };
  for (std::size_t c = 0; c < ncell; ++c) {
    const double* v = cells->data() + 8 * c;
    for (int k = 0; k < 8; ++k) ASSERT_LT(v[k], static_cast<double>(n));
    const double hx = X(v[1], 0) - X(v[0], 0), hy = X(v[3], 1) - X(v[0], 1), hz = X(v[4], 2) - X(v[0], 2);
    ASSERT_GT(hx, 0.0) << "cell " << c;
    ASSERT_GT(hy, 0.0) << "cell " << c;
    ASSERT_GT(hz, 0.0) << "cell " << c;
    EXPECT_EQ(X(v[1], 1), X(v[0], 1));
    EXPECT_EQ(X(v[3], 0), X(v[0], 0));
    EXPECT_EQ(X(v[2], 0), X(v[1], 0));
    EXPECT_EQ(X(v[2], 1), X(v[3], 1));
    for (int k = 0; k < 4; ++k) {
      EXPECT_EQ(X(v[k + 4], 0), X(v[k], 0));
      EXPECT_EQ(X(v[k + 4], 1), X(v[k], 1));
      EXPECT_EQ(X(v[k + 4], 2), X(v[0], 2) + hz);
    }
  }

  std::vector<std::uint8_t> used(n, 0);
  for (double id : *cells) used[static_cast<std::size_t>(id)] = 1;
  std::size_t in_cells = 0;
  for (auto v : used) in_cells += v;
  EXPECT_LT(in_cells, n) << "the notch band leaves nodes without a cell";

  // Snapshots: displacement n x 3 as computed (u_z included), damage in [0, 1], node types that
  // count the step's PD nodes, D2 per node.
  std::map<int, double> pd_at;
  for (const auto& h : r.history) pd_at[h["step"].get<int>()] = h["pd_nodes"].get<double>();
  for (const auto& s : r.snapshots) {
    const std::string g = "/steps/" + step_name(s.step);
    auto u = read_hdf5_doubles(h5, g + "/displacement", &shape);
    ASSERT_TRUE(u.ok()) << format_errors(u.errors());
    ASSERT_EQ(shape, (std::vector<std::size_t>{n, 3}));
    double uz_max = 0.0;
    for (std::size_t k = 0; k < 3 * n; ++k) ASSERT_EQ((*u)[k], s.displacement[k]);
    for (std::size_t p = 0; p < n; ++p) uz_max = std::max(uz_max, std::fabs((*u)[3 * p + 2]));
    EXPECT_NEAR(uz_max, s.load, 1e-12 * s.load) << "u_z of corner A is the load";
    auto dmg = read_hdf5_doubles(h5, g + "/damage", &shape);
    ASSERT_TRUE(dmg.ok());
    ASSERT_EQ(shape, (std::vector<std::size_t>{n}));
    for (double d : *dmg) {
      ASSERT_GE(d, 0.0);
      ASSERT_LE(d, 1.0);
    }
    auto kind = read_hdf5_doubles(h5, g + "/node_type", &shape);
    ASSERT_TRUE(kind.ok());
    ASSERT_EQ(shape, (std::vector<std::size_t>{n}));
    std::size_t pd = 0;
    for (std::size_t p = 0; p < n; ++p) {
      ASSERT_TRUE((*kind)[p] == 0.0 || (*kind)[p] == 1.0);
      pd += (*kind)[p] == 1.0 ? 1 : 0;
    }
    EXPECT_EQ(static_cast<double>(pd), pd_at.at(s.step)) << "step " << s.step;
    auto d2 = read_hdf5_doubles(h5, g + "/D2", &shape);
    ASSERT_TRUE(d2.ok());
    ASSERT_EQ(shape, (std::vector<std::size_t>{n}));
    EXPECT_EQ(*d2, s.d2);
    // D2 (90, in 3D) of the snapshot: positive at every active node (the whole prism is core here),
    // largest next to the notch tip or a loaded/supported corner (paper fig. 16).
    std::size_t positive = 0, argmax = 0;
    for (std::size_t p = 0; p < n; ++p) {
      positive += s.d2[p] > 0.0 ? 1 : 0;
      if (s.d2[p] > s.d2[argmax]) argmax = p;
    }
    const std::array<double, 3> xm{r.coordinates[3 * argmax], r.coordinates[3 * argmax + 1], r.coordinates[3 * argmax + 2]};
    double corner_dist = 1e300;
    for (const char* c : {"A", "B", "C", "D"}) {
      const auto& xc = r.extra["support_nodes"][c];
      double d = 0.0;
      for (std::size_t a = 0; a < 3; ++a) d += (xm[a] - xc[a].get<double>()) * (xm[a] - xc[a].get<double>());
      corner_dist = std::min(corner_dist, std::sqrt(d));
    }
    // Active nodes with D2 = 0 are those whose moment matrix is singular: families cut by the notch
    // at a side face (one-sided in two directions with m = 2); at most a handful, all at the notch.
    EXPECT_LE(positive, in_cells);
    EXPECT_GE(positive + 10, in_cells) << "step " << s.step;
    for (std::size_t p = 0; p < n; ++p)
      if (used[p] != 0 && s.d2[p] == 0.0) {
        const std::array<double, 3> xp{r.coordinates[3 * p], r.coordinates[3 * p + 1], r.coordinates[3 * p + 2]};
        EXPECT_LE(std::fabs(brokenshire::notch_distance(P, xp)), P.delta) << "node " << p;
        EXPECT_GE(xp[2], P.size[2] - P.notch_depth - P.delta) << "node " << p;
      }
    EXPECT_LE(corner_dist, P.delta * (1 + 1e-9)) << "step " << s.step << ": the point supports dominate D2";
    std::printf("step %d: D2 > 0 at %zu of %zu nodes, max %.4g at (%.3f, %.3f, %.3f): %.4f m from the notch tip, %.4f m from a corner\n",
                s.step, positive, n, s.d2[argmax], xm[0], xm[1], xm[2], brokenshire::distance_to_notch_tip(P, xm), corner_dist);
  }
  // The last snapshot is the last step: its node types are the result's.
  auto last_kind = read_hdf5_doubles(h5, "/steps/" + step_name(r.snapshots.back().step) + "/node_type");
  ASSERT_TRUE(last_kind.ok());
  std::size_t pd_last = 0, damaged = 0;
  for (std::size_t p = 0; p < n; ++p) {
    EXPECT_EQ((*last_kind)[p], static_cast<double>(r.node_kind[p]));
    pd_last += r.node_kind[p] == 1 ? 1 : 0;
  }
  EXPECT_EQ(pd_last, r.pd_nodes);
  auto last_damage = read_hdf5_doubles(h5, "/steps/" + step_name(r.snapshots.back().step) + "/damage");
  ASSERT_TRUE(last_damage.ok());
  for (double d : *last_damage) damaged += d > 0.0 ? 1 : 0;
  EXPECT_GT(damaged, 0u);
  // History datasets: one entry per step.
  auto er = read_hdf5_doubles(h5, "/history/e_r.scheme1", &shape);
  ASSERT_TRUE(er.ok());
  EXPECT_EQ(shape, (std::vector<std::size_t>{r.history.size()}));

  // XDMF: hexahedra, XYZ, the right dimensions, one grid per snapshot.
  std::ifstream in(dir.path / "result.xdmf");
  std::stringstream buf;
  buf << in.rdbuf();
  const std::string x = buf.str();
  const std::size_t ns = r.snapshots.size();
  EXPECT_EQ(count_of(x, "TopologyType=\"Hexahedron\" NumberOfElements=\"" + std::to_string(ncell) + "\""), ns);
  EXPECT_EQ(count_of(x, "GeometryType=\"XYZ\""), ns);
  EXPECT_EQ(count_of(x, "Dimensions=\"" + std::to_string(ncell) + " 8\""), ns);
  EXPECT_EQ(count_of(x, "Dimensions=\"" + std::to_string(n) + " 3\""), 2 * ns);  // coordinates, displacement
  EXPECT_EQ(count_of(x, "Quadrilateral"), 0u);
  EXPECT_EQ(count_of(x, "GeometryType=\"XY\""), 0u);
  EXPECT_EQ(count_of(x, "<Time Value="), ns);
  std::printf("brokenshire tiny: %zu nodes, %zu cells, %zu snapshots, %zu PD nodes, %g broken bonds, %.2f s\n", n, ncell, ns, r.pd_nodes,
              r.extra["broken_bonds"].get<double>(), r.timings.total_s);
}

TEST(BrokenshireOutput, TwoDimensionalResultKeepsQuadrilaterals) {
  // The writer picks the dimension from the result: a 2D result (2 coordinates per node) keeps
  // n x 2 coordinates, 4-node cells and the displacement padded with u_z = 0.
  Result r;
  r.node_kind = {0, 0, 1, 1, 0, 1};
  r.coordinates = {0, 0, 1, 0, 2, 0, 0, 1, 1, 1, 2, 1};
  r.cells = {0, 1, 4, 3, 1, 2, 5, 4};
  FieldSnapshot s;
  s.step = 3;
  s.load = 0.5;
  s.displacement = {0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2};
  s.damage = {0, 0, 0.5, 0.25, 0, 1};
  s.d2 = {1, 2, 3, 4, 5, 6};
  s.node_kind = r.node_kind;
  r.snapshots.push_back(s);
  r.history = nlohmann::json::array({{{"step", 3}, {"load", 0.5}}});
  TempDir dir;
  std::filesystem::create_directories(dir.path);
  auto ok = io::write_result_file((dir.path / "result.h5").string(), r, tiny());
  ASSERT_TRUE(ok.ok()) << format_errors(ok.errors());
  const std::string h5 = (dir.path / "result.h5").string();
  std::vector<std::size_t> shape;
  auto xy = read_hdf5_doubles(h5, "/nodes/coordinates", &shape);
  ASSERT_TRUE(xy.ok());
  EXPECT_EQ(shape, (std::vector<std::size_t>{6, 2}));
  EXPECT_EQ(*xy, r.coordinates);
  auto cells = read_hdf5_doubles(h5, "/mesh/cells", &shape);
  ASSERT_TRUE(cells.ok());
  EXPECT_EQ(shape, (std::vector<std::size_t>{2, 4}));
  EXPECT_EQ((*cells)[6], 5.0);
  auto u = read_hdf5_doubles(h5, "/steps/000003/displacement", &shape);
  ASSERT_TRUE(u.ok());
  EXPECT_EQ(shape, (std::vector<std::size_t>{6, 3}));
  EXPECT_EQ((*u)[3 * 4 + 0], 0.9);
  EXPECT_EQ((*u)[3 * 4 + 1], 1.0);
  EXPECT_EQ((*u)[3 * 4 + 2], 0.0);
  auto d2 = read_hdf5_doubles(h5, "/steps/000003/D2", &shape);
  ASSERT_TRUE(d2.ok());
  EXPECT_EQ(*d2, s.d2);
  const std::string x = io::result_xdmf(r, tiny(), "result.h5");
  EXPECT_EQ(count_of(x, "TopologyType=\"Quadrilateral\" NumberOfElements=\"2\""), 1u);
  EXPECT_EQ(count_of(x, "GeometryType=\"XY\""), 1u);
  EXPECT_EQ(count_of(x, "Dimensions=\"2 4\""), 1u);
  EXPECT_EQ(count_of(x, "Dimensions=\"6 2\""), 1u);
  EXPECT_EQ(count_of(x, "Hexahedron"), 0u);
}

namespace {

// Eigen's sparse matrix-vector product runs on OpenMP threads above 20000 non-zeros; on a loaded
// 2-core machine every BiCGSTAB iteration then waits for a descheduled thread (measured: the
// Jacobi case below took 25 s with 2 threads next to a running benchmark, 0.47 s with one). The
// BiCGSTAB tests run on one Eigen thread; the numbers do not depend on it.
struct OneEigenThread {
  int previous = Eigen::nbThreads();
  OneEigenThread() { Eigen::setNbThreads(1); }
  ~OneEigenThread() { Eigen::setNbThreads(previous); }
};

// The tiny spec with solver.type = "bicgstab" and the given preconditioner ("" = direct), and
// fracture.max_events when given (> 0).
Result tiny_variant(const std::string& preconditioner, double tolerance, int max_events = 0) {
  auto doc = load_json(tiny_spec);
  if (!preconditioner.empty()) doc["solver"] = {{"type", "bicgstab"}, {"preconditioner", preconditioner}, {"tolerance", tolerance}};
  if (max_events > 0) doc["fracture"]["max_events"] = max_events;
  return run_or_fail(parse_or_fail(doc));
}

// BiCGSTAB against UMFPACK on the same model: the same load path (seeding, breaks, switching),
// reactions and displacements equal to a bound set by the solver tolerance. The BiCGSTAB stop
// is ||K x - b|| <= tol ||b||, so the relative error of x (and of F = K x at the supports) is at
// most cond(K) tol; the bound 1e4 tol (1e-6 at tol = 1e-10) leaves room for cond(K) ~ 1e4 of the
// coupled operator at this size; measured 6.9e-9 (Jacobi) and 2.6e-10 (ILUT).
void expect_matches_direct(const Result& it, const Result& d, const char* name) {
  const double tol = 1e-10, bound = 1e4 * tol;
  ASSERT_EQ(it.history.size(), d.history.size()) << name;
  double worst_F = 0.0, worst_er_pure = 0.0;
  long long iterations = 0;
  for (std::size_t k = 0; k < d.history.size(); ++k) {
    const auto &a = d.history[k], &b = it.history[k];
    ASSERT_EQ(a["broken_bonds"], b["broken_bonds"]) << name << ", step " << a["step"];
    ASSERT_EQ(a["pd_nodes"], b["pd_nodes"]) << name << ", step " << a["step"];
    ASSERT_EQ(a["pd_nodes_scheme2"], b["pd_nodes_scheme2"]) << name << ", step " << a["step"];
    for (const char* f : {"F_A", "F_B", "F_C", "F_D", "F_A_scheme2"})
      worst_F = std::max(worst_F, std::fabs(a[f].get<double>() - b[f].get<double>()) / std::fabs(a[f].get<double>()));
    // e_r of the coupled steps agrees to the same bound (relative); of the pure-FEM steps it is
    // the solver's residual, not the direct solver's rounding (1e-13).
    if (a["pd_nodes"].get<double>() > 0) {
      EXPECT_NEAR(b["e_r"]["scheme1"].get<double>(), a["e_r"]["scheme1"].get<double>(), bound * a["e_r"]["scheme1"].get<double>());
    } else {
      worst_er_pure = std::max(worst_er_pure, b["e_r"]["scheme1"].get<double>());
    }
    // Reported per step: the iterations and the recomputed residual of the last solve.
    ASSERT_TRUE(b.contains("iterations")) << name;
    EXPECT_FALSE(a.contains("iterations")) << "the direct run reports no iterations";
    const double res = b["residual"].get<double>();
    EXPECT_GT(res, 0.0);
    EXPECT_LE(res, 10.0 * tol) << name << ", step " << a["step"];
    if (b["solves"].get<double>() > 0) {
      EXPECT_GT(b["iterations"].get<double>(), 0.0) << name << ", step " << a["step"];
      iterations += b["iterations"].get<long long>();
    }
  }
  EXPECT_LT(worst_F, bound) << name;
  EXPECT_LT(worst_er_pure, 100.0 * tol) << name;
  // Final node reactions and the last snapshot's displacement, relative to their largest entry.
  double Fmax = 0.0, dF = 0.0, umax = 0.0, du = 0.0;
  for (std::size_t k = 0; k < d.reactions.size(); ++k) {
    Fmax = std::max(Fmax, std::fabs(d.reactions[k]));
    dF = std::max(dF, std::fabs(d.reactions[k] - it.reactions[k]));
  }
  const auto &sd = d.snapshots.back().displacement, &si = it.snapshots.back().displacement;
  ASSERT_EQ(sd.size(), si.size());
  for (std::size_t k = 0; k < sd.size(); ++k) {
    umax = std::max(umax, std::fabs(sd[k]));
    du = std::max(du, std::fabs(sd[k] - si[k]));
  }
  EXPECT_LT(dF / Fmax, bound) << name;
  EXPECT_LT(du / umax, bound) << name;
  const auto& s = it.extra["solver"];
  EXPECT_EQ(s["factorizations"].get<int>(), 0);
  EXPECT_EQ(s["solves"], d.extra["solver"]["solves"]);
  EXPECT_GE(s["iterations"].get<long long>(), iterations);  // the history holds the last solve of each step
  EXPECT_LE(s["worst_residual"].get<double>(), 10.0 * tol);
  std::printf("brokenshire tiny, BiCGSTAB + %s: %s solves, %s iterations, worst residual %.2e, max |dF|/|F| %.2e (corner), %.2e (nodes), "
              "max |du|/|u| %.2e, pure-FEM e_r %.2e, %.2f s (direct %.2f s)\n",
              name, s["solves"].dump().c_str(), s["iterations"].dump().c_str(), s["worst_residual"].get<double>(), worst_F, dF / Fmax,
              du / umax, worst_er_pure, it.timings.total_s, d.timings.total_s);
}

}  // namespace

TEST(BrokenshireBicgstab, JacobiMatchesDirectToTheTolerance) {
  // Jacobi needs ~300 iterations a solve here: one break event (6 solves) keeps the test short.
  const OneEigenThread one;
  const Result d = tiny_variant("", 0.0, 1), it = tiny_variant("jacobi", 1e-10, 1);
  ASSERT_GT(d.extra["broken_bonds"].get<double>(), 0.0);
  expect_matches_direct(it, d, "Jacobi");
}

TEST(BrokenshireBicgstab, IlutMatchesDirectToTheTolerance) {
  const OneEigenThread one;
  expect_matches_direct(tiny_variant("ilut", 1e-10), tiny_result(), "ILUT");
}

TEST(BrokenshireBicgstab, LooseToleranceIsVisible) {
  // The comparison above is not vacuous: at tolerance 1e-4 the same run differs from the direct
  // one by far more than 1e-6 (or breaks other bonds).
  const OneEigenThread one;
  const Result it = tiny_variant("jacobi", 1e-4, 1), d = tiny_variant("", 0.0, 1);
  double worst = 0.0;
  const std::size_t steps = std::min(it.history.size(), d.history.size());
  for (std::size_t k = 0; k < steps; ++k)
    worst = std::max(worst, std::fabs(it.history[k]["F_A"].get<double>() - d.history[k]["F_A"].get<double>()) /
                                std::fabs(d.history[k]["F_A"].get<double>()));
  EXPECT_GT(worst, 1e-6);
  std::printf("brokenshire tiny, BiCGSTAB + Jacobi at tolerance 1e-4: max |dF_A|/|F_A| %.2e\n", worst);
}

TEST(BrokenshireDiscretisation, ResolutionIsAppliedBeforeTheHorizon) {
  // jobs/brokenshire/coarse.json: grid.dx 2.5 mm, resolution 0.25, m = 3: the run uses dx = 10 mm
  // and delta = 30 mm (the common Spec::horizon, 7.5 mm, is before the resolution factor).
  const Spec coarse = parse_or_fail(load_json("jobs/brokenshire/coarse.json"));
  EXPECT_DOUBLE_EQ(coarse.horizon, 0.0075);
  const auto d = brokenshire::resolved_discretisation(coarse);
  EXPECT_DOUBLE_EQ(d.dx, 0.01);
  EXPECT_DOUBLE_EQ(d.horizon, 0.03);
  EXPECT_DOUBLE_EQ(d.m, 3.0);
  // horizon given: kept, m follows the refined dx.
  auto doc = load_json("jobs/brokenshire/coarse.json");
  doc.erase("m");
  doc["horizon"] = 0.02;
  const auto h = brokenshire::resolved_discretisation(parse_or_fail(doc));
  EXPECT_DOUBLE_EQ(h.dx, 0.01);
  EXPECT_DOUBLE_EQ(h.horizon, 0.02);
  EXPECT_DOUBLE_EQ(h.m, 2.0);
  // What validate prints is what the run uses: the tiny model at grid.dx 20 mm, resolution 2.
  auto tiny_doc = load_json(tiny_spec);
  tiny_doc["grid"]["dx"] = 0.02;
  tiny_doc["grid"]["resolution"] = 2;
  tiny_doc["loading"]["steps"] = 2;  // pure FEM, one solve
  const Spec s = parse_or_fail(tiny_doc);
  const auto t = brokenshire::resolved_discretisation(s);
  EXPECT_DOUBLE_EQ(t.dx, 0.01);
  EXPECT_DOUBLE_EQ(t.horizon, 0.02);
  const Result r = run_or_fail(s);
  EXPECT_DOUBLE_EQ(r.dx, t.dx);
  EXPECT_DOUBLE_EQ(r.horizon, t.horizon);
  EXPECT_DOUBLE_EQ(r.m, t.m);
  EXPECT_EQ(r.nodes, tiny_result().nodes);  // the same 21 x 6 x 6 mesh as at dx = 10 mm directly
}

namespace {

// The tiny spec with fracture.update = mode; "woodbury" is forced for every change (the measured
// costs would refactorize at this size).
Result tiny_update(const char* mode) {
  auto doc = load_json(tiny_spec);
  doc["fracture"]["update"] = mode;
  doc["fracture"]["update_new_rows"] = 20000;
  doc["fracture"]["update_rank"] = 20000;
  return run_or_fail(parse_or_fail(doc));
}

}  // namespace

// Woodbury row updates of the last LU in 3D (the rows of lps3d::assemble_row): the same bond state
// and typing at every step as a fresh assembly and factorization per change, the same reactions
// to 1e-10, with far fewer factorizations.
TEST(BrokenshireSolver, WoodburyUpdateMatchesRefactorization) {
  const Result w = tiny_update("woodbury"), f = tiny_update("refactorize");
  const auto &sw = w.extra["solver"], &sf = f.extra["solver"];
  EXPECT_GT(sw["woodbury_solves"].get<int>(), 2);
  EXPECT_EQ(sf["woodbury_solves"].get<int>(), 0);
  EXPECT_LT(sw["factorizations"].get<int>(), sf["factorizations"].get<int>());
  ASSERT_GT(f.extra["broken_bonds"].get<long long>(), 0);
  ccmpd::testing::expect_same_load_path(w, f, {"F_A", "F_B", "F_C", "F_D", "F_A_scheme2"}, 1e-10);
  double dF = 0.0, Fmax = 0.0;
  for (std::size_t k = 0; k < f.reactions.size(); ++k) {
    Fmax = std::max(Fmax, std::fabs(f.reactions[k]));
    dF = std::max(dF, std::fabs(w.reactions[k] - f.reactions[k]));
  }
  EXPECT_LT(dF, 1e-10 * Fmax);
  EXPECT_LT(sw["worst_residual"].get<double>(), 1e-12);
  std::printf("brokenshire tiny: woodbury %s solves, %s factorizations (refactorize: %s); max |dF| / max |F| %.2e\n",
              sw["woodbury_solves"].dump().c_str(), sw["factorizations"].dump().c_str(), sf["factorizations"].dump().c_str(), dF / Fmax);
}

// A run stopped by fracture.max_events keeps its last state as a snapshot (2D and 3D alike: one driver).
TEST(BrokenshireSolver, MaxEventsStopWritesLastSnapshot) {
  const Result& r = tiny_result();
  ASSERT_FALSE(r.warnings.empty());
  ASSERT_FALSE(r.snapshots.empty());
  EXPECT_EQ(r.snapshots.back().step, r.history.back()["step"].get<int>());
}
