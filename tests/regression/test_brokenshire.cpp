// The brokenshire scene at CI size (jobs/brokenshire/coarse.json: dx = 10 mm, m = 3): the same
// assertions as the 2D crack test (issue 4) in 3D: e_r (91) at rounding while the model is pure
// FEM, the crack grows from the notch, the reactions balance to within e_r, and switching adds PD
// nodes only near broken bonds. Whether scheme 2 stays below scheme 1 (paper fig. 23) is printed,
// not asserted.
#include <cmath>
#include <cstdio>
#include <numbers>

#include "scenes/brokenshire.hpp"
#include "test_support.hpp"

using namespace ccmpd;
using ccmpd::testing::load_json;
using ccmpd::testing::parse_or_fail;
using ccmpd::testing::run_or_fail;

namespace {

const Result& coarse() {
  static const Result r = run_or_fail(parse_or_fail(load_json("jobs/brokenshire/coarse.json")));
  return r;
}

const Spec& coarse_spec() {
  static const Spec s = parse_or_fail(load_json("jobs/brokenshire/coarse.json"));
  return s;
}

}  // namespace

static void PureFemStepsBalanceToRounding() {
  const Result& r = coarse();
  ASSERT_FALSE(r.history.empty());
  int pure = 0;
  for (const auto& h : r.history) {
    if (h["pd_nodes"].get<double>() > 0) break;
    ++pure;
    // Rounding floor, not 1e-12 as in 2D: the corner reactions balance only up to the column sums
    // of the assembled K (each ~1e-16 |K|) times u, over 15k dofs: ~eps sqrt(N) |K| |u| / |F_A|
    // ~ 1e-12 here (measured 1.9e-12); the coupled steps are at 1e-3 ... 1e-2.
    EXPECT_LT(h["e_r"]["scheme1"].get<double>(), 1e-11) << "step " << h["step"];
    EXPECT_LT(h["e_r"]["scheme2"].get<double>(), 1e-11) << "step " << h["step"];
    EXPECT_LT(h["F_A"].get<double>(), 0.0);  // A is pushed down
  }
  EXPECT_GE(pure, 3) << "the model should stay pure FEM over the first steps";
  EXPECT_LT(pure, static_cast<int>(r.history.size())) << "the PD region was never seeded";
}

static void CrackGrowsFromTheNotch() {
  const Result& r = coarse();
  const auto P = brokenshire::params_from_spec(coarse_spec());
  ASSERT_GT(r.extra["broken_bonds"].get<double>(), 0.0) << "no bond broke";
  // The first broken bond lies at the notch tip (within one horizon of its line).
  EXPECT_LE(r.extra["first_break_tip_distance"].get<double>(), P.delta);
  double prev_broken = 0, prev_front = 0;
  for (const auto& h : r.history) {
    const double b = h["broken_bonds"].get<double>(), f = h["crack_front"].get<double>();
    EXPECT_GE(b, prev_broken);
    EXPECT_GE(f, prev_front);
    prev_broken = b;
    prev_front = f;
  }
  // The crack grows: more bonds break after the first event (crack_front, the largest distance of
  // a broken bond from the notch tip line, is reported; at dx = 10 mm the crack stays within a cell
  // of the tip line over the CI steps).
  double first_step_broken = 0;
  for (const auto& h : r.history)
    if (h["broken_bonds"].get<double>() > 0) {
      first_step_broken = h["broken_bonds"];
      break;
    }
  EXPECT_GT(prev_broken, first_step_broken);
  EXPECT_LE(prev_front, P.seed_radius + P.delta);  // all damage in the PD zone around the notch
  std::printf("brokenshire coarse: %g broken bonds, crack front %.4f m from the notch tip, growth from step %d\n", prev_broken,
              prev_front, r.extra["growth_start_step"].get<int>());
  std::printf("brokenshire coarse: solver %s\ntimings total %.1f s, assemble %.1f s, %s\nseed step %s, events %s, PD nodes %zu\n",
              r.extra["solver"].dump().c_str(), r.timings.total_s, r.timings.assemble_s, r.timings.more.dump().c_str(),
              r.extra["seed_step"].dump().c_str(), r.extra["break_events"].dump().c_str(), r.pd_nodes);
  for (const auto& h : r.history)
    if (h["step"].get<int>() % 5 == 0 || h["solves"].get<double>() > 0)
      std::printf("  step %d F_A %.4g F_B %.4g F_C %.4g F_D %.4g e_r %.3e / %.3e broken %g pd %g/%g solves %g\n", h["step"].get<int>(),
                  h["F_A"].get<double>(), h["F_B"].get<double>(), h["F_C"].get<double>(), h["F_D"].get<double>(),
                  h["e_r"]["scheme1"].get<double>(), h["e_r"]["scheme2"].get<double>(), h["broken_bonds"].get<double>(),
                  h["pd_nodes"].get<double>(), h["pd_nodes_scheme2"].get<double>(), h["solves"].get<double>());
}

