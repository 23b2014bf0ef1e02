#pragma once
// Study reports: per point the swept values, e_r per component, sum_F, F_analytical where defined,
// wall and CPU time and peak memory of the child; and, where the sweep varies the horizon at fixed m
// (all other swept values equal), the least-squares slope of log|sum_F| against log(delta) beside the
// theory's order (2 in 1D, 1 in 2D). For crack scenes, per point the e_r after cracking of the run's
// own typing (mean, max), its final PD nodes, the adaptive re-solves and the steps that met the
// target (after_cracking), and the trade_off section: those figures against PD nodes and wall time,
// with the scheme 1 and scheme 2 reference points of the scheme 1 runs.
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

/// The report of a study's points (docs/service.md, "Report"); after_cracking comes from the summary's
/// e_r_after_cracking or, for results stored before the summary had it, from the stored history.
json study_report(const StudyRow& study, const std::vector<StudyPointRow>& points);

/// The report as CSV: one row per point (crack points add the switching and after-cracking columns);
/// the convergence fits and the trade-off references follow as '#' comment lines.
std::string report_csv(const json& report);

}  // namespace ccmpd::server
