#pragma once
// Study reports: per point the swept values, e_r per component, sum_F, F_analytical where defined,
// wall and CPU time and peak memory of the child; and, where the sweep varies the horizon at fixed m
// (all other swept values equal), the least-squares slope of log|sum_F| against log(delta) beside the
// theory's order (2 in 1D, 1 in 2D).
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "store/store.hpp"

namespace ccmpd::server {

/// Least-squares slope of log(y) against log(x); NaN with fewer than two distinct x or a
/// non-positive value.
double loglog_slope(const std::vector<double>& x, const std::vector<double>& y);

/// Public ids: "j17", "s3".
std::string job_ref(std::int64_t id);
std::string study_ref(std::int64_t id);

json study_report(const StudyRow& study, const std::vector<StudyPointRow>& points);

/// The report as CSV: one row per point; the convergence fits follow as '#' comment lines.
std::string report_csv(const json& report);

}  // namespace ccmpd::server