static void ReactionsBalanceWithinErAndCouplingErrorIsSmall() {
  const Result& r = coarse();
  int s2_below = 0, coupled = 0;
  for (const auto& h : r.history) {
    const double FA = h["F_A"], FB = h["F_B"], FC = h["F_C"], FD = h["F_D"];
    const double abs_sum = std::fabs(FA) + std::fabs(FB) + std::fabs(FC) + std::fabs(FD);
    const double e1 = h["e_r"]["scheme1"], e2 = h["e_r"]["scheme2"];
    EXPECT_NEAR(std::fabs(FA + FB + FC + FD), e1 * abs_sum, 1e-12 * abs_sum);
    // Torsion by corner forces: B and D push up, C holds down, each about |F_A|.
    EXPECT_GT(FB, 0.0);
    EXPECT_GT(FD, 0.0);
    EXPECT_LT(FC, 0.0);
    EXPECT_NEAR(FB / -FA, 1.0, 0.2);
    if (h["pd_nodes"].get<double>() > 0) {
      ++coupled;
      EXPECT_GT(e1, 1e-12);  // the coupling's out-of-balance is real ...
      EXPECT_LT(e1, 0.05);   // ... and small
      EXPECT_LT(e2, 0.05);
      s2_below += e2 <= e1 ? 1 : 0;
    }
  }
  // The node reactions of the last step: free rows carry only the solver residual.
  const double corners = r.history.back()["F_A"].get<double>() + r.history.back()["F_B"].get<double>() +
                         r.history.back()["F_C"].get<double>() + r.history.back()["F_D"].get<double>();
  EXPECT_NEAR(r.sum_F[2], corners, 1e-9 * r.sum_abs_F[2]);
  std::printf("brokenshire coarse: scheme 2 <= scheme 1 in %d of %d coupled steps (paper fig. 23: generally below)\n", s2_below,
              coupled);
}

static void SwitchingAddsPdNodesOnlyNearBrokenBonds() {
  const Result& r = coarse();
  const auto P = brokenshire::params_from_spec(coarse_spec());
  ASSERT_FALSE(r.snapshots.empty());
  const auto& snap = r.snapshots.back();
  const std::size_t n = snap.node_kind.size();
  ASSERT_EQ(n, r.nodes);
  std::vector<std::size_t> damaged;
  for (std::size_t p = 0; p < n; ++p)
    if (snap.damage[p] > 0) damaged.push_back(p);
  ASSERT_FALSE(damaged.empty());
  auto x = [&](std::size_t p) { return std::array<double, 3>{r.coordinates[3 * p], r.coordinates[3 * p + 1], r.coordinates[3 * p + 2]}; };
  std::size_t switched = 0;
  for (std::size_t p = 0; p < n; ++p) {
    if (snap.node_kind[p] != 1) continue;
    if (brokenshire::distance_to_notch_tip(P, x(p)) <= P.seed_radius + 1e-9) continue;  // seeded
    ++switched;
    double best = 1e300;
    for (std::size_t q : damaged) {
      const auto a = x(p), b = x(q);
      best = std::min(best, std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2])));
    }
    EXPECT_LE(best, P.delta * (1 + 1e-9)) << "PD node " << p << " is " << best << " m from the nearest broken bond";
  }
  EXPECT_GT(switched, 0u) << "no node was switched";
  // Every step's PD count grows only when bonds break (or at the seeding step).
  double prev_pd = 0, prev_b = 0;
  for (const auto& h : r.history) {
    const double pd = h["pd_nodes"], b = h["broken_bonds"];
    if (pd > prev_pd && prev_pd > 0) {
      EXPECT_GT(b, prev_b) << "step " << h["step"];
    }
    prev_pd = pd;
    prev_b = b;
  }
}

// One test for the four checks of the coarse CI run: ctest runs every gtest case in its own
// process, so four cases would run the 70 s model four times.
TEST(Brokenshire, CoarseRun) {
  {
    SCOPED_TRACE("pure-FEM steps balance to rounding");
    PureFemStepsBalanceToRounding();
  }
  {
    SCOPED_TRACE("the crack grows from the notch");
    CrackGrowsFromTheNotch();
  }
  {
    SCOPED_TRACE("reactions balance within e_r, coupling error small");
    ReactionsBalanceWithinErAndCouplingErrorIsSmall();
  }
  {
    SCOPED_TRACE("switching adds PD nodes only near broken bonds");
    SwitchingAddsPdNodesOnlyNearBrokenBonds();
  }
}

