// The adaptive switching schemes (switching.scheme "e_r" and "d2", docs/adaptive_switching.md): the
// greedy law on a small grid, the refusals of the spec, the budget, the three fracture.update
// strategies, the D^2 rule, and the e_r target on the coarse run through the depth (2D) and the
// tiny Brokenshire model (3D).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "fracture/adaptive_switching.hpp"
#include "test_support.hpp"

using namespace ccmpd;
using ccmpd::testing::load_json;
using ccmpd::testing::parse_or_fail;
using ccmpd::testing::run_or_fail;

namespace {

nlohmann::json with_switching(const char* job, nlohmann::json switching) {
  auto doc = load_json(job);
  doc["switching"] = std::move(switching);
  return doc;
}

bool refused_naming(const nlohmann::json& doc, const std::string& pointer) {
  const auto spec = parse_spec(doc);
  if (spec) return false;
  for (const auto& e : spec.errors())
    if (e.pointer == pointer) return true;
  ADD_FAILURE() << "refused, but not naming " << pointer << ": " << format_errors(spec.errors());
  return false;
}

bool has_warning(const Result& r, const std::string& part) {
  return std::any_of(r.warnings.begin(), r.warnings.end(), [&](const std::string& w) { return w.find(part) != std::string::npos; });
}

}  // namespace

// The law on a 5 x 5 grid (node p = 5 j + i): spurious reactions at four nodes, a layer of the
// 3 x 3 block. The largest |r| of the total's sign switches itself and its 8 neighbours; the budget cuts the layer and
// says so; a constrained node is skipped; a node whose layer is all PD already gives way to the next.
TEST(AdaptiveSwitchingLaw, GreedyGrowthTakesTheLargestSpuriousReactionsUpToTheBudget) {
  const std::size_t N = 5, n = N * N;
  auto layer = [&](std::size_t p, auto&& visit) {
    const long i = static_cast<long>(p % N), j = static_cast<long>(p / N);
    for (long dj = -1; dj <= 1; ++dj)
      for (long di = -1; di <= 1; ++di)
        if ((di || dj) && i + di >= 0 && i + di < 5 && j + dj >= 0 && j + dj < 5) visit(static_cast<std::size_t>((j + dj) * 5 + i + di));
  };
  std::vector<NodeKind> kind(n, NodeKind::fem);
  std::vector<double> r(n, 0.0);
  r[12] = 3.0;   // centre (2, 2)
  r[0] = 2.0;    // corner (0, 0)
  r[4] = -4.0;   // corner (4, 0): against the sign of the total (6), it cancels part of it
  r[24] = 5.0;   // corner (4, 4), constrained: its reaction is a physical one
  std::vector<std::uint8_t> constrained(n, 0), allowed(n, 1);
  constrained[24] = 1;
  auto g = fracture::grow_at_largest_spurious(kind, r, constrained, allowed, 1, 0, layer);
  EXPECT_EQ(g.added, 9u);  // node 12 and its 8 neighbours
  EXPECT_FALSE(g.budget);
  EXPECT_EQ(g.kind[12], NodeKind::pd);
  EXPECT_EQ(g.kind[24], NodeKind::fem);
  EXPECT_EQ(g.kind[0], NodeKind::fem);
  EXPECT_EQ(g.kind[4], NodeKind::fem);
  // Budget 4 PD nodes: the centre first, then its layer in visiting order until the budget.
  g = fracture::grow_at_largest_spurious(kind, r, constrained, allowed, 2, 4, layer);
  EXPECT_EQ(g.added, 4u);
  EXPECT_TRUE(g.budget);
  EXPECT_EQ(std::count(g.kind.begin(), g.kind.end(), NodeKind::pd), 4);
  EXPECT_EQ(g.kind[12], NodeKind::pd);
  // The first's block already PD: the next node (0) and its layer switch.
  kind = fracture::grow_at_largest_spurious(kind, r, constrained, allowed, 1, 0, layer).kind;
  g = fracture::grow_at_largest_spurious(kind, r, constrained, allowed, 1, 0, layer);
  EXPECT_EQ(g.added, 3u);  // node 0 and its neighbours 1 and 5 (6 is in 12's block)
  EXPECT_EQ(g.kind[0], NodeKind::pd);
  EXPECT_EQ(g.kind[5], NodeKind::pd);
  EXPECT_EQ(g.kind[2], NodeKind::fem);
  EXPECT_EQ(g.kind[4], NodeKind::fem);  // never a centre: its sign is against the total
  // A budget already spent: nothing switches, and the growth says why.
  g = fracture::grow_at_largest_spurious(kind, r, constrained, allowed, 1, 9, layer);
  EXPECT_EQ(g.added, 0u);
  EXPECT_TRUE(g.budget);
  // sum_j r_j = sum of the column sums times u.
  const std::vector<double> c{1.0, -2.0, 0.5, 4.0}, u{3.0, 1.0, -2.0, 0.25};
  const auto rr = fracture::spurious_reactions(c, u, 2);
  ASSERT_EQ(rr.size(), 2u);
  EXPECT_DOUBLE_EQ(rr[0], 1.0 * 3.0 - 2.0 * 1.0);
  EXPECT_DOUBLE_EQ(rr[1], 0.5 * -2.0 + 4.0 * 0.25);
}

