#pragma once
// One HDF5 file per job result: the engine's own `result.h5` (format "ccmpd-result/2", written by
// `ccmpd run --out DIR`; layout in solver/io/result_file.hpp), adopted as it is. The service adds
// the attempt's attributes (job_id, attempt, wall_s, cpu_s, max_rss_kb) in place and moves the
// file, with its XDMF sidecar, into the results directory as j<id>.a<attempt>.h5 / .xdmf (the
// sidecar's HDF5 references rewritten to the new name). Only then does the worker mark the job
// succeeded, so a succeeded job always has its complete file. Nothing is parsed or re-encoded.
//
// Data directories written before the engine wrote result.h5 hold "ccmpd-result/1" files (the
// service's own encoding: the same /spec, /result, /summary, /nodes, /history, no /steps);
// read_result_file reads both.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>

#include "core/error.hpp"
#include "store/store.hpp"

namespace ccmpd::server {

/// One finished engine attempt whose result file is to be kept.
struct AdoptRequest {
  std::string source;    // the engine's file (OUT/result.h5); its sidecar is OUT/result.xdmf
  std::int64_t job_id = 0;
  int attempt = 0;
  RunStats stats;
};

/// Filesystem seam for result files (tests fake it).
class ResultWriter {
 public:
  virtual ~ResultWriter() = default;
  /// Adds the attempt's attributes to the file and moves it (and its sidecar) into place; returns
  /// the final path of the .h5 file.
  virtual Outcome<std::string> adopt(const AdoptRequest& request) = 0;
  /// Removes an adopted file (and its sidecar) of an attempt whose lease was lost.
  virtual void discard(const std::string& path) = 0;
};

class Hdf5ResultWriter final : public ResultWriter {
 public:
  explicit Hdf5ResultWriter(std::string dir) : dir_(std::move(dir)) {}
  Outcome<std::string> adopt(const AdoptRequest& request) override;
  void discard(const std::string& path) override;

 private:
  std::string dir_;
};

/// The stored name of an attempt's file in a results directory: DIR/j<id>.a<attempt>.h5.
std::string result_file_name(std::int64_t job_id, int attempt);

/// The XDMF sidecar of an HDF5 file: the same path with ".xdmf" for ".h5".
std::string xdmf_path_of(const std::string& h5_path);

/// The sidecar's text with every HDF5 reference ("result.h5:/steps/000010/damage", the file part
/// possibly a path) pointing into h5_name instead.
std::string retarget_xdmf(const std::string& text, const std::string& h5_name);

/// Moves a file into place: rename (fsync, directory fsync: commit_file); across filesystems a copy
/// to a temporary name, committed, then the source removed.
Outcome<bool> move_file(const std::string& from, const std::string& to);

/// Moves a result file and its sidecar (when there is one; rewritten with retarget_xdmf to name
/// the new file) to `to`: the sidecar first, so a file in place always has its sidecar.
Outcome<bool> move_result_file(const std::string& from, const std::string& to);

/// Reads a result file back (tests, tools, the /nodes endpoint), "ccmpd-result/1" or "/2": root
/// attributes, spec, result, summary, node datasets ({"shape","data"}), history records and the
/// names of the history datasets; for /2 files also "steps" (step numbers of the snapshots).
Outcome<json> read_result_file(const std::string& path);

}  // namespace ccmpd::server
