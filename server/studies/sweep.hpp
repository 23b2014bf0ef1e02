#pragma once
// Studies: {"base": spec, "sweep": {"/json/pointer": [values...]}, "mode": "product" | "zip"} expands
// into one spec per point (each value written at its pointer into a copy of base; a null value
// removes the key). Every point is checked like a single job; errors name the study's own JSON
// Pointers: "/sweep/~1grid~1dx/2" for a bad swept value, "/base/..." for a bad base key.
#include <nlohmann/json.hpp>

#include <cstddef>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "spec/spec.hpp"
#include "store/store.hpp"

namespace ccmpd::server {

/// Longest accepted study name and description, in bytes.
inline constexpr std::size_t kMaxStudyName = 256;
inline constexpr std::size_t kMaxStudyDescription = 4096;

/// A study's name or description; fallback where the stored document (a row written before these
/// were checked) holds no string there.
std::string study_text(const json& study, const char* key, const std::string& fallback = "");

/// A point before validation: the swept values and the spec document they give.
struct SweepPoint {
  json values;   // {pointer: value}
  json indices;  // {pointer: index of the value in the sweep's list} (a value may occur more than once)
  json spec;
};

/// Structure checks and expansion only (no spec validation).
Outcome<std::vector<SweepPoint>> expand_sweep(const json& study, std::size_t max_points = 10000);

/// A single spec checked and resolved into the job to create (hash of the resolved spec).
Outcome<NewJob> prepare_job(const json& spec_doc, ExpressionCheckMemo* memo = nullptr);

struct PreparedStudy {
  std::string hash;   // over the mode, the points' values and their spec hashes
  std::string mode;
  std::vector<StudyPointInput> points;
};

/// Expands and validates every point.
Outcome<PreparedStudy> prepare_study(const json& study, std::size_t max_points = 10000);

}  // namespace ccmpd::server