// The D^2 law on a chain (layer: p - 1 and p + 1): the PD node 1 grows into its neighbours above
// the threshold, through them further, but not into node 5, above the threshold yet cut off by
// node 4 below it; a budget of one more PD node keeps the largest D^2 of the frontier.
TEST(AdaptiveSwitchingLaw, D2RuleGrowsThePdRegionIntoNodesAboveTheThreshold) {
  const std::vector<NodeKind> kind{NodeKind::fem, NodeKind::pd, NodeKind::fem, NodeKind::fem, NodeKind::fem, NodeKind::fem};
  const std::vector<double> d2{1.0, 9.0, 2.5, 3.0, 0.1, 7.0};
  const std::vector<std::uint8_t> allowed(6, 1);
  auto chain = [](std::size_t p, auto&& visit) {
    if (p > 0) visit(p - 1);
    if (p + 1 < 6) visit(p + 1);
  };
  auto g = fracture::grow_above_d2(kind, d2, 2.0, 4.5, allowed, 0, chain);  // lambda D2 = 2, 18, 5, 6, 0.2, 14
  EXPECT_EQ(g.added, 2u);
  EXPECT_FALSE(g.budget);
  EXPECT_EQ(g.kind[2], NodeKind::pd);
  EXPECT_EQ(g.kind[3], NodeKind::pd);
  EXPECT_EQ(g.kind[0], NodeKind::fem);
  EXPECT_EQ(g.kind[5], NodeKind::fem);
  g = fracture::grow_above_d2(kind, d2, 2.0, 4.5, allowed, 2, chain);
  EXPECT_EQ(g.added, 1u);
  EXPECT_TRUE(g.budget);
  EXPECT_EQ(g.kind[2], NodeKind::pd);
  EXPECT_EQ(g.kind[3], NodeKind::fem);
  // Not allowed (the 3D core): the region stops there.
  std::vector<std::uint8_t> no2 = allowed;
  no2[2] = 0;
  EXPECT_EQ(fracture::grow_above_d2(kind, d2, 2.0, 4.5, no2, 0, chain).added, 0u);
}

