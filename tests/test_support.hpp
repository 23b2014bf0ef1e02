#pragma once
// Helpers shared by the test tiers: load a spec from jobs/, run it, read numbers back.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <initializer_list>
#include <sstream>
#include <string>

#include "scenes/run.hpp"
#include "spec/spec.hpp"

namespace ccmpd::testing {

inline std::string source_path(const std::string& relative) { return std::string(CCMPD_SOURCE_DIR) + "/" + relative; }

inline nlohmann::json load_json(const std::string& relative) {
  std::ifstream in(source_path(relative));
  EXPECT_TRUE(in.good()) << "cannot open " << relative;
  std::stringstream buf;
  buf << in.rdbuf();
  return nlohmann::json::parse(buf.str());
}

inline Spec parse_or_fail(const nlohmann::json& doc) {
  auto spec = parse_spec(doc);
  if (!spec) {
    ADD_FAILURE() << "spec rejected: " << format_errors(spec.errors());
    throw std::runtime_error("invalid spec in test");
  }
  return *spec;
}

inline Result run_or_fail(const Spec& spec) {
  NullProgress progress;
  auto result = run(spec, progress);
  if (!result) {
    ADD_FAILURE() << "run failed: " << format_errors(result.errors());
    throw std::runtime_error("run failed in test");
  }
  return *result;
}

inline Result run_job(const std::string& relative) { return run_or_fail(parse_or_fail(load_json(relative))); }

/// Rounds to `digits` significant digits, as the paper prints its tables.
inline double round_sig(double v, int digits) {
  if (v == 0.0) return 0.0;
  std::ostringstream s;
  s.precision(digits - 1);
  s << std::scientific << v;
  return std::stod(s.str());
}

/// Two runs of a crack scene that must take the same load path (e.g. two fracture.update
/// strategies): the same number of steps, the same broken bonds and PD nodes of both typings at
/// every step, and each history key in `keys` equal to `rel` (relative). Returns the largest
/// relative difference of those keys.
inline double expect_same_load_path(const Result& a, const Result& b, std::initializer_list<const char*> keys, double rel) {
  EXPECT_EQ(a.history.size(), b.history.size());
  if (a.history.size() != b.history.size()) return 1.0;
  double worst = 0.0;
  for (std::size_t k = 0; k < a.history.size(); ++k) {
    const auto &x = a.history[k], &y = b.history[k];
    for (const char* count : {"broken_bonds", "pd_nodes", "pd_nodes_scheme2"}) {
      EXPECT_EQ(x[count], y[count]) << count << " at step " << k + 1;
      if (x[count] != y[count]) return 1.0;  // another load path: the rest compares nothing
    }
    for (const char* key : keys) {
      const double u = x[key].get<double>(), v = y[key].get<double>();
      EXPECT_NEAR(u, v, rel * std::fabs(v)) << key << " at step " << k + 1;
      if (v != 0.0) worst = std::max(worst, std::fabs(u - v) / std::fabs(v));
    }
  }
  return worst;
}

}  // namespace ccmpd::testing


/// Asserts that `actual` prints as `printed` to the paper's number of significant digits.
#define EXPECT_PRINTS_AS(actual, printed, digits) \
  EXPECT_DOUBLE_EQ(::ccmpd::testing::round_sig((actual), (digits)), (printed)) << "actual value " << (actual)
