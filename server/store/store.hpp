#pragma once
// The durable state of the study service: one SQLite database (WAL, synchronous=FULL) holding
// studies, jobs (queued -> running -> succeeded | failed | cancelled), attempts, leases, result
// summaries and per-step histories. Every state change is one transaction; claims use
// BEGIN IMMEDIATE so that two connections (or processes) never take the same job.
//
// A Store is one writing connection guarded by a mutex, plus a few read-only connections lent one
// per read: the HTTP threads share one Store, each worker opens its own. Nothing here knows about
// HTTP or processes.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <ostream>
#include <string>
#include <string_view>
#include <vector>

#include "store/clock.hpp"
#include "core/error.hpp"

struct sqlite3;

namespace ccmpd::server {

using json = nlohmann::json;

/// A job's state: queued -> running -> succeeded | failed | cancelled. The status column of the
/// jobs table and every JSON answer hold the names to_string gives: exactly the spec contract's
/// five status strings.
enum class JobStatus { queued, running, succeeded, failed, cancelled };
inline constexpr JobStatus kJobStatuses[] = {JobStatus::queued, JobStatus::running, JobStatus::succeeded,
                                             JobStatus::failed, JobStatus::cancelled};

/// "queued", "running", "succeeded", "failed", "cancelled".
const char* to_string(JobStatus status);
/// The status a name stands for; nullopt for any other text.
std::optional<JobStatus> parse_job_status(std::string_view name);
/// succeeded, failed and cancelled are final: nothing happens to such a job any more.
bool is_final(JobStatus status);
/// is_final of the status a name stands for (false for an unknown name).
bool is_final_status(const std::string& name);
/// JSON answers write a status as its name.
inline void to_json(json& j, JobStatus status) { j = to_string(status); }
inline std::ostream& operator<<(std::ostream& os, JobStatus status) { return os << to_string(status); }

/// Jobs per status name, every status present (0 when none): the "counts" of the JSON answers.
using StatusCounts = std::map<std::string, int>;
/// Every status at 0.
StatusCounts zero_counts();
/// The count of one status (0 when it is not in counts).
int count_of(const StatusCounts& counts, JobStatus status);
/// No job queued or running: every job counted has reached a final status.
bool all_final(const StatusCounts& counts);

struct JobRow {
  std::int64_t id = 0;
  std::string spec_hash;
  // The resolved spec document: given by job(id) (and claims); null in the listings jobs() and
  // study_points(), whose readers never need it (a 10,000-point status page would resolve 10,000).
  json spec;
  std::string scene;
  JobStatus status = JobStatus::queued;
  int attempts = 0;          // claims so far
  int max_attempts = 3;      // attempts (lease expiries, killed children, ENOSPC/EIO) before the job fails
  double progress = 0.0;     // fraction of the current attempt
  std::string stage;
  std::string error;         // why it failed (failed jobs)
  std::string lease_owner;
  double lease_expires = 0.0;
  double created_at = 0.0, started_at = 0.0, finished_at = 0.0;
};

/// A job taken by a worker: valid while the lease (job id, attempt, owner) holds.
struct Claim {
  std::int64_t job_id = 0;
  int attempt = 0;
  std::string owner;
  std::string spec_hash;
  json spec;
};

/// Resource use of one attempt's child process (getrusage of the child).
struct RunStats {
  double wall_s = 0.0;
  double cpu_s = 0.0;
  long max_rss_kb = 0;
  int exit_code = -1;
  int signal = 0;
};

/// What a successful attempt stores.
struct ResultRecord {
  json summary;          // e_r, sum_F, sum_abs_F, F_analytical, nodes, ... (see summarise_result)
  json result;           // the full result document printed by `ccmpd run`
  std::string h5_path;   // the job's HDF5 file, already renamed into place
  RunStats stats;
  json history = json::array();  // per-step records (crack scenes); may be empty
};

struct ResultRow {
  std::int64_t job_id = 0;
  int attempt = 0;
  json summary;
  json result;
  std::string h5_path;
  RunStats stats;
  double stored_at = 0.0;
};

struct StudyRow {
  std::int64_t id = 0;
  std::string hash;
  json doc;              // the study document as submitted (base, sweep, mode, ...)
  std::string mode;
  double created_at = 0.0;
};

/// One point of a study joined with its job and, when present, its result.
struct StudyPointRow {
  int point = 0;
  json values;           // {pointer: value} of this point
  JobRow job;
  std::optional<ResultRow> result;
};

/// A job to create: the spec's hash and resolved document.
struct NewJob {
  std::string spec_hash;
  json spec;
  std::string scene;
};

/// A point of a study to store: its swept values and its job. Points with equal specs share one
/// NewJob (prepare_study checks each distinct spec once).
struct StudyPointInput {
  StudyPointInput(json values_, NewJob job_) : values(std::move(values_)), job(std::make_shared<const NewJob>(std::move(job_))) {}
  StudyPointInput(json values_, std::shared_ptr<const NewJob> job_) : values(std::move(values_)), job(std::move(job_)) {}
  json values;
  std::shared_ptr<const NewJob> job;
};

struct SubmitOutcome {
  std::int64_t id = 0;
  std::string status;     // the job's status name; "submitted" for a study
  bool existing = false;  // an equal job (or study) was already there
  std::int64_t points = 0;  // a study's points (those of the existing study when existing)
};

/// What the store holds for specs: job rows, the rows of them stored in full, study bases and
/// the bytes of spec text in jobs and spec_bases (docs/service.md, "Large studies").
struct SpecStorage {
  std::int64_t jobs = 0, full_specs = 0, bases = 0;
  std::int64_t job_spec_bytes = 0, base_bytes = 0;
};

enum class CancelResult { not_found, cancelled, already_final };

/// What retry_or_fail did: the job went back to the queue, it failed (no attempts left), or the
/// lease was already lost (nothing changed).
enum class RetryResult { requeued, failed, lost };

struct JobFilter {
  std::optional<JobStatus> status;
  std::optional<std::int64_t> study;
  std::int64_t after_id = 0;  // keyset cursor: jobs with id > after_id
  int limit = 50;
};

class Store {
 public:
  /// Opens (and creates or migrates) the database at path.
  static Outcome<std::unique_ptr<Store>> open(const std::string& path, const Clock& clock);
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  /// True when a trivial query succeeds (GET /v1/health).
  bool healthy();