TEST(AdaptiveSwitchingSpec, TargetMustBePositiveAndPresent) {
  const char* job = "jobs/three_point_bending/coarse.json";
  EXPECT_TRUE(refused_naming(with_switching(job, {{"scheme", "e_r"}, {"e_r_target", 0}}), "/switching/e_r_target"));
  EXPECT_TRUE(refused_naming(with_switching(job, {{"scheme", "e_r"}, {"e_r_target", -1e-2}}), "/switching/e_r_target"));
  EXPECT_TRUE(refused_naming(with_switching(job, {{"scheme", "e_r"}}), "/switching/e_r_target"));
  EXPECT_TRUE(refused_naming(with_switching(job, {{"scheme", "d2"}}), "/switching/d2_threshold"));
  EXPECT_TRUE(refused_naming(with_switching(job, {{"scheme", "d2"}, {"d2_threshold", 0}}), "/switching/d2_threshold"));
  EXPECT_TRUE(refused_naming(with_switching(job, {{"scheme", "e_r"}, {"e_r_target", 1e-2}, {"max_pd_nodes", -5}}), "/switching/max_pd_nodes"));
  EXPECT_TRUE(refused_naming(with_switching(job, {{"scheme", "scheme3"}}), "/switching/scheme"));
  EXPECT_TRUE(refused_naming(with_switching("tests/specs/brokenshire_tiny.json", {{"scheme", "e_r"}, {"e_r_target", 0}}),
                             "/switching/e_r_target"));
  // Accepted: the keys of the schemes, and a scheme 1 run that carries an (unused) target.
  EXPECT_TRUE(parse_spec(with_switching(job, {{"scheme", "e_r"}, {"e_r_target", 1e-2}, {"max_pd_nodes", 400}, {"centres", 2}})));
  EXPECT_TRUE(parse_spec(with_switching(job, {{"scheme", "scheme1"}, {"e_r_target", 1e-2}})));
  EXPECT_TRUE(parse_spec(with_switching(job, {{"scheme", "d2"}, {"d2_threshold", 1e-3}, {"post_scheme1", false}})));
}

// The coarse CI run (first growth from the pre-crack) with a target below the seed's e_r and a
// budget a little above the seed: the growth fills the budget exactly (the last layer cut there),
// never passes it by itself, stops only there, and the result says so.
TEST(AdaptiveSwitching, BudgetStopsTheGrowthAndSaysSo) {
  const Result base = run_or_fail(parse_or_fail(load_json("jobs/three_point_bending/coarse.json")));
  long long seed_pd = 0;
  for (const auto& h : base.history)
    if (h["pd_nodes"].get<long long>() > 0) {
      seed_pd = h["pd_nodes"].get<long long>();
      break;
    }
  ASSERT_GT(seed_pd, 0);
  const long long budget = seed_pd + 25;
  const Result r = run_or_fail(parse_or_fail(
      with_switching("jobs/three_point_bending/coarse.json", {{"scheme", "e_r"}, {"e_r_target", 1e-4}, {"max_pd_nodes", budget}})));
  ASSERT_TRUE(has_warning(r, "switching.max_pd_nodes (" + std::to_string(budget) + ") stopped"));
  int at_budget = 0, unmet = 0;
  for (const auto& h : r.history) {
    if (h["pd_nodes"].get<long long>() == 0) {
      EXPECT_TRUE(h["target_met"].get<bool>()) << "pure FEM at step " << h["step"];  // e_r at rounding
      continue;
    }
    const long long pd = h["pd_nodes"].get<long long>();
    if (!h["target_met"].get<bool>()) {
      ++unmet;
      EXPECT_GE(pd, budget) << "growth stopped below the budget at step " << h["step"];
    }
    // Steps without breaks: only the adaptive law switched, so the budget holds.
    if (h["broken_bonds"].get<long long>() == 0) {
      EXPECT_LE(pd, budget) << "step " << h["step"];
    }
    at_budget += pd == budget ? 1 : 0;
    EXPECT_EQ(h["e_r"]["adaptive"].get<double>() > 1e-4, !h["target_met"].get<bool>()) << "step " << h["step"];
  }
  EXPECT_GT(unmet, 0);
  EXPECT_GT(at_budget, 0);
  EXPECT_EQ(r.extra["switching"]["budget_steps"].get<int>(), unmet);
  std::printf("e_r budget: seed %lld PD nodes, budget %lld, %d coupled steps at the budget, %d with the target unmet; warning: %s\n",
              seed_pd, budget, at_budget, unmet, r.warnings.front().c_str());
}

