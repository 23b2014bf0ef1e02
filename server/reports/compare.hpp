#pragma once
// Comparisons of a candidate run of one or more studies against a baseline.
//
// Both sides are snapshots: frozen JSON copies of studies (per point the swept values, spec hash,
// code version, status, e_r and sum_F per component, wall/CPU time, and the per-step history of
// crack scenes). A comparison gives a verdict per point and metric with per-metric tolerances
// (|a - b| <= atol + rtol * |b|, b the baseline); accuracy regressions (a metric out of tolerance,
// a point that failed or is missing) and run-time regressions (wall-time ratio above max_ratio)
// are reported apart. Pure functions: no store, no clock, no filesystem.
#include <nlohmann/json.hpp>

#include <map>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "store/store.hpp"

namespace ccmpd::server {

struct Tolerance {
  double rtol = 1e-9;
  double atol = 1e-12;
};

struct TimeTolerance {
  double max_ratio = 1.5;    // candidate wall / baseline wall above this is a run-time regression
  double min_seconds = 0.5;  // points where both runs took less than this are not timed (noise)
};

/// Per-metric tolerances. Metric names are dotted: "e_r.0", "sum_F.1", "history.e_r.scheme1",
/// "history.crack_tip.0". lookup() takes the longest configured prefix (at '.' boundaries):
/// "history.e_r.scheme1" -> "history.e_r" -> "history" -> the default.
struct Tolerances {
  Tolerance fallback;
  std::map<std::string, Tolerance> metrics;
  TimeTolerance run_time;

  Tolerance lookup(const std::string& metric) const;
  json to_json() const;
};

/// {"default": {"rtol", "atol"}, "metrics": {name: {"rtol", "atol"}}, "run_time": {"max_ratio",
/// "min_seconds"}}; every key optional. Errors name the offending JSON Pointer.
Outcome<Tolerances> parse_tolerances(const json& doc);

/// |a - b| <= atol + rtol * |b| (b: the baseline). Two NaNs are equal; one NaN is not.
bool within(double candidate, double baseline, const Tolerance& t);

/// The snapshot of one study, from the store's rows.
json study_snapshot(const StudyRow& study, const std::vector<StudyPointRow>& points);

/// A snapshot document: {"format": "ccmpd-snapshot/1", "studies": [study snapshots]}.
json snapshot_document(const std::vector<json>& studies);

/// Whether every point of the snapshot succeeded; why not, otherwise.
std::vector<Error> snapshot_complete(const json& snapshot);

/// Compares candidate against baseline (snapshot documents). Studies are matched by name, points by
/// their swept values. The result: "verdict" ("pass", "accuracy_regression"), "run_time_verdict"
/// ("pass", "run_time_regression"), the lists "accuracy_regressions" and "run_time_regressions",
/// and per study and point every metric with both values, the allowed difference and "ok".
json compare_snapshots(const json& baseline, const json& candidate, const Tolerances& tolerances);

/// A self-contained HTML page (inline CSS and SVG, no external assets) of a comparison.
std::string comparison_html(const json& comparison);

/// Exit status for a scheduler: 0 pass, 1 accuracy regression, 4 run-time regression only when
/// fail_on_slowdown (else 0).
int comparison_exit_code(const json& comparison, bool fail_on_slowdown);

}  // namespace ccmpd::server
