// Scene three_point_bending, coarse (dx = 0.2 m): pure-FEM equilibrium, crack growth from the
// pre-crack, reactions against the nodal sums, switching only near broken bonds.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include <unistd.h>

#include <cstdio>
#include <filesystem>

#include "io/result_file.hpp"
#include "test_support.hpp"
#include "scenes/three_point_bending.hpp"

using namespace ccmpd;
using ccmpd::io::read_hdf5_doubles;

namespace {
const Result& coarse_result() {
  static const Result r = [] {
    const auto spec = ccmpd::testing::parse_or_fail(ccmpd::testing::load_json("jobs/three_point_bending/coarse.json"));
    return ccmpd::testing::run_or_fail(spec);
  }();
  return r;
}
}  // namespace

TEST(ThreePointBending, PureFemStepsAreInBalance) {
  const Result& r = coarse_result();
  int fem_steps = 0;
  for (const auto& h : r.history) {
    if (h["pd_nodes"].get<int>() != 0) break;
    ++fem_steps;
    EXPECT_LT(h["e_r"]["scheme1"].get<double>(), 1e-12) << "step " << h["step"];
    EXPECT_LT(h["e_r"]["scheme2"].get<double>(), 1e-12);
  }
  EXPECT_GT(fem_steps, 5);
  // Once PD nodes are in, the coupling is out of balance (section 5.1): clearly above rounding.
  EXPECT_GT(r.history.back()["e_r"]["scheme1"].get<double>(), 1e-6);
}

TEST(ThreePointBending, CrackGrowsUpwardFromThePrecrack) {
  const Result& r = coarse_result();
  ASSERT_TRUE(r.extra["growth_start_step"].is_number());
  const int start = r.extra["growth_start_step"].get<int>();
  double y_prev = 0;
  for (const auto& h : r.history) {
    const double y = h["crack_tip"][1].get<double>(), x = h["crack_tip"][0].get<double>();
    EXPECT_GE(y, y_prev);
    y_prev = y;
    if (h["step"].get<int>() < start) {
      EXPECT_EQ(h["broken_bonds"].get<int>(), 0);
      EXPECT_DOUBLE_EQ(y, 1.0);
    } else {
      EXPECT_GT(h["broken_bonds"].get<int>(), 0);
      EXPECT_LT(std::fabs(x - 10.1), 2 * r.horizon);  // straight up from the pre-crack
    }
  }
  EXPECT_GT(y_prev, 1.0 + 0.1);
  // Before growth the response is linear: F_C / u_C is the same at every pure-FEM step.
  const auto& h1 = r.history.front();
  const auto& h5 = r.history[4];
  EXPECT_NEAR(h5["F_C"].get<double>() / h5["load"].get<double>(), h1["F_C"].get<double>() / h1["load"].get<double>(),
              1e-9 * std::fabs(h1["F_C"].get<double>() / h1["load"].get<double>()));
}

TEST(ThreePointBending, ReactionsBalanceWithinTheOutOfBalance) {
  const Result& r = coarse_result();
  const auto& h = r.history.back();
  const double FA = h["F_A"].get<double>(), FB = h["F_B"].get<double>(), FC = h["F_C"].get<double>();
  const double er = h["e_r"]["scheme1"].get<double>();
  EXPECT_LE(std::fabs(FA + FB + FC), er * (std::fabs(FA) + std::fabs(FB) + std::fabs(FC)) * (1 + 1e-12));
  // Free nodes carry no force (the solve's residual): the nodal sums equal the support sums.
  EXPECT_NEAR(r.sum_F[1], FA + FB + FC, 1e-9 * r.sum_abs_F[1]);
  EXPECT_NEAR(r.sum_F[0], h["F_A_x"].get<double>(), 1e-9 * r.sum_abs_F[1]);
  EXPECT_GT(FA, 0.0);
  EXPECT_GT(FB, 0.0);
  EXPECT_LT(FC, 0.0);
}

