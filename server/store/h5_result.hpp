#pragma once
// One HDF5 file per job result. Written to a temporary name, flushed, fsynced and renamed, the
// directory fsynced (commit_file); only then does the worker mark the job succeeded (so a succeeded
// job always has its complete file).
//
// Layout (format "ccmpd-result/1"):
//   /               attributes format, job_id, attempt, scene, spec_sha256, code_version
//   /spec           string: the resolved spec (JSON)
//   /result         string: the result document printed by `ccmpd run` (JSON)
//   /summary/       e_r, sum_F, sum_abs_F, F_analytical (per component); attributes nodes, pd_nodes,
//                   horizon, m, dx, wall_s, cpu_s, max_rss_kb
//   /nodes/         coordinates (n x dim), reactions (n x dim, F = K u), kind (n; 0 FEM, 1 PD),
//                   out_of_balance (n x dim, the per-node map b of plate2d; only where the run wrote it)
//   /history/       json (string); one dataset per numeric key of the per-step records
//                   (nested keys joined by '.'; arrays become n_steps x k)
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "store/store.hpp"

namespace ccmpd::server {

struct ResultFile {
  std::int64_t job_id = 0;
  int attempt = 0;
  json spec;
  std::string spec_hash;
  std::string code_version;
  json result;
  json summary;
  RunStats stats;
  int dim = 1;
  std::vector<double> coordinates;  // dim per node
  std::vector<double> reactions;    // dim per node
  std::vector<int> kind;            // per node
  std::vector<double> out_of_balance;  // dim per node: plate2d's map b (out_of_balance.csv), 0 elsewhere; may be empty
  json history = json::array();
};

/// Filesystem seam for result files.
class ResultWriter {
 public:
  virtual ~ResultWriter() = default;
  /// Writes the file atomically; returns its final path.
  virtual Outcome<std::string> write(const ResultFile& file) = 0;
  /// Removes a file written for an attempt whose lease was lost.
  virtual void discard(const std::string& path) = 0;
};

class Hdf5ResultWriter final : public ResultWriter {
 public:
  explicit Hdf5ResultWriter(std::string dir) : dir_(std::move(dir)) {}
  Outcome<std::string> write(const ResultFile& file) override;
  void discard(const std::string& path) override;

 private:
  std::string dir_;
};

/// Reads a result file back (tests, tools): root attributes, summary, node datasets and history
/// dataset names, as JSON.
Outcome<json> read_result_file(const std::string& path);

}  // namespace ccmpd::server
