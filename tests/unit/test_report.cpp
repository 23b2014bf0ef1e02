// Study reports: the log-log fit, grouping by m, CSV layout.
#include <gtest/gtest.h>

#include <cmath>

#include "studies/report.hpp"

using namespace ccmpd::server;
using nlohmann::json;

namespace {

StudyPointRow point(int i, double dx, double m, double sum_f, const json& values, int dim = 1) {
  StudyPointRow p;
  p.point = i;
  p.values = values;
  p.job.id = 10 + i;
  p.job.status = JobStatus::succeeded;
  ResultRow r;
  r.job_id = p.job.id;
  json f = json::array(), e = json::array();
  for (int c = 0; c < dim; ++c) { f.push_back(sum_f); e.push_back(std::abs(sum_f) / 4e-4); }
  r.summary = {{"horizon", m * dx}, {"m", m}, {"dx", dx}, {"nodes", 31}, {"sum_F", f}, {"e_r", e},
               {"sum_abs_F", json::array({4e-4})}, {"F_analytical", json::array({-2.6e-7})}};
  r.stats.wall_s = 0.1 * (i + 1);
  r.stats.cpu_s = 0.05;
  r.stats.max_rss_kb = 9000;
  p.result = r;
  return p;
}

}  // namespace

TEST(Report, LogLogSlopeOfAPowerLaw) {
  EXPECT_NEAR(loglog_slope({3, 1.5, 0.5}, {2 * 9.0, 2 * 2.25, 2 * 0.25}), 2.0, 1e-12);
  EXPECT_NEAR(loglog_slope({1, 2, 4, 8}, {5, 10, 20, 40}), 1.0, 1e-12);
  EXPECT_TRUE(std::isnan(loglog_slope({1, 1}, {2, 3})));      // one distinct x
  EXPECT_TRUE(std::isnan(loglog_slope({1, 2}, {0.0, 3})));    // log 0
  EXPECT_TRUE(std::isnan(loglog_slope({1}, {1})));
}

TEST(Report, FitsDeltaAtFixedMOnly) {
  StudyRow study;
  study.id = 3;
  study.mode = "zip";
  study.doc = {{"name", "t3"}, {"sweep", {{"/grid/dx", json::array()}, {"/m", json::array()}}}};
  // m-convergence at delta = 3 (no fit: one delta per m) and delta-convergence at m = 3 with
  // sum_F = -c delta^2.
  const double c = 2.5e-8;
  std::vector<StudyPointRow> pts = {
      point(0, 1.0, 3, -c * 9.0, {{"/grid/dx", 1.0}, {"/m", 3}}),
      point(1, 0.5, 6, -2.52e-7, {{"/grid/dx", 0.5}, {"/m", 6}}),
      point(2, 0.25, 12, -2.58e-7, {{"/grid/dx", 0.25}, {"/m", 12}}),
      point(3, 0.5, 3, -c * 2.25, {{"/grid/dx", 0.5}, {"/m", 3}}),
      point(4, 1.0 / 6.0, 3, -c * 0.25, {{"/grid/dx", 1.0 / 6.0}, {"/m", 3}}),
  };
  pts[2].job.status = JobStatus::running;  // an unfinished point is listed but not fitted
  pts[2].result.reset();
  const json report = study_report(study, pts);
  EXPECT_EQ(report["study"], "s3");
  ASSERT_EQ(report["points"].size(), 5u);
  EXPECT_EQ(report["points"][0]["job"], "j10");
  EXPECT_DOUBLE_EQ(report["points"][3]["horizon"].get<double>(), 1.5);
  EXPECT_DOUBLE_EQ(report["points"][4]["wall_s"].get<double>(), 0.5);
  EXPECT_FALSE(report["points"][2].contains("e_r"));
  ASSERT_EQ(report["convergence"].size(), 1u);
  const auto& fit = report["convergence"][0];
  EXPECT_EQ(fit["m"], 3);
  EXPECT_EQ(fit["points"], json::array({0, 3, 4}));
  EXPECT_NEAR(fit["slope"].get<double>(), 2.0, 1e-9);
  EXPECT_EQ(fit["theory"], 2);
  EXPECT_EQ(report["counts"]["succeeded"], 4);
  EXPECT_EQ(report["counts"]["running"], 1);
}