  /// A number that changes whenever any connection (this Store's writer, a worker's Store, another
  /// process) has committed to the database since the last call; equal numbers mean nothing
  /// changed in between (SQLite's PRAGMA data_version on a connection kept for it). nullopt when
  /// the database cannot be read. GET answers are cached on it (http/answer_cache.hpp).
  std::optional<std::uint64_t> data_version();

  /// Creates a queued job, or (unless force) returns the live job (queued, running or succeeded)
  /// with the same spec hash.
  SubmitOutcome submit_job(const NewJob& job, bool force, int max_attempts = 3);

  /// Creates a study and its points in one transaction; each point reuses a live job with the same
  /// hash unless force. Unless force, an identical study (same hash) is returned instead.
  /// The first point's resolved spec is stored once, as the study's base (table spec_bases, keyed
  /// by that point's hash); each new job holds the RFC 6902 patch that turns it into the job's
  /// resolved spec (or the full spec where the patch would not give it back exactly).
  SubmitOutcome submit_study(const std::string& hash, const json& doc, const std::string& mode,
                             const std::vector<StudyPointInput>& points, bool force, int max_attempts = 3);

  /// The job with its resolved spec (the stored patch applied to its study's base).
  std::optional<JobRow> job(std::int64_t id);
  std::vector<JobRow> jobs(const JobFilter& filter);
  std::optional<StudyRow> study(std::int64_t id);
  /// Every study, newest first (GET /v1/studies, the dashboard's list).
  std::vector<StudyRow> studies();
  /// What study_points reads of each stored result: everything, or the summary and the run
  /// figures only (the result document, a crack run's whole history, left null: status pages).
  enum class ResultDetail { full, summary };
  /// The study's points in point order: all of them, or limit (>= 0) of them from offset on.
  std::vector<StudyPointRow> study_points(std::int64_t study_id, std::int64_t offset = 0, std::int64_t limit = -1,
                                          ResultDetail detail = ResultDetail::full);
  StatusCounts study_counts(std::int64_t study_id);
  /// How the specs are stored (tests and benchmarks of large studies).
  SpecStorage spec_storage();
  std::optional<ResultRow> result(std::int64_t job_id);
  json history(std::int64_t job_id);
  int result_count();
  /// The HDF5 paths of every stored result.
  std::vector<std::string> result_paths();

