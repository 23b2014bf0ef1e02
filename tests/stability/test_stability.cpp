// Issue 9: stiff and extreme cases (jobs/stability/), invariances, the resource guard and the
// numerics block of results (docs/stability.md). Every result document is checked for NaN/inf.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "scenes/bar1d.hpp"
#include "spec/resources.hpp"
#include "spec/result.hpp"
#include "scenes/run.hpp"
#include "scenes/builtin_scenes.hpp"
#include "spec/spec.hpp"
#include "core/stability.hpp"
#include "test_support.hpp"

namespace ccmpd {
namespace {

using nlohmann::json;
using testing::load_json;
using testing::parse_or_fail;
using testing::run_or_fail;

/// Runs a spec document and checks that its result document holds only finite numbers.
struct Ran {
  Result result;
  json doc;
};
Ran run_checked(const json& spec_doc) {
  const Spec spec = parse_or_fail(spec_doc);
  Ran r{run_or_fail(spec), {}};
  r.doc = to_json(r.result, spec);
  EXPECT_TRUE(all_finite(r.doc)) << "non-finite number in the result of " << spec_doc.value("description", "");
  return r;
}
Ran run_job(const std::string& rel) { return run_checked(load_json(rel)); }

double rel_diff(double a, double b) {
  const double s = std::max(std::fabs(a), std::fabs(b));
  return s > 0 ? std::fabs(a - b) / s : 0.0;
}

/// e_r of a scaled run against the reference: where e_r is resolved (above 10 times its rounding
/// floor) unchanged to 1e-12 relative, or to 2 floor / e_r where the floor is coarser than that
/// (every entry of K and u then rounds differently: docs/stability.md); where e_r is at the floor
/// (zero to working precision) both must stay below it.
void expect_same_er(double er, double er_ref, double floor, double floor_ref) {
  if (er_ref > 10.0 * floor_ref) {
    EXPECT_LE(rel_diff(er, er_ref), std::max(1e-12, 2.0 * floor_ref / er_ref)) << er << " vs " << er_ref << ", floor " << floor_ref;
  } else {
    EXPECT_LE(er, floor) << "reference at its floor " << floor_ref;
    EXPECT_LE(er_ref, floor_ref);
  }
}

// ---- stiff and extreme cases ---------------------------------------------------------------

TEST(Stability, ExtremeModulusLeavesErUnchanged) {
  struct Case { const char* job; const char* reference; double E, E_ref; };
  for (const Case& c : {Case{"jobs/stability/bar1d_E_1e-3.json", "jobs/bar1d/case_e.json", 1e-3, 1.0},
                        Case{"jobs/stability/bar1d_E_1e12.json", "jobs/bar1d/case_e.json", 1e12, 1.0},
                        Case{"jobs/stability/plate2d_E_1e-3.json", "jobs/plate2d/case_II.json", 1e-3, 1.0},
                        Case{"jobs/stability/plate2d_E_1e12.json", "jobs/plate2d/case_II.json", 1e12, 1.0}}) {
    SCOPED_TRACE(c.job);
    const Ran r = run_job(c.job), ref = run_job(c.reference);
    ASSERT_EQ(r.result.e_r.size(), ref.result.e_r.size());
    for (std::size_t k = 0; k < r.result.e_r.size(); ++k) {
      const double floor = r.doc["numerics"]["e_r_floor"][k].get<double>();
      const double floor_ref = ref.doc["numerics"]["e_r_floor"][k].get<double>();
      expect_same_er(r.result.e_r[k], ref.result.e_r[k], floor, floor_ref);
      EXPECT_LE(rel_diff(r.result.sum_abs_F[k], ref.result.sum_abs_F[k] * c.E / c.E_ref), 1e-12);
      EXPECT_LE(rel_diff(floor, floor_ref), 1e-9);  // the floor is scale free too
    }
  }
}

// Linear fields: the out-of-balance vanishes in exact arithmetic for a box-shaped PD region (the
// two sides of each axis mirror each other), so e_r must sit below the reported rounding floor.
TEST(Stability, LinearFieldsStayBelowTheRoundingFloor) {
  for (const char* job : {"jobs/stability/bar1d_mismatch_1e6.json", "jobs/stability/plate2d_mismatch_1e6.json",
                          "jobs/stability/bar1d_m1.json", "jobs/stability/bar1d_m16.json", "jobs/stability/plate2d_m1.json",
                          "jobs/stability/plate2d_m16.json", "jobs/stability/bar1d_delta_1e-4.json",
                          "jobs/stability/bar1d_pd_one_horizon.json", "jobs/stability/plate2d_pd_one_horizon.json",
                          "jobs/stability/plate2d_state_based_nu_0p4999.json",
                          "jobs/stability/bar1d_near_node_within_tolerance.json"}) {
    SCOPED_TRACE(job);
    const Ran r = run_job(job);
    const json& num = r.doc["numerics"];
    EXPECT_EQ(num["solve"], false);
    EXPECT_TRUE(num["residual"].is_null());
    ASSERT_EQ(num["e_r_floor"].size(), r.result.e_r.size());
    for (std::size_t k = 0; k < r.result.e_r.size(); ++k) {
      const double floor = num["e_r_floor"][k].get<double>();
      EXPECT_GT(floor, 0.0);
      EXPECT_LT(floor, 1e-5);  // e_r stays resolvable above 1e-5
      EXPECT_LE(r.result.e_r[k], floor) << "component " << k;
    }
  }
}

TEST(Stability, ModulusMismatchIsTheRequestedOne) {
  const Ran r = run_job("jobs/stability/bar1d_mismatch_1e6.json");
  const Ran same = run_checked([] {
    json d = load_json("jobs/stability/bar1d_mismatch_1e6.json");
    d["material"].erase("E_pd");
    return d;
  }());
  EXPECT_NEAR(r.doc["micromodulus_c"].get<double>() / same.doc["micromodulus_c"].get<double>(), 1e6, 1e-6);
  EXPECT_EQ(r.doc["E_pd"], 1e6);
}

TEST(Stability, NearNodeBoundWithinToleranceIsOnTheNode) {
  const Ran near = run_job("jobs/stability/bar1d_near_node_within_tolerance.json");
  const Ran on = run_checked([] {
    json d = load_json("jobs/stability/bar1d_near_node_within_tolerance.json");
    d["pd_region"]["min"] = {10.0};
    return d;
  }());
  EXPECT_EQ(near.result.pd_nodes, on.result.pd_nodes);
  EXPECT_EQ(near.result.pd_nodes, 11u);
  EXPECT_EQ(near.result.sum_F, on.result.sum_F);
}

// pd_region.allow_boundary: the PD region reaches x = 0. For u = a x + b the PD-PD bonds cancel
// and the FEM elements are self-equilibrated, so sum F = E A a (the mixed element, on its FEM row)
// - a dx sum_s s^2 w_s (the s PD-FEM bonds of length s dx across the interface).
TEST(Stability, PdRegionTouchingTheBoundary) {
  const json doc = load_json("jobs/stability/bar1d_pd_touches_boundary.json");
  const Spec spec = parse_or_fail(doc);
  const Ran r = run_checked(doc);
  const auto model = bar1d::Model::from_spec(spec);
  const double a = 1e-4;
  double bonds = 0;
  for (std::size_t s = 1; s <= model.reach; ++s) bonds += static_cast<double>(s * s) * model.bond_weight[s];
  const double expected = model.E * model.A * a - a * model.grid.dx * bonds;
  EXPECT_NEAR(r.result.sum_F[0], expected, 1e-13 * r.result.sum_abs_F[0]);
  // The discrete calibration of c (partial lengths) makes the PD-FEM bonds carry E A a exactly,
  // so even with the PD region at the bar end a linear field is balanced to the rounding floor.
  EXPECT_NEAR(expected, 0.0, 1e-12 * r.result.sum_abs_F[0]);
  EXPECT_LE(r.result.e_r[0], r.doc["numerics"]["e_r_floor"][0].get<double>());
  bool warned = false;
  for (const auto& w : r.result.warnings) warned = warned || w.find("allow_boundary") != std::string::npos;
  EXPECT_TRUE(warned);
  EXPECT_EQ(r.result.interfaces.size(), 1u);
}

TEST(Stability, RefusedCasesNameTheirKey) {
  struct Case { const char* job; const char* pointer; };
  for (const Case& c : {Case{"jobs/stability/refused/bar1d_pd_touches_boundary.json", "/pd_region/min/0"},
                        Case{"jobs/stability/refused/bar1d_near_duplicate_interface.json", "/pd_region/min/0"},
                        Case{"jobs/stability/refused/bar1d_coordinates_collide.json", "/grid/dx"}}) {
    SCOPED_TRACE(c.job);
    auto spec = parse_spec(load_json(c.job));
    ASSERT_FALSE(spec.ok());
    EXPECT_EQ(spec.errors().front().pointer, c.pointer) << format_errors(spec.errors());
    EXPECT_EQ(spec.errors().front().kind, ErrorKind::invalid_spec);
  }
}

TEST(Stability, SingleRollerFailsWithAClearError) {
  const Spec spec = parse_or_fail(load_json("jobs/stability/refused/three_point_bending_single_roller.json"));
  NullProgress progress;
  auto out = run(spec, progress);
  ASSERT_FALSE(out.ok());
  const Error& e = out.errors().front();
  EXPECT_EQ(e.kind, ErrorKind::numerical) << e.reason;
  EXPECT_EQ(e.pointer, "/supports");
  EXPECT_NE(e.reason.find("rigid-body"), std::string::npos) << e.reason;
}

TEST(Stability, ThreePointBendingSolvesAreAccurateAndScaleFree) {
  const Ran base = run_job("jobs/stability/three_point_bending_pinned.json");
  const auto last_er = [](const Ran& r) { return r.doc["history"].back()["e_r"]["scheme1"].get<double>(); };
  for (const char* job : {"jobs/stability/three_point_bending_pinned.json", "jobs/stability/three_point_bending_E_1e-3.json",
                          "jobs/stability/three_point_bending_E_1e12.json", "jobs/stability/three_point_bending_nu_0p4999.json"}) {
    SCOPED_TRACE(job);
    const Ran r = run_job(job);
    const json& num = r.doc["numerics"];
    EXPECT_EQ(num["solve"], true);
    EXPECT_GE(num["rcond"].get<double>(), 1e-13);
    EXPECT_LE(num["residual"].get<double>(), 1e-10);
    EXPECT_LE(num["max_refinements_one_solve"].get<int>(), 3);
    EXPECT_GT(r.result.pd_nodes, 0u);  // the PD seed is in the solve
    if (std::string(job).find("_E_") != std::string::npos) {
      EXPECT_LE(rel_diff(last_er(r), last_er(base)), 1e-9);
      EXPECT_LE(rel_diff(num["rcond"].get<double>(), base.doc["numerics"]["rcond"].get<double>()), 1e-6);
    }
  }
}

// ---- invariances ---------------------------------------------------------------------------

// u -> s u with s = 10^k: wraps every component as "s*(...)".
json scale_u(json d, double s) {
  for (auto& e : d["displacement"]["u"]) e = "s*(" + e.get<std::string>() + ")";
  d["displacement"]["params"]["s"] = s;
  return d;
}

void expect_scaled(const Ran& scaled, const Ran& ref, double factor) {
  const auto& F = scaled.result.reactions;
  const auto& F0 = ref.result.reactions;
  ASSERT_EQ(F.size(), F0.size());
  double max0 = 0;
  for (double v : F0) max0 = std::max(max0, std::fabs(v));
  double worst = 0;
  for (std::size_t i = 0; i < F.size(); ++i) worst = std::max(worst, std::fabs(F[i] - factor * F0[i]));
  EXPECT_LE(worst, 1e-12 * factor * max0) << "F does not scale by " << factor;
  for (std::size_t k = 0; k < ref.result.e_r.size(); ++k) {
    SCOPED_TRACE(k);
    const double floor = scaled.doc["numerics"]["e_r_floor"][k].get<double>();
    const double floor_ref = ref.doc["numerics"]["e_r_floor"][k].get<double>();
    expect_same_er(scaled.result.e_r[k], ref.result.e_r[k], floor, floor_ref);
    EXPECT_LE(std::fabs(scaled.result.sum_F[k] - factor * ref.result.sum_F[k]), 2.0 * factor * floor_ref * ref.result.sum_abs_F[k]);
  }
}

TEST(Invariance, ScalingEOrUScalesFAndKeepsEr) {
  for (const char* job : {"jobs/bar1d/case_e.json", "jobs/plate2d/case_II.json", "jobs/plate2d/case_III.json"}) {
    SCOPED_TRACE(job);
    const json d0 = load_json(job);
    const Ran ref = run_checked(d0);
    for (int k : {-3, 2, 12}) {
      SCOPED_TRACE(k);
      const double f = std::pow(10.0, k);
      json dE = d0;
      dE["material"]["E"] = d0["material"]["E"].get<double>() * f;
      expect_scaled(run_checked(dE), ref, f);
      expect_scaled(run_checked(scale_u(d0, f)), ref, f);
    }
  }
}

// The whole problem moved by whole cells inside a larger domain: PD region and field shift
// together (the field vanishes near the domain ends), so e_r and sum F must not change.
TEST(Invariance, TranslationKeepsEr) {
  const json bar = {{"scene", "bar1d"}, {"grid", {{"length", 40}, {"dx", 1.0}}}, {"horizon", 3},
                    {"pd_region", {{"min", {10}}, {"max", {20}}}}, {"material", {{"E", 1}}},
                    {"displacement", {{"u", {"x > X1 && x < X2 ? a*(x-X1)^2*(X2-x)^3 : 0"}},
                                      {"params", {{"a", 1e-6}, {"X1", 6.5}, {"X2", 24.5}}}}}};
  const Ran b0 = run_checked(bar);
  for (double T : {7.0, 11.0}) {
    json d = bar;
    d["pd_region"]["min"] = {10 + T};
    d["pd_region"]["max"] = {20 + T};
    d["grid"]["length"] = 40 + T;
    d["displacement"]["params"]["X1"] = 6.5 + T;
    d["displacement"]["params"]["X2"] = 24.5 + T;
    const Ran b = run_checked(d);
    EXPECT_GT(b0.result.e_r[0], 1e-6);
    EXPECT_LE(rel_diff(b.result.e_r[0], b0.result.e_r[0]), 1e-12) << "T = " << T;
    EXPECT_LE(rel_diff(b.result.sum_F[0], b0.result.sum_F[0]), 1e-12);
  }
  const json plate = load_json("jobs/plate2d/case_II.json");  // a paraboloid cap over the lower interface
  const Ran p0 = run_checked(plate);
  for (auto [tx, ty] : {std::pair{1.0, -0.5}, std::pair{-2.25, 3.0}}) {
    json d = plate;
    d["pd_region"]["min"] = {8 + tx, 14 + ty};
    d["pd_region"]["max"] = {18 + tx, 24 + ty};
    auto& p = d["displacement"]["params"];
    p["XQ"] = p["XQ"].get<double>() + tx;
    p["YQ"] = p["YQ"].get<double>() + ty;
    const Ran q = run_checked(d);
    for (std::size_t k = 0; k < 2; ++k) {
      EXPECT_LE(std::fabs(q.result.e_r[k] - p0.result.e_r[k]), 1e-12 * std::max(p0.result.e_r[k], 1e-300) + 1e-15)
          << "component " << k << " shift " << tx << ", " << ty;
    }
    EXPECT_GT(p0.result.e_r[1], 1e-6);
  }
}

// ---- resource guard ------------------------------------------------------------------------

TEST(ResourceGuard, EveryTestedSceneRefusesAnAbsurdGridWithTheEstimate) {
  std::vector<json> specs;
  json bar = load_json("jobs/stability/bar1d_delta_1e-4.json");
  bar["grid"]["dx"] = 1e-12;  // 1e12 nodes
  specs.push_back(bar);
  json plate = load_json("jobs/stability/plate2d_m1.json");
  plate["grid"]["dx"] = 1e-6;  // 1.4e14 nodes
  specs.push_back(plate);
  json tpb = load_json("jobs/stability/three_point_bending_pinned.json");
  tpb["grid"]["dx"] = 1e-6;  // 1.6e12 nodes
  specs.push_back(tpb);
  for (const auto& d : specs) {
    SCOPED_TRACE(d["scene"].get<std::string>());
    auto spec = parse_spec(d);
    ASSERT_TRUE(spec.ok()) << format_errors(spec.errors());
    NullProgress progress;
    auto out = run(*spec, progress);
    ASSERT_FALSE(out.ok());
    EXPECT_EQ(out.errors().front().kind, ErrorKind::resource);
    EXPECT_EQ(out.errors().front().pointer, "/grid/dx");
    EXPECT_NE(out.errors().front().reason.find("GB"), std::string::npos) << out.errors().front().reason;
  }
}

TEST(ResourceGuard, ThreePointBendingEstimateCoversTheOperator) {
  const Spec spec = parse_or_fail(load_json("jobs/three_point_bending/coarse.json"));
  const Scene* scene = find_scene("three_point_bending");
  ASSERT_NE(scene->memory_bytes, nullptr);
  const double est = scene->memory_bytes(spec);
  // At least the two CSR operators: 4 n S(2 delta) nonzeros of 12 bytes each.
  const double n = grid_nodes(spec);
  EXPECT_GT(est, 2 * 4 * n * 28.0 * 12.0);
  EXPECT_GT(est, 10 * generic_memory_bytes(spec));
  EXPECT_LT(est, 0.5 * this_machine().memory_bytes);  // the CI job still runs
}

// ---- the numerics block --------------------------------------------------------------------

TEST(Numerics, RoundingFloorFollowsItsDefinition) {
  const double eps = std::numeric_limits<double>::epsilon();
  EXPECT_DOUBLE_EQ(e_r_rounding_floor(10.0, 2.0, 7), 10 * eps * 10.0 / 2.0);
  EXPECT_EQ(e_r_rounding_floor(1.0, 0.0, 7), 0.0);
  const json n = no_solve_numerics({4.0, 8.0}, {2.0, 2.0}, 1);
  EXPECT_DOUBLE_EQ(n["e_r_floor"][1].get<double>(), 2 * n["e_r_floor"][0].get<double>());
  // bar1d: the floor is computed from sum |K_ij u_j| of the actual operator.
  const json doc = load_json("jobs/stability/bar1d_m16.json");
  const Spec spec = parse_or_fail(doc);
  const auto model = bar1d::Model::from_spec(spec);
  const Ran r = run_checked(doc);
  std::vector<double> u(model.nodes());
  for (std::size_t i = 0; i < u.size(); ++i) u[i] = 1e-4 * model.x(i) + 2e-5;
  EXPECT_NEAR(r.doc["numerics"]["e_r_floor"][0].get<double>(),
              e_r_rounding_floor(bar1d::abs_product_sum(model, u), r.result.sum_abs_F[0], 2 * model.reach + 1), 1e-25);
}

TEST(Numerics, EveryStabilityJobReportsFiniteNumerics) {
  for (const auto& e : std::filesystem::directory_iterator(testing::source_path("jobs/stability"))) {
    if (e.path().extension() != ".json") continue;
    const std::string rel = "jobs/stability/" + e.path().filename().string();
    SCOPED_TRACE(rel);
    const Ran r = run_job(rel);  // checks all_finite on the document
    ASSERT_TRUE(r.doc.contains("numerics"));
    EXPECT_TRUE(r.doc["numerics"].contains("refinements"));
  }
}

}  // namespace
}  // namespace ccmpd