TEST(Report, OtherSweptValuesSeparateTheFits) {
  StudyRow study;
  study.id = 1;
  study.mode = "product";
  study.doc = {{"sweep", {{"/grid/dx", json::array()}, {"/displacement/params/X1", json::array()}}}};
  std::vector<StudyPointRow> pts = {
      point(0, 1.0, 3, -1e-6, {{"/grid/dx", 1.0}, {"/displacement/params/X1", 16}}),
      point(1, 0.5, 3, -2.5e-7, {{"/grid/dx", 0.5}, {"/displacement/params/X1", 16}}),
      point(2, 1.0, 3, -3e-6, {{"/grid/dx", 1.0}, {"/displacement/params/X1", 17}}),
      point(3, 0.5, 3, -1.5e-6, {{"/grid/dx", 0.5}, {"/displacement/params/X1", 17}}),
  };
  const json report = study_report(study, pts);
  ASSERT_EQ(report["convergence"].size(), 2u);
  EXPECT_NEAR(report["convergence"][0]["slope"].get<double>(), 2.0, 1e-9);
  EXPECT_NEAR(report["convergence"][1]["slope"].get<double>(), 1.0, 1e-9);
}

TEST(Report, TwoDimensionalTheoryIsOne) {
  StudyRow study;
  study.id = 9;
  study.mode = "zip";
  study.doc = {{"sweep", {{"/grid/dx", json::array()}}}};
  std::vector<StudyPointRow> pts = {point(0, 0.09375, 8, 1e-3, {{"/grid/dx", 0.09375}}, 2),
                                    point(1, 0.046875, 8, 5e-4, {{"/grid/dx", 0.046875}}, 2)};
  const json report = study_report(study, pts);
  EXPECT_EQ(report["dim"], 2);
  ASSERT_EQ(report["convergence"].size(), 1u);
  EXPECT_EQ(report["convergence"][0]["theory"], 1);
  EXPECT_NEAR(report["convergence"][0]["slope"].get<double>(), 1.0, 1e-9);
  const std::string csv = report_csv(report);
  EXPECT_NE(csv.find("e_r_x,e_r_y"), std::string::npos);
}

TEST(Report, CsvHasOneRowPerPointAndTheFit) {
  StudyRow study;
  study.id = 2;
  study.mode = "zip";
  study.doc = {{"sweep", {{"/grid/dx", json::array()}}}};
  std::vector<StudyPointRow> pts = {point(0, 1.0, 3, -9e-8, {{"/grid/dx", 1.0}}), point(1, 0.5, 3, -2.25e-8, {{"/grid/dx", 0.5}})};
  pts[1].job.status = JobStatus::failed;
  pts[1].job.error = "killed, \"limit\"";
  pts[1].result.reset();
  const std::string csv = report_csv(study_report(study, pts));
  std::vector<std::string> lines;
  std::size_t start = 0;
  while (start < csv.size()) {
    auto end = csv.find('\n', start);
    lines.push_back(csv.substr(start, end - start));
    start = end + 1;
  }
  ASSERT_EQ(lines.size(), 3u);  // header + 2 points; no fit with one succeeded point
  EXPECT_EQ(lines[0],
            "point,job,status,/grid/dx,horizon,m,dx,nodes,e_r_x,sum_F_x,sum_abs_F_x,F_analytical_x,wall_s,cpu_s,max_rss_kb");
  EXPECT_EQ(lines[1].rfind("0,j10,succeeded,1,3,3,1,31,", 0), 0u) << lines[1];
  EXPECT_EQ(lines[2], "1,j11,failed,0.5,,,,,,,,,,,");
}