// The crack path at coarse resolution (tests/specs/brokenshire_crack_path.json: the CI spec with
// max_events 50 and scheme 2 off, about 2.5 min): the broken bonds spread along the notch tip line
// over the width, stay at the notch plane, and at the last step (load 1 mm) leave the tip line's
// cell: a broken bond's midpoint more than dx from the tip line, damage below the tip.
TEST(BrokenshireCrackPath, CrackLeavesTheNotchTipCellAlongTheNotchPlane) {
  const Spec spec = parse_or_fail(load_json("tests/specs/brokenshire_crack_path.json"));
  const Result r = run_or_fail(spec);
  const auto P = brokenshire::params_from_spec(spec);
  ASSERT_TRUE(r.warnings.empty()) << r.warnings.front();  // all 40 steps, not stopped by max_events
  ASSERT_EQ(r.history.size(), 40u);
  const auto& last = r.history.back();
  const double front = last["crack_front"].get<double>();
  EXPECT_GT(front, P.dx) << "no broken bond beyond the notch tip cell";
  ASSERT_FALSE(r.snapshots.empty());
  const auto& snap = r.snapshots.back();
  ASSERT_EQ(snap.step, 40);
  const double a = P.notch_angle_deg * std::numbers::pi / 180.0, z_tip = P.size[2] - P.notch_depth;
  double plane_max = 0.0, z_min = 1e300, along_min = 1e300, along_max = -1e300;
  std::size_t damaged = 0;
  for (std::size_t p = 0; p < snap.damage.size(); ++p) {
    if (snap.damage[p] <= 0.0) continue;
    ++damaged;
    const std::array<double, 3> x{r.coordinates[3 * p], r.coordinates[3 * p + 1], r.coordinates[3 * p + 2]};
    plane_max = std::max(plane_max, std::fabs(brokenshire::notch_distance(P, x)));
    z_min = std::min(z_min, x[2]);
    const double along = (x[0] - P.notch_centre[0]) * std::cos(a) - (x[1] - P.notch_centre[1]) * std::sin(a);
    along_min = std::min(along_min, along);
    along_max = std::max(along_max, along);
  }
  ASSERT_GT(damaged, 0u);
  // Near the notch plane: every damaged node (an end of a broken bond) within one horizon of it.
  EXPECT_LE(plane_max, P.delta);
  // Below the tip: damage at least one cell under the notch bottom.
  EXPECT_LE(z_min, z_tip - P.dx + 1e-9);
  // Along the tip line: over most of its length (W / cos 45 deg = 141 mm).
  const double tip_length = P.size[1] / std::cos(a);
  EXPECT_GT(along_max - along_min, 0.7 * tip_length);
  std::printf("brokenshire crack path: %g broken bonds, %zu damaged nodes, crack front %.4f m (dx %.3f), damage within %.4f m of the "
              "notch plane, down to z = %.3f (tip %.3f), along the tip line over %.4f of %.4f m, events %s, %.1f s\n",
              last["broken_bonds"].get<double>(), damaged, front, P.dx, plane_max, z_min, z_tip, along_max - along_min, tip_length,
              r.extra["break_events"].dump().c_str(), r.timings.total_s);
  for (const auto& h : r.history)
    if (h["breaks"].get<double>() > 0)
      std::printf("  step %d: %g breaks, %g broken, crack front %.4f m, PD nodes %g, e_r %.3e\n", h["step"].get<int>(), h["breaks"].get<double>(),
                  h["broken_bonds"].get<double>(), h["crack_front"].get<double>(), h["pd_nodes"].get<double>(), h["e_r"]["scheme1"].get<double>());
}

// Woodbury row updates of the last LU on the coarse model (the 3D rows of lps3d::assemble_row)
// against a fresh factorization for every change: the same bond state and typing at every step,
// the reactions equal to 1e-10. A 3D break event changes about a thousand rows (two families of
// 123 nodes, 3 dofs each, plus the switched nodes), so the update rank is raised to 4000 (W: 15k
// free dofs x 4000 doubles per typing); at the 2D default of 600 every event refactorizes.
// Release stage only (two 3D runs of about a minute each); the wall times are printed
// (docs/benchmarks.md).
TEST(BrokenshireCoarseUpdate, WoodburyMatchesRefactorization) {
  auto with = [](const char* mode) {
    auto doc = load_json("jobs/brokenshire/coarse.json");
    doc["fracture"]["update"] = mode;
    doc["fracture"]["update_rank"] = 4000;
    doc["fracture"]["update_new_rows"] = 4000;
    return run_or_fail(parse_or_fail(doc));
  };
  const Result w = with("woodbury"), f = with("refactorize");
  const double worst = ccmpd::testing::expect_same_load_path(w, f, {"F_A", "F_B", "F_C", "F_D", "F_A_scheme2"}, 1e-10);
  const auto &sw = w.extra["solver"], &sf = f.extra["solver"];
  EXPECT_GT(sw["woodbury_solves"].get<int>(), 0);
  EXPECT_LT(sw["factorizations"].get<int>(), sf["factorizations"].get<int>());
  std::printf("brokenshire coarse: woodbury %.1f s (%s factorizations, %s Woodbury solves), refactorize %.1f s (%s factorizations); "
              "ratio %.2f; worst relative support-reaction difference %.2e\n",
              w.timings.total_s, sw["factorizations"].dump().c_str(), sw["woodbury_solves"].dump().c_str(), f.timings.total_s,
              sf["factorizations"].dump().c_str(), w.timings.total_s / f.timings.total_s, worst);
}
