#pragma once
// Baselines and stored comparisons. A baseline is a named, frozen snapshot of one or
// more finished studies (see compare.hpp): the snapshot keeps every point's values, spec hash, code
// version and metrics, so later changes to the store do not move it. Both live in the service's
// SQLite database, in tables of their own (`baselines`, `comparisons`), over a connection of
// their own; the job store (store.hpp) is untouched.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "store/clock.hpp"
#include "core/error.hpp"
#include "store/store.hpp"

struct sqlite3;

namespace ccmpd::server {

struct BaselineRow {
  std::string name;
  json studies = json::array();        // study refs it was taken from ("s3", ...)
  json code_versions = json::array();
  json spec_hashes = json::object();   // {study name: [spec_sha256 per point]}
  json snapshot;                       // the snapshot document
  std::string description;
  double created_at = 0.0;
};

struct ComparisonRow {
  std::int64_t id = 0;
  std::string baseline;
  json candidate;                      // candidate study refs
  std::string verdict, run_time_verdict;
  json doc;                            // the comparison document
  double created_at = 0.0;
};

class BaselineStore {
 public:
  static Outcome<std::unique_ptr<BaselineStore>> open(const std::string& db_path, const Clock& clock);
  ~BaselineStore();
  BaselineStore(const BaselineStore&) = delete;
  BaselineStore& operator=(const BaselineStore&) = delete;

  /// Stores a baseline; an existing name is an error (kind resource) unless replace.
  Outcome<BaselineRow> create(const std::string& name, const json& snapshot, const std::string& description, bool replace);
  std::optional<BaselineRow> get(const std::string& name);
  std::vector<BaselineRow> list();
  bool remove(const std::string& name);

  Outcome<ComparisonRow> add_comparison(const std::string& baseline, const json& comparison);
  std::optional<ComparisonRow> comparison(std::int64_t id);
  std::vector<ComparisonRow> comparisons(int limit);

 private:
  BaselineStore(sqlite3* db, const Clock& clock) : db_(db), clock_(clock) {}
  sqlite3* db_;
  const Clock& clock_;
  std::mutex mutex_;
};

/// Valid baseline names: 1-64 of [A-Za-z0-9._-], not starting with 's' + digits (a study ref).
bool valid_baseline_name(const std::string& name);

/// The snapshot document of these studies from the job store. Errors (kind invalid_spec) name
/// unknown studies; with require_final, a study with queued or running points is an error (kind
/// resource).
Outcome<json> snapshot_of(Store& store, const std::vector<std::int64_t>& study_ids, bool require_final);

/// Study refs from "s3", "s3,s4" or ["s3", "s4"]; empty when malformed.
std::vector<std::int64_t> parse_study_list(const json& ref);

/// One side of a comparison: a baseline name, study refs ("s3", "s3,s4", ["s3","s4"]) or an
/// inline snapshot document. Returns the snapshot document and a display name.
struct Side {
  json snapshot;
  std::string name;
  json studies = json::array();
};
Outcome<Side> resolve_side(Store& store, BaselineStore& baselines, const json& ref, bool prefer_baseline);

/// POST /v1/baselines body {"name", "study" | "studies", "description"?, "replace"?} -> the row.
Outcome<BaselineRow> create_baseline(Store& store, BaselineStore& baselines, const json& body);

/// The baseline row as the API shows it (with_snapshot adds the whole snapshot).
json baseline_view(const BaselineRow& row, bool with_snapshot);

}  // namespace ccmpd::server