// fracture.update "woodbury" (forced for every change), "gmres" and "refactorize" with the e_r
// scheme growing the typing at several loads: the same bond state, typing and re-solves at every
// step, the reactions and e_r equal to the solver's rounding.
TEST(AdaptiveSwitching, EveryUpdateStrategyGivesTheSameBondStates) {
  auto with = [](const char* mode) {
    auto doc = with_switching("jobs/three_point_bending/coarse.json", {{"scheme", "e_r"}, {"e_r_target", 5e-3}});
    doc["fracture"]["update"] = mode;
    doc["fracture"]["update_new_rows"] = 4000;
    doc["fracture"]["update_rank"] = 4000;
    return run_or_fail(parse_or_fail(doc));
  };
  const Result w = with("woodbury"), g = with("gmres"), f = with("refactorize");
  EXPECT_GT(w.extra["switching"]["adaptive_solves"].get<long long>(), 3);
  EXPECT_GT(w.extra["solver"]["woodbury_solves"].get<int>(), 5);
  EXPECT_GT(g.extra["solver"]["gmres_solves"].get<int>(), 0);
  for (const Result* x : {&w, &g}) {
    const double worst = ccmpd::testing::expect_same_load_path(*x, f, {"F_A", "F_B", "F_C", "F_C_scheme2"}, 1e-9);
    for (std::size_t k = 0; k < f.history.size() && k < x->history.size(); ++k) {
      const auto &a = x->history[k], &b = f.history[k];
      ASSERT_EQ(a["adaptive_solves"], b["adaptive_solves"]) << "step " << k + 1;
      ASSERT_EQ(a["target_met"], b["target_met"]) << "step " << k + 1;
      ASSERT_EQ(a["pd_nodes_scheme1"], b["pd_nodes_scheme1"]) << "step " << k + 1;
      EXPECT_NEAR(a["e_r"]["adaptive"].get<double>(), b["e_r"]["adaptive"].get<double>(), 1e-9);
      EXPECT_NEAR(a["e_r"]["scheme1"].get<double>(), b["e_r"]["scheme1"].get<double>(), 1e-9);
    }
    EXPECT_EQ(x->node_kind, f.node_kind);
    std::printf("e_r scheme, %s against refactorize: worst relative reaction difference %.2e, %lld adaptive re-solves\n",
                x->extra["solver"]["update"].get<std::string>().c_str(), worst, x->extra["switching"]["adaptive_solves"].get<long long>());
  }
}

