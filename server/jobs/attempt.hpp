#pragma once
// One engine attempt, the same for both executors (the local workers and the Slurm task): run
// `ccmpd run SPEC --out DIR/out` in a child, read the result document it prints, and adopt the
// file it wrote (DIR/out/result.h5 and result.xdmf) through a ResultWriter: the attempt's
// attributes are added and the file is moved under the stored name. Nothing is parsed back from
// CSV and nothing is re-encoded. The caller owns the store: what to do with a stopped, failed or
// stored attempt is its decision.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "jobs/launcher.hpp"
#include "store/h5_result.hpp"
#include "store/store.hpp"

namespace ccmpd::server {

/// The summary kept in the store and shown in job and study listings: e_r, sum_F, sum_abs_F,
/// F_analytical, nodes, pd_nodes, horizon, m, dx, gamma, timings; for runs with a per-step history
/// whose e_r is an object per typing (three_point_bending, brokenshire) also e_r_schemes
/// (scheme_e_r) and e_r_after_cracking (crack_figures: e_r after the first broken bond per typing,
/// final PD nodes, the switching scheme and its re-solve and target counts).
json summarise_result(const json& result);

/// The e_r of (89) / (91) per typing over a crack run's history: {typing: {"last", "last_step",
/// "max", "max_step"}} for each key of the records' e_r objects (scheme1, scheme2, adaptive, d2);
/// non-finite values are skipped. Null when no record has such an object.
json scheme_e_r(const json& history);

/// What a job child gets on top of the server's environment: OMP_NUM_THREADS = threads_per_job,
/// and transparent huge pages for its heap (GLIBC_TUNABLES=glibc.malloc.hugetlb=1: glibc asks for
/// THP with madvise) unless the server's environment sets GLIBC_TUNABLES itself (then the child
/// inherits that one; an empty value turns THP off). Why: the full Brokenshire model's runs spend
/// seconds in page faults on this VM; with THP its 8-event PETSc run took 92-97 s against 108-119
/// s, with the same peak memory (docs/benchmarks.md).
std::vector<std::string> job_environment(int threads_per_job, const char* server_tunables);

/// Why a child run failed, as stored in the job's error: could not start, a limit, a signal, or its
/// exit status read with exit_code(ErrorKind) ("invalid spec: ...", "refused (resources): ...",
/// "run failed (exit 1): ..."), followed by its last stderr lines (progress lines left out). A signal
/// reads "killed by signal 9 (SIGKILL)"; the RLIMIT_AS limit is named only when an allocation
/// failed (the engine's "out of memory" exit, or an uncaught std::bad_alloc).
std::string describe_failure(const ChildResult& r, const Limits& limits);

/// True for a failure another attempt may not repeat: the child was killed by a signal that came
/// from outside (SIGKILL, SIGTERM, SIGINT, SIGHUP, SIGQUIT: an operator, the OOM killer), not by its
/// own fault (SIGSEGV, SIGABRT: the engine is deterministic) nor by one of our limits.
bool transient_failure(const ChildResult& r);

/// True when an I/O error's text names ENOSPC, EIO or EDQUOT (the disk, not the job): the server's
/// own writes, and a child that exited 1 with such an error in its stderr (its result file).
bool transient_io_error(const std::string& reason);

RunStats stats_of(const ChildResult& r);

/// What one attempt runs: `launch` (its argv names out_dir as --out) and where the file is kept.
struct EngineAttempt {
  std::int64_t job_id = 0;
  int attempt = 0;
  LaunchSpec launch;
  std::string out_dir;  // the child's --out directory; DIR/result.h5 is adopted from it
};

struct AttemptResult {
  enum class Kind {
    stored,     // the child succeeded and its file was adopted: path, result
    stopped,    // the watcher stopped the child (shutdown, lost lease): nothing kept
    failed,     // the child failed, or printed no result document: error (transient as said)
    not_stored  // the child succeeded but its file could not be adopted: error (transient as said)
  };
  Kind kind = Kind::failed;
  ChildResult child;
  RunStats stats;
  json result;        // the result document the child printed
  std::string path;   // the adopted file (stored)
  std::string error;
  bool transient = false;
};

/// Runs the attempt's child under the watcher and adopts its result file with the writer.
AttemptResult run_engine_attempt(Launcher& launcher, ChildWatcher& watcher, ResultWriter& writer, const EngineAttempt& attempt);

}  // namespace ccmpd::server
