// The e_r trade-off of crack runs: the figures after cracking computed once for the job summary
// (crack_figures, summarise_result), the study report's after_cracking and trade_off sections (from
// the summary, or from the stored history of an older result), and the CSV columns.
#include <gtest/gtest.h>

#include <sstream>
#include <string>
#include <vector>

#include "jobs/attempt.hpp"
#include "studies/crack_figures.hpp"
#include "studies/report.hpp"

using namespace ccmpd::server;
using nlohmann::json;

namespace {

// A scheme 1 run of six steps whose first bonds break at step 4: e_r per typing and the PD node
// counts per step, as the driver records them.
const std::vector<double> kS1 = {0.01, 0.02, 0.03, 0.2, 0.4, 0.3};
const std::vector<double> kS2 = {0.005, 0.01, 0.02, 0.05, 0.1, 0.06};
const std::vector<int> kBroken = {0, 0, 0, 3, 5, 8};
const std::vector<int> kPd = {0, 40, 40, 52, 60, 71};
const std::vector<int> kPd2 = {0, 90, 90, 120, 133, 150};

json scheme1_result(bool with_growth_start = true) {
  json h = json::array();
  for (std::size_t i = 0; i < kS1.size(); ++i)
    h.push_back({{"step", i + 1}, {"broken_bonds", kBroken[i]}, {"pd_nodes", kPd[i]}, {"pd_nodes_scheme2", kPd2[i]},
                 {"e_r", {{"scheme1", kS1[i]}, {"scheme2", kS2[i]}}}});
  json r = {{"scene", "three_point_bending"}, {"e_r", {1.0, 0.2}}, {"pd_nodes", kPd.back()}, {"history", h},
            {"switching", {{"scheme", "scheme1"}}}};
  if (with_growth_start) r["growth_start_step"] = 4;
  return r;
}

// An "e_r" run (target 1e-2) of five steps, first break at step 3; the run's typing is "adaptive",
// with the scheme 1 and scheme 2 post-processing beside it.
json adaptive_result() {
  const double ad[] = {0.009, 0.009, 0.008, 0.006, 0.01};
  const double s1[] = {0.009, 0.009, 0.3, 0.5, 0.45};
  const int pd[] = {40, 40, 80, 150, 210}, pd1[] = {40, 40, 52, 60, 71};
  json h = json::array();
  for (int i = 0; i < 5; ++i)
    h.push_back({{"step", i + 1}, {"broken_bonds", i >= 2 ? 4 * i : 0}, {"pd_nodes", pd[i]}, {"pd_nodes_scheme1", pd1[i]},
                 {"pd_nodes_scheme2", 2 * pd1[i]}, {"adaptive_solves", i}, {"target_met", ad[i] <= 1e-2},
                 {"e_r", {{"adaptive", ad[i]}, {"scheme1", s1[i]}, {"scheme2", s1[i] / 4}}}});
  return {{"scene", "three_point_bending"}, {"history", h}, {"growth_start_step", 3}, {"pd_nodes", 210},
          {"switching", {{"scheme", "e_r"}, {"e_r_target", 1e-2}, {"centres", 1}, {"max_pd_nodes", 0}, {"post_scheme1", true},
                         {"adaptive_solves", 10}, {"coupled_steps", 5}, {"budget_steps", 0}, {"target_met_steps", 5}}}};
}

double mean_from(const std::vector<double>& v, std::size_t first) {
  double s = 0;
  for (std::size_t i = first; i < v.size(); ++i) s += v[i];
  return s / static_cast<double>(v.size() - first);
}

StudyPointRow point(int i, const json& values, const json& result, const json& summary, double wall_s) {
  StudyPointRow p;
  p.point = i;
  p.values = values;
  p.job.id = 20 + i;
  p.job.status = JobStatus::succeeded;
  ResultRow r;
  r.job_id = p.job.id;
  r.result = result;
  r.summary = summary;
  r.stats.wall_s = wall_s;
  p.result = r;
  return p;
}

StudyRow switching_study() {
  StudyRow s;
  s.id = 5;
  s.mode = "zip";
  s.doc = {{"name", "switching"}, {"sweep", {{"/switching/scheme", json::array()}, {"/switching/e_r_target", json::array()}}}};
  return s;
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

std::vector<std::string> cells(const std::string& line) {
  std::vector<std::string> out;
  std::string cell;
  std::istringstream in(line);
  while (std::getline(in, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.push_back("");
  return out;
}

}  // namespace

TEST(CrackFigures, MeanAndMaxFromTheFirstBrokenBondPerTyping) {
  const json f = crack_figures(scheme1_result());
  ASSERT_TRUE(f.is_object()) << f.dump();
  EXPECT_EQ(f["scheme"], "scheme1");
  EXPECT_EQ(f["typing"], "scheme1");
  EXPECT_EQ(f["from_step"], 4);
  EXPECT_EQ(f["steps"], 3);
  const json& s1 = f["typings"]["scheme1"];
  EXPECT_DOUBLE_EQ(s1["mean"].get<double>(), mean_from(kS1, 3));
  EXPECT_DOUBLE_EQ(s1["max"].get<double>(), 0.4);
  EXPECT_EQ(s1["max_step"], 5);
  EXPECT_EQ(s1["steps"], 3);
  EXPECT_EQ(s1["pd_nodes"], kPd.back());
  const json& s2 = f["typings"]["scheme2"];
  EXPECT_DOUBLE_EQ(s2["mean"].get<double>(), mean_from(kS2, 3));
  EXPECT_DOUBLE_EQ(s2["max"].get<double>(), 0.1);
  EXPECT_EQ(s2["pd_nodes"], kPd2.back());
  EXPECT_FALSE(f.contains("adaptive_solves"));
}

TEST(CrackFigures, FirstBreakFromTheHistoryWhereTheResultLacksIt) {
  EXPECT_EQ(crack_figures(scheme1_result(false))["from_step"], 4);
  // A run whose bonds never broke: nothing after cracking, the PD node counts still there.
  json r = scheme1_result();
  r["growth_start_step"] = nullptr;
  const json f = crack_figures(r);
  EXPECT_TRUE(f["from_step"].is_null());
  EXPECT_EQ(f["steps"], 0);
  EXPECT_TRUE(f["typings"]["scheme1"]["mean"].is_null());
  EXPECT_EQ(f["typings"]["scheme1"]["steps"], 0);
  EXPECT_EQ(f["typings"]["scheme1"]["pd_nodes"], kPd.back());
  // No per-typing e_r in the history (bar1d, plate2d): no figures.
  EXPECT_TRUE(crack_figures(json{{"e_r", {1e-3}}}).is_null());
  EXPECT_TRUE(crack_figures(json{{"history", json::array({{{"step", 1}, {"e_r", 0.1}}})}}).is_null());
}

TEST(CrackFigures, AdaptiveRunsUseTheirOwnTypingAndCounts) {
  const json f = crack_figures(adaptive_result());
  EXPECT_EQ(f["scheme"], "e_r");
  EXPECT_EQ(f["typing"], "adaptive");
  EXPECT_EQ(f["e_r_target"], 1e-2);
  EXPECT_EQ(f["adaptive_solves"], 10);
  EXPECT_EQ(f["target_met_steps"], 5);
  EXPECT_EQ(f["coupled_steps"], 5);
  EXPECT_EQ(f["from_step"], 3);
  EXPECT_DOUBLE_EQ(f["typings"]["adaptive"]["mean"].get<double>(), (0.008 + 0.006 + 0.01) / 3);
  EXPECT_DOUBLE_EQ(f["typings"]["adaptive"]["max"].get<double>(), 0.01);
  EXPECT_EQ(f["typings"]["adaptive"]["max_step"], 5);
  EXPECT_EQ(f["typings"]["adaptive"]["pd_nodes"], 210);   // pd_nodes: the run's typing
  EXPECT_EQ(f["typings"]["scheme1"]["pd_nodes"], 71);     // pd_nodes_scheme1
  EXPECT_EQ(f["typings"]["scheme2"]["pd_nodes"], 142);    // pd_nodes_scheme2
  EXPECT_DOUBLE_EQ(f["typings"]["scheme1"]["max"].get<double>(), 0.5);
  EXPECT_EQ(run_typing_key("d2"), "d2");
  EXPECT_EQ(run_typing_key("scheme1"), "scheme1");
}

TEST(CrackFigures, TheSummaryStoresThemOnce) {
  const json s = summarise_result(adaptive_result());
  ASSERT_TRUE(s.contains("e_r_after_cracking")) << s.dump();
  EXPECT_EQ(s["e_r_after_cracking"], crack_figures(adaptive_result()));
  json plain = {{"scene", "bar1d"}, {"e_r", {5e-4}}};
  EXPECT_FALSE(summarise_result(plain).contains("e_r_after_cracking"));
}

TEST(TradeOffReport, PointsAndTheSchemeReferences) {
  // Point 0: scheme 1 with the summary block; point 1: an "e_r" run stored before the summary had it
  // (its figures come from the stored history); point 2: failed.
  const json s1 = scheme1_result(), ad = adaptive_result();
  std::vector<StudyPointRow> pts = {
      point(0, {{"/switching/scheme", "scheme1"}, {"/switching/e_r_target", nullptr}}, s1, summarise_result(s1), 12.5),
      point(1, {{"/switching/scheme", "e_r"}, {"/switching/e_r_target", 1e-2}}, ad, json{{"e_r", {1.0, 0.01}}}, 30.0),
      point(2, {{"/switching/scheme", "e_r"}, {"/switching/e_r_target", 3e-3}}, json(), json(), 0)};
  pts[2].job.status = JobStatus::failed;
  pts[2].job.error = "killed";
  pts[2].result.reset();
  const json rep = study_report(switching_study(), pts);

  const json& a0 = rep["points"][0]["after_cracking"];
  EXPECT_EQ(a0["source"], "summary");
  EXPECT_EQ(a0["label"], "scheme 1");
  EXPECT_DOUBLE_EQ(a0["e_r_mean"].get<double>(), mean_from(kS1, 3));
  EXPECT_EQ(a0["pd_nodes"], kPd.back());
  EXPECT_DOUBLE_EQ(a0["scheme2"]["e_r_mean"].get<double>(), mean_from(kS2, 3));
  const json& a1 = rep["points"][1]["after_cracking"];
  EXPECT_EQ(a1["source"], "history");
  EXPECT_EQ(a1["label"], "e_r target 0.01");
  EXPECT_EQ(a1["typing"], "adaptive");
  EXPECT_DOUBLE_EQ(a1["e_r_max"].get<double>(), 0.01);
  EXPECT_EQ(a1["pd_nodes"], 210);
  EXPECT_EQ(a1["adaptive_solves"], 10);
  EXPECT_EQ(a1["target_met_steps"], 5);
  EXPECT_EQ(a1["coupled_steps"], 5);
  EXPECT_FALSE(rep["points"][2].contains("after_cracking"));

  ASSERT_TRUE(rep.contains("trade_off"));
  const json& t = rep["trade_off"];
  ASSERT_EQ(t["points"].size(), 2u);  // the succeeded points
  EXPECT_EQ(t["points"][1]["job"], "j21");
  EXPECT_DOUBLE_EQ(t["points"][1]["e_r_mean"].get<double>(), a1["e_r_mean"].get<double>());
  EXPECT_EQ(t["points"][1]["pd_nodes"], 210);
  EXPECT_DOUBLE_EQ(t["points"][1]["wall_s"].get<double>(), 30.0);
  ASSERT_EQ(t["references"].size(), 2u);
  const json& r1 = t["references"][0];
  const json& r2 = t["references"][1];
  EXPECT_EQ(r1["label"], "scheme 1");
  EXPECT_EQ(r1["point"], 0);
  EXPECT_DOUBLE_EQ(r1["e_r_max"].get<double>(), 0.4);
  EXPECT_EQ(r2["label"], "scheme 2");
  EXPECT_EQ(r2["job"], "j20");  // from the scheme 1 run's history
  EXPECT_DOUBLE_EQ(r2["e_r_mean"].get<double>(), mean_from(kS2, 3));
  EXPECT_DOUBLE_EQ(r2["e_r_max"].get<double>(), 0.1);
  EXPECT_EQ(r2["pd_nodes"], kPd2.back());
  EXPECT_DOUBLE_EQ(r2["wall_s"].get<double>(), 12.5);
}

TEST(TradeOffReport, NoSectionWithoutCrackPoints) {
  StudyRow study = switching_study();
  json plain = {{"scene", "bar1d"}, {"e_r", {5e-4}}, {"sum_F", {1e-7}}};
  const json rep = study_report(study, {point(0, {{"/switching/scheme", "scheme1"}}, plain, summarise_result(plain), 1)});
  EXPECT_FALSE(rep.contains("trade_off"));
  EXPECT_FALSE(rep["points"][0].contains("after_cracking"));
  EXPECT_EQ(report_csv(rep).find("e_r_after_cracking_mean"), std::string::npos);
}

TEST(TradeOffReport, CsvColumnsAndReferenceLines) {
  const json s1 = scheme1_result(), ad = adaptive_result();
  std::vector<StudyPointRow> pts = {
      point(0, {{"/switching/scheme", "scheme1"}, {"/switching/e_r_target", nullptr}}, s1, summarise_result(s1), 12.5),
      point(1, {{"/switching/scheme", "e_r"}, {"/switching/e_r_target", 1e-2}}, ad, summarise_result(ad), 30.0)};
  const json rep = study_report(switching_study(), pts);
  const auto lines = lines_of(report_csv(rep));
  ASSERT_EQ(lines.size(), 5u) << report_csv(rep);  // header, 2 points, 2 reference lines
  const auto head = cells(lines[0]);
  auto column = [&](const std::string& name) {
    for (std::size_t i = 0; i < head.size(); ++i)
      if (head[i] == name) return i;
    ADD_FAILURE() << "no column " << name << " in " << lines[0];
    return std::size_t(0);
  };
  // The common columns first (sweep keys in key order), as before; the crack columns after them.
  EXPECT_EQ(lines[0].rfind("point,job,status,/switching/e_r_target,/switching/scheme,horizon,m,dx,nodes,e_r_x,", 0), 0u)
      << lines[0];
  EXPECT_GT(column("switching_scheme"), column("max_rss_kb"));
  const auto p0 = cells(lines[1]), p1 = cells(lines[2]);
  ASSERT_EQ(p0.size(), head.size()) << lines[1];
  ASSERT_EQ(p1.size(), head.size()) << lines[2];
  EXPECT_EQ(p0[column("switching_scheme")], "scheme1");
  EXPECT_EQ(p1[column("switching_scheme")], "e_r");
  EXPECT_DOUBLE_EQ(std::stod(p1[column("e_r_target")]), 1e-2);
  EXPECT_EQ(p0[column("e_r_target")], "");
  EXPECT_EQ(p0[column("growth_start_step")], "4");
  EXPECT_EQ(p0[column("steps_after_cracking")], "3");
  EXPECT_NEAR(std::stod(p0[column("e_r_after_cracking_mean")]), mean_from(kS1, 3), 1e-9);
  EXPECT_NEAR(std::stod(p0[column("e_r_after_cracking_max")]), 0.4, 1e-12);
  EXPECT_EQ(p0[column("pd_nodes_final")], std::to_string(kPd.back()));
  EXPECT_EQ(p1[column("pd_nodes_final")], "210");
  EXPECT_EQ(p1[column("adaptive_solves")], "10");
  EXPECT_EQ(p1[column("target_met_steps")], "5");
  EXPECT_EQ(p1[column("coupled_steps")], "5");
  EXPECT_EQ(p0[column("adaptive_solves")], "");
  EXPECT_NEAR(std::stod(p0[column("e_r_scheme2_mean")]), mean_from(kS2, 3), 1e-9);
  EXPECT_EQ(p0[column("pd_nodes_scheme2")], std::to_string(kPd2.back()));
  EXPECT_EQ(lines[3].rfind("# trade-off reference scheme 1: point 0 (j20), e_r after cracking mean ", 0), 0u) << lines[3];
  EXPECT_EQ(lines[4].rfind("# trade-off reference scheme 2: point 0 (j20)", 0), 0u) << lines[4];
  EXPECT_NE(lines[4].find("pd_nodes " + std::to_string(kPd2.back())), std::string::npos) << lines[4];
}