TEST(ThreePointBending, SwitchingAddsPdNodesOnlyNearBrokenBonds) {
  const Result& r = coarse_result();
  ASSERT_FALSE(r.snapshots.empty());
  const auto& snap = r.snapshots.back();
  const auto& before = r.snapshots.front();  // step 10: pure FEM, only the pre-crack cuts bonds
  ASSERT_LT(before.step, r.extra["growth_start_step"].get<int>());
  const double delta = r.horizon, dx = r.dx, xc = 10.1, a0 = 1.0, seed = 0.6;
  const std::size_t n = r.node_kind.size();
  std::size_t outside_seed = 0;
  for (std::size_t p = 0; p < n; ++p) {
    if (r.node_kind[p] != 1) continue;
    const double x = r.coordinates[2 * p], y = r.coordinates[2 * p + 1];
    if (std::hypot(x - xc, y - a0) <= seed + 1e-9) continue;
    ++outside_seed;
    // A PD node whose damage grew since the pre-crack (a broken bond) within one horizon (cells meeting the disk).
    bool near = false;
    for (std::size_t q = 0; q < n && !near; ++q) {
      const double xq = r.coordinates[2 * q], yq = r.coordinates[2 * q + 1];
      near = snap.damage[q] > before.damage[q] + 1e-12 && r.node_kind[q] == 1 && std::hypot(x - xq, y - yq) <= delta + dx;
    }
    EXPECT_TRUE(near) << "PD node at (" << x << ", " << y << ") has no broken bond within delta";
  }
  EXPECT_GT(outside_seed, 0u);  // the crack left the seed: switching happened
  // Report (not assert): scheme 2 against scheme 1 (figure 19).
  int below = 0, total = 0;
  for (const auto& h : r.history) {
    if (h["pd_nodes"].get<int>() == 0) continue;
    ++total;
    below += h["e_r"]["scheme2"].get<double>() <= h["e_r"]["scheme1"].get<double>() ? 1 : 0;
  }
  std::cout << "[ report ] scheme 2 <= scheme 1 at " << below << " of " << total << " coupled steps; last e_r: scheme1 "
            << r.history.back()["e_r"]["scheme1"] << ", scheme2 " << r.history.back()["e_r"]["scheme2"] << "\n";
}

