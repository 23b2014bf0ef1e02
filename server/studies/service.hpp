#pragma once
// Pieces shared by the HTTP server and the embedded `ccmpd study`: the data directory (exclusively
// locked while a process serves it) and the submit paths (validate, hash, dedupe, store).
#include <memory>
#include <string>

#include "core/error.hpp"
#include "store/store.hpp"

namespace ccmpd::server {

/// DIR/ccmpd.sqlite, DIR/results/*.h5, DIR/work/ (scratch), and an flock on DIR itself (one process per DIR).
class DataDir {
 public:
  static Outcome<std::unique_ptr<DataDir>> open(const std::string& path);
  ~DataDir();
  DataDir(const DataDir&) = delete;
  DataDir& operator=(const DataDir&) = delete;
  const std::string& path() const { return path_; }
  std::string db_path() const { return path_ + "/ccmpd.sqlite"; }
  std::string results_dir() const { return path_ + "/results"; }
  std::string work_dir() const { return path_ + "/work"; }
  /// Removes scratch left by a killed process (work dirs, *.tmp and *.tmp.PID.N in results). Safe: the lock is held.
  void clean_scratch() const;
  /// Removes result files no stored result names (an attempt killed between rename and commit).
  int remove_orphan_results(const std::vector<std::string>& stored) const;

 private:
  DataDir(std::string path, int lock_fd) : path_(std::move(path)), lock_fd_(lock_fd) {}
  std::string path_;
  int lock_fd_;
};

/// Creates file, writes and fsyncs 4 KiB, removes it: "" when that worked, else why not (errno_text).
std::string write_probe(const std::string& file);

/// Validates and stores one spec (dedupe by the hash of the resolved spec unless force); a new job
/// gets max_attempts attempts.
Outcome<SubmitOutcome> submit_job(Store& store, const json& spec, bool force, int max_attempts = 3);

/// Expands, validates and stores a study.
Outcome<SubmitOutcome> submit_study(Store& store, const json& study, bool force, int max_attempts = 3);

/// Parses an id: "j17" / "s3" (prefix given) or a bare number. 0 when malformed.
std::int64_t parse_ref(const std::string& text, char prefix);

}  // namespace ccmpd::server