// D^2 rule on the coarse CI run: at every snapshot of a coupled step no FEM node next to a PD node
// (one grid step) has D^2(u) (the snapshot's own field, of the run's typing and displacement)
// above the threshold, and the rule made nodes PD that scheme 1 would have left FEM.
TEST(AdaptiveSwitching, D2SchemeLeavesNoFemNodeAboveTheThresholdAtTheInterface) {
  const double threshold = 2e-4;
  const Result r = run_or_fail(
      parse_or_fail(with_switching("jobs/three_point_bending/coarse.json", {{"scheme", "d2"}, {"d2_threshold", threshold}})));
  const long nx = std::lround(20.0 / r.dx) + 1, ny = std::lround(8.0 / r.dx) + 1;
  ASSERT_EQ(static_cast<std::size_t>(nx * ny), r.node_kind.size());
  int checked = 0;
  std::size_t interface_fem = 0;
  for (const auto& snap : r.snapshots) {
    const auto& h = r.history[static_cast<std::size_t>(snap.step - 1)];
    if (h["pd_nodes"].get<long long>() == 0) continue;
    ++checked;
    for (long p = 0; p < nx * ny; ++p) {
      if (snap.node_kind[static_cast<std::size_t>(p)] != 0) continue;
      bool next_to_pd = false;
      for (long dj = -1; dj <= 1; ++dj)
        for (long di = -1; di <= 1; ++di) {
          const long i = p % nx + di, j = p / nx + dj;
          if (i >= 0 && i < nx && j >= 0 && j < ny && snap.node_kind[static_cast<std::size_t>(j * nx + i)] == 1) next_to_pd = true;
        }
      if (!next_to_pd) continue;
      ++interface_fem;
      EXPECT_LE(snap.d2[static_cast<std::size_t>(p)], threshold * (1 + 1e-9)) << "FEM node " << p << " at step " << snap.step;
    }
  }
  EXPECT_GT(checked, 0);
  EXPECT_GT(interface_fem, 0u);
  const auto& last = r.history.back();
  EXPECT_GT(last["pd_nodes"].get<long long>(), last["pd_nodes_scheme1"].get<long long>());
  EXPECT_TRUE(last["e_r"].contains("d2"));
  EXPECT_FALSE(last.contains("target_met"));
  std::printf("d2 scheme (threshold %g): PD nodes %lld (scheme 1 typing %lld), %lld adaptive re-solves, e_r d2 %.3e, scheme 1 %.3e, "
              "scheme 2 %.3e\n",
              threshold, last["pd_nodes"].get<long long>(), last["pd_nodes_scheme1"].get<long long>(),
              r.extra["switching"]["adaptive_solves"].get<long long>(), last["e_r"]["d2"].get<double>(), last["e_r"]["scheme1"].get<double>(),
              last["e_r"]["scheme2"].get<double>());
}

// 3D: the tiny Brokenshire model (seeds, breaks and switches in a few seconds; max_events 20 so
// that the crack grows) with the e_r scheme and a budget of about twice the seed: the growth runs
// (re-solves), the loaded corner keeps its reaction (F_A < 0: the load still enters), where the
// target is met e_r is at most the target, and where it is not the budget stopped the growth.
TEST(AdaptiveSwitching, BrokenshireTinyRunsTheErScheme) {
  const double target = 1e-2;
  const long long budget = 200;
  auto doc = with_switching("tests/specs/brokenshire_tiny.json", {{"scheme", "e_r"}, {"e_r_target", target}, {"centres", 4}, {"max_pd_nodes", budget}});
  doc["fracture"]["max_events"] = 20;
  const Result r = run_or_fail(parse_or_fail(doc));
  int coupled = 0, met = 0;
  for (const auto& h : r.history) {
    ASSERT_TRUE(h["e_r"].contains("adaptive"));
    EXPECT_LT(h["F_A"].get<double>(), 0.0) << "step " << h["step"];
    if (h["pd_nodes"].get<long long>() == 0) continue;
    ++coupled;
    if (h["target_met"].get<bool>()) {
      ++met;
      EXPECT_LE(h["e_r"]["adaptive"].get<double>(), target) << "step " << h["step"];
    } else {
      EXPECT_GE(h["pd_nodes"].get<long long>(), budget) << "step " << h["step"];
    }
  }
  ASSERT_GT(coupled, 0);
  EXPECT_GT(r.extra["switching"]["adaptive_solves"].get<long long>(), 0);
  const auto& last = r.history.back();
  std::printf("brokenshire tiny, e_r target %g, budget %lld: met at %d of %d coupled steps, %lld adaptive re-solves, last e_r adaptive %.3e "
              "(scheme 1 %.3e, scheme 2 %.3e), PD nodes %lld (scheme 1 %lld)%s%s\n",
              target, budget, met, coupled, r.extra["switching"]["adaptive_solves"].get<long long>(), last["e_r"]["adaptive"].get<double>(),
              last["e_r"]["scheme1"].get<double>(), last["e_r"]["scheme2"].get<double>(), last["pd_nodes"].get<long long>(),
              last["pd_nodes_scheme1"].get<long long>(), r.warnings.empty() ? "" : "; ", r.warnings.empty() ? "" : r.warnings.front().c_str());
}