TEST(ThreePointBending, RunFileHoldsHistoryAndFields) {
  const Result& r = coarse_result();
  const auto spec = ccmpd::testing::parse_or_fail(ccmpd::testing::load_json("jobs/three_point_bending/coarse.json"));
  const std::string dir = std::filesystem::temp_directory_path() / ("ccmpd_tpb_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  ASSERT_TRUE(io::write_result_file(dir + "/result.h5", r, spec));
  std::vector<std::size_t> shape;
  auto er = read_hdf5_doubles(dir + "/result.h5", "/history/e_r.scheme1", &shape);
  ASSERT_TRUE(er);
  ASSERT_EQ(er->size(), r.history.size());
  EXPECT_EQ((*er)[20], r.history[20]["e_r"]["scheme1"].get<double>());
  auto tip = read_hdf5_doubles(dir + "/result.h5", "/history/crack_tip", &shape);
  ASSERT_TRUE(tip);
  EXPECT_EQ(shape, (std::vector<std::size_t>{r.history.size(), 2}));
  const auto& snap = r.snapshots.back();
  char name[64];
  std::snprintf(name, sizeof name, "/steps/%06d/damage", snap.step);
  auto dmg = read_hdf5_doubles(dir + "/result.h5", name);
  ASSERT_TRUE(dmg);
  ASSERT_EQ(dmg->size(), snap.damage.size());
  EXPECT_EQ(*dmg, snap.damage);
  std::snprintf(name, sizeof name, "/steps/%06d/displacement", snap.step);
  auto u = read_hdf5_doubles(dir + "/result.h5", name, &shape);
  ASSERT_TRUE(u);
  EXPECT_EQ(shape, (std::vector<std::size_t>{snap.damage.size(), 3}));
  EXPECT_EQ((*u)[3 * 7 + 1], snap.displacement[2 * 7 + 1]);
  EXPECT_TRUE(std::filesystem::exists(dir + "/result.xdmf"));
  // The reader: every snapshot step listed with its fields (scheme 2 ran: its typing too), and
  // read_field returns the Result's arrays.
  const std::string h5 = dir + "/result.h5";
  auto idx = io::read_field_index(h5);
  ASSERT_TRUE(idx) << format_errors(idx.errors());
  EXPECT_EQ(idx->dim, 2);
  EXPECT_EQ(idx->nodes, r.node_kind.size());
  EXPECT_EQ(idx->cells, r.cells.size() / 4);
  ASSERT_EQ(idx->steps.size(), r.snapshots.size());
  for (std::size_t k = 0; k < r.snapshots.size(); ++k) {
    const auto& s = r.snapshots[k];
    EXPECT_EQ(idx->steps[k].step, s.step);
    EXPECT_EQ(idx->steps[k].load, s.load);
    EXPECT_EQ(idx->steps[k].fields, (std::vector<std::string>{"D2", "damage", "displacement", "node_type", "node_type_scheme2"}));
    ASSERT_EQ(s.node_kind_scheme2.size(), s.node_kind.size()) << "scheme 2 runs by default";
    auto k2 = io::read_field(h5, "node_type_scheme2", s.step);
    ASSERT_TRUE(k2);
    EXPECT_EQ(k2->data, std::vector<double>(s.node_kind_scheme2.begin(), s.node_kind_scheme2.end()));
    auto d2 = io::read_field(h5, "D2", s.step);
    ASSERT_TRUE(d2);
    EXPECT_EQ(d2->data, s.d2);
  }
  // Scheme 2 is scheme 1 widened to 2 delta: it keeps every PD node of the run's typing, and more.
  const auto& last = r.snapshots.back();
  std::size_t pd1 = 0, pd2 = 0;
  for (std::size_t p = 0; p < last.node_kind.size(); ++p) {
    EXPECT_TRUE(last.node_kind[p] == 0 || last.node_kind_scheme2[p] == 1) << "node " << p;
    pd1 += last.node_kind[p];
    pd2 += last.node_kind_scheme2[p];
  }
  EXPECT_GT(pd2, pd1);
  for (const auto& h : r.history)
    if (h["step"].get<int>() == last.step) {
      EXPECT_EQ(static_cast<double>(pd2), h["pd_nodes_scheme2"].get<double>());
    }
  auto cells = io::read_field(h5, "cells");
  ASSERT_TRUE(cells);
  EXPECT_EQ(cells->data, std::vector<double>(r.cells.begin(), r.cells.end()));
  auto coords = io::read_field(h5, "coordinates");
  ASSERT_TRUE(coords);
  EXPECT_EQ(coords->data, r.coordinates);
  auto e2 = io::read_field(h5, "history/e_r.scheme2");
  ASSERT_TRUE(e2);
  EXPECT_EQ(e2->data.back(), r.history.back()["e_r"]["scheme2"].get<double>());
  auto unknown = io::read_field(h5, "damage", last.step + 1);
  ASSERT_FALSE(unknown);
  EXPECT_NE(unknown.errors().front().reason.find("no step " + std::to_string(last.step + 1)), std::string::npos);
  std::filesystem::remove_all(dir);
}

// fracture.update "woodbury" (forced for every change: at this size the measured costs would pick a
// refactorization) against a fresh assembly and factorization for every change: the same bond
// state at every step, the same reactions to rounding.
TEST(ThreePointBending, WoodburyUpdateMatchesRefactorization) {
  auto with = [](const char* mode) {
    auto doc = ccmpd::testing::load_json("jobs/three_point_bending/coarse.json");
    doc["fracture"]["update"] = mode;
    doc["fracture"]["update_new_rows"] = 4000;
    doc["fracture"]["update_rank"] = 4000;
    return ccmpd::testing::run_or_fail(ccmpd::testing::parse_or_fail(doc));
  };
  const Result w = with("woodbury"), f = with("refactorize");
  EXPECT_GT(w.extra["solver"]["woodbury_solves"].get<int>(), 5);
  EXPECT_GT(w.extra["solver"]["woodbury_columns"].get<long long>(), 100);
  EXPECT_EQ(f.extra["solver"]["woodbury_solves"].get<int>(), 0);
  EXPECT_LT(w.extra["solver"]["factorizations"].get<int>(), f.extra["solver"]["factorizations"].get<int>() / 4);
  ASSERT_EQ(w.history.size(), f.history.size());
  ASSERT_GT(f.extra["broken_bonds"].get<long long>(), 5);
  for (std::size_t k = 0; k < w.history.size(); ++k) {
    const auto &a = w.history[k], &b = f.history[k];
    ASSERT_EQ(a["broken_bonds"], b["broken_bonds"]) << "step " << k + 1;
    ASSERT_EQ(a["pd_nodes"], b["pd_nodes"]);
    for (const char* key : {"F_A", "F_B", "F_C", "F_C_scheme2"}) {
      const double x = a[key].get<double>(), y = b[key].get<double>();
      EXPECT_NEAR(x, y, 1e-10 * std::fabs(y)) << key << " at step " << k + 1;
    }
    EXPECT_NEAR(a["e_r"]["scheme1"].get<double>(), b["e_r"]["scheme1"].get<double>(), 1e-9);
  }
  EXPECT_LT(w.extra["solver"]["worst_residual"].get<double>(), 1e-12);
}

// The iterative backend in 2D (one driver, one set of backends for both crack scenes): BiCGSTAB +
// ILUT on the coarse run follows the direct run's load path (the same bonds break at the same
// steps) with reactions equal to a bound set by the solver tolerance: the stop is
// ||K x - b|| <= tol ||b||, so x and F = K x are off by at most cond(K) tol (bound 1e4 tol).
TEST(ThreePointBending, IterativeBackendFollowsTheDirectRun) {
  auto doc = ccmpd::testing::load_json("jobs/three_point_bending/coarse.json");
  doc["solver"] = {{"type", "iterative"}, {"preconditioner", "ilut"}, {"tolerance", 1e-12}};
  doc["fracture"]["update"] = "refactorize";
  const Result it = ccmpd::testing::run_or_fail(ccmpd::testing::parse_or_fail(doc));
  const Result& d = coarse_result();
  ASSERT_EQ(it.history.size(), d.history.size());
  for (std::size_t k = 0; k < d.history.size(); ++k) {
    const auto &a = d.history[k], &b = it.history[k];
    ASSERT_EQ(a["broken_bonds"], b["broken_bonds"]) << "step " << k + 1;
    ASSERT_EQ(a["pd_nodes"], b["pd_nodes"]) << "step " << k + 1;
    EXPECT_NEAR(b["F_C"].get<double>(), a["F_C"].get<double>(), 1e-8 * std::fabs(a["F_C"].get<double>())) << "step " << k + 1;
    ASSERT_TRUE(b.contains("iterations"));
    EXPECT_LE(b["residual"].get<double>(), 1e-11);
  }
  EXPECT_EQ(it.extra["solver"]["factorizations"].get<int>(), 0);
  EXPECT_GT(it.extra["solver"]["iterations"].get<long long>(), 0);
}

// A run that fracture.max_events stops keeps its last state as the last snapshot.
TEST(ThreePointBending, MaxEventsStopWritesLastSnapshot) {
  auto doc = ccmpd::testing::load_json("jobs/three_point_bending/coarse.json");
  doc["fracture"]["max_events"] = 1;
  doc["snapshots"] = {{"every", 0}, {"steps", {1}}};
  const Result r = ccmpd::testing::run_or_fail(ccmpd::testing::parse_or_fail(doc));
  ASSERT_FALSE(r.warnings.empty());
  ASSERT_EQ(r.snapshots.size(), 2u);
  EXPECT_EQ(r.snapshots.back().step, r.history.back()["step"].get<int>());
  EXPECT_LT(r.history.back()["step"].get<int>(), 41);
}