  /// Takes the oldest queued job (BEGIN IMMEDIATE): status running, attempts + 1, a lease of
  /// lease_s seconds for owner, an attempts row.
  std::optional<Claim> claim(const std::string& owner, double lease_s);

  /// Extends the lease and records progress. False when the lease is lost (the job was cancelled
  /// or requeued): the worker must stop and store nothing.
  bool heartbeat(const Claim& claim, double lease_s, double progress, const std::string& stage);

  /// Stores the result and marks the job succeeded, atomically, if the lease still holds and no
  /// result is stored yet. False otherwise (nothing changed).
  bool complete(const Claim& claim, const ResultRecord& record);

  /// Marks the job failed (if the lease holds).
  bool fail(const Claim& claim, const std::string& error, const RunStats& stats);

  /// A failure that another attempt may not repeat (the child killed from outside, ENOSPC, EIO): if
  /// the lease holds and attempts are left, the job is queued again, not to be claimed before
  /// now + backoff_s, its error saying which attempt failed and why; else it fails with the reason.
  RetryResult retry_or_fail(const Claim& claim, const std::string& error, const RunStats& stats, double backoff_s);

  /// Points of the study whose job failed get a fresh job (or a live one with the same spec): the
  /// failed jobs and their attempts stay as they were. One transaction; returns how many points.
  int retry_failed_points(std::int64_t study_id, int max_attempts = 3);

  /// Gives a job back to the queue (worker shutdown): status queued, the attempt not counted.
  bool release(const Claim& claim, const std::string& why);

  CancelResult cancel_job(std::int64_t id);
  /// Marks the study cancelled and cancels its queued and running jobs that no other study (one not
  /// cancelled) shares, in one transaction; returns how many. kept_shared, if given, gets the number
  /// of unfinished jobs left running for other studies.
  int cancel_study(std::int64_t id, int* kept_shared = nullptr);

  /// Commits a one-row write: "" when the store takes writes, else why not (GET /v1/health).
  std::string write_probe();

  /// Requeues running jobs whose lease expired before now (failing those out of attempts).
  /// Returns how many jobs were requeued or failed.
  int requeue_expired();

  /// Ends the leases of running jobs not owned under owner_prefix (a restart: the data directory
  /// lock proves their owners are gone), so that requeue_expired() takes them at once.
  int expire_foreign_leases(const std::string& owner_prefix);

  /// Attempts of a job, oldest first, as JSON rows.
  json attempts(std::int64_t job_id);

 private:
  Store(sqlite3* db, const Clock& clock);
  void migrate();
  std::optional<std::int64_t> live_job_by_hash(const std::string& hash);
  /// A queued job whose spec column holds spec_text: the full resolved spec, or (base set) the
  /// patch against spec_bases row *base.
  std::int64_t insert_job(const std::string& spec_hash, const std::string& spec_text, std::optional<std::int64_t> base,
                          const std::string& scene, int max_attempts);

  sqlite3* db_;
  /// Read-only connections for job, jobs, study, studies, study_points, study_counts, result,
  /// history and attempts (defined in store.cpp).
  class ReadConnections;
  std::unique_ptr<ReadConnections> readers_;
  const Clock& clock_;
  std::mutex mutex_;
};

}  // namespace ccmpd::server