// The coarse run through the depth with "e_r" at 1e-2 against the scheme 1 run: e_r of the run's
// own typing at most the target wherever target_met, the target met at >= 95 % of the coupled
// steps, and the fracture the same within a few per cent: peak load and the crack tip at the end
// (growing the PD region away from the crack leaves the bonds that break, and the FEM stiffness
// they see, nearly unchanged). About two runs of the job (heavy: Release).
TEST(AdaptiveSwitchingThroughDepth, ErTargetIsMetAndTheCrackFollowsScheme1) {
  const double target = 1e-2;
  const Result s1 = run_or_fail(parse_or_fail(load_json("jobs/three_point_bending/coarse_through_depth.json")));
  const Result a = run_or_fail(parse_or_fail(load_json("jobs/three_point_bending/coarse_through_depth_e_r.json")));
  ASSERT_EQ(a.extra["switching"]["e_r_target"].get<double>(), target);
  int coupled = 0, met = 0;
  double peak_a = 0, peak_1 = 0, sum_er = 0, max_er = 0;
  for (const auto& h : a.history) {
    peak_a = std::max(peak_a, -h["F_C"].get<double>());
    if (h["pd_nodes"].get<long long>() == 0) continue;
    ++coupled;
    const double er = h["e_r"]["adaptive"].get<double>();
    sum_er += er;
    max_er = std::max(max_er, er);
    if (h["target_met"].get<bool>()) {
      ++met;
      EXPECT_LE(er, target) << "step " << h["step"];
    }
  }
  for (const auto& h : s1.history) peak_1 = std::max(peak_1, -h["F_C"].get<double>());
  ASSERT_GT(coupled, 10);
  EXPECT_GE(met, 0.95 * coupled);
  EXPECT_NEAR(peak_a, peak_1, 0.03 * peak_1);
  ASSERT_EQ(a.history.size(), s1.history.size());
  const double span = 20.0, depth = 8.0;
  // The path: the tip's x at every step within 5 % of the span of scheme 1's (both run straight up).
  for (std::size_t k = 0; k < a.history.size(); ++k)
    EXPECT_NEAR(a.history[k]["crack_tip"][0].get<double>(), s1.history[k]["crack_tip"][0].get<double>(), 0.05 * span) << "step " << k + 1;
  const auto &la = a.history.back(), &l1 = s1.history.back();
  // The length: the same broken bonds within 5 %, the final tip height within 10 % of the depth
  // (scheme 1's last half metre grows at steps 46-51, where its own e_r is about 1 and F_C changes
  // sign: the coupling error, not the fracture, dominates there; docs/adaptive_switching.md).
  EXPECT_NEAR(la["crack_tip"][1].get<double>(), l1["crack_tip"][1].get<double>(), 0.10 * depth);
  EXPECT_NEAR(la["broken_bonds"].get<double>(), l1["broken_bonds"].get<double>(), 0.05 * l1["broken_bonds"].get<double>());
  std::printf("through depth, e_r target %g: met at %d of %d coupled steps, mean e_r %.3e, max %.3e; PD nodes %lld (scheme 1 run %lld); "
              "%lld adaptive re-solves; peak -F_C %.1f kN (scheme 1 %.1f); crack tip (%.3f, %.3f) (scheme 1 (%.3f, %.3f)); broken %lld "
              "(%lld); %.1f s (scheme 1 %.1f s)\n",
              target, met, coupled, sum_er / coupled, max_er, la["pd_nodes"].get<long long>(), l1["pd_nodes"].get<long long>(),
              a.extra["switching"]["adaptive_solves"].get<long long>(), peak_a / 1e3, peak_1 / 1e3, la["crack_tip"][0].get<double>(),
              la["crack_tip"][1].get<double>(), l1["crack_tip"][0].get<double>(), l1["crack_tip"][1].get<double>(),
              la["broken_bonds"].get<long long>(), l1["broken_bonds"].get<long long>(), a.timings.total_s, s1.timings.total_s);
}
