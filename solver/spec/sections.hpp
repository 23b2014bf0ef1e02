#pragma once
// Small pieces shared by the stepped crack scenes (three_point_bending, brokenshire): spec
// sections that may be absent and the steps whose node fields go to the run file.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cstddef>
#include <set>
#include <vector>

namespace ccmpd {

/// d[key] as an N-vector (a point of the spec), or the fallback when absent.
template <std::size_t N>
std::array<double, N> point_or(const nlohmann::json& d, const char* key, std::array<double, N> fallback) {
  if (!d.contains(key)) return fallback;
  std::array<double, N> p{};
  for (std::size_t a = 0; a < N; ++a) p[a] = d[key][a].get<double>();
  return p;
}

/// d[key] when it is an object, else an empty object (optional spec sections).
inline const nlohmann::json& object_or_empty(const nlohmann::json& d, const char* key) {
  static const nlohmann::json empty = nlohmann::json::object();
  return d.contains(key) && d[key].is_object() ? d[key] : empty;
}

/// The snapshot steps of spec section `snapshots` ({"steps": [...], "every": k}) for a run of
/// `steps` steps: the listed ones, every k-th and always the last, ascending and unique. `every`
/// defaults to steps / default_count (at least 1) when no steps are listed, and to 0 (none) when
/// they are: a user who lists steps asked for those.
inline std::vector<int> snapshot_steps(const nlohmann::json& doc, int steps, int default_count) {
  const nlohmann::json& sn = object_or_empty(doc, "snapshots");
  std::set<int> out;
  if (sn.contains("steps"))
    for (const auto& v : sn["steps"]) out.insert(static_cast<int>(v.get<double>()));
  const int default_every = sn.contains("steps") ? 0 : std::max(1, steps / default_count);
  const int every = static_cast<int>(sn.value("every", static_cast<double>(default_every)));
  if (every > 0)
    for (int s = every; s <= steps; s += every) out.insert(s);
  out.insert(steps);
  return {out.begin(), out.end()};
}

}  // namespace ccmpd
