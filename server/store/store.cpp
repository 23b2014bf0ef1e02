#include "store/store.hpp"

#include <sqlite3.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <condition_variable>
#include <stdexcept>
#include <unordered_map>
#include <utility>

#include "store/sqlite_statement.hpp"

namespace ccmpd::server {

namespace {
/// The schema migrate() brings a database to (1: tables; 2: jobs.not_before, studies.cancelled_at;
/// 3: spec_bases and jobs.spec_base).
constexpr int kSchemaVersion = 3;
}  // namespace

const char* to_string(JobStatus status) {
  switch (status) {
    case JobStatus::queued: return "queued";
    case JobStatus::running: return "running";
    case JobStatus::succeeded: return "succeeded";
    case JobStatus::failed: return "failed";
    case JobStatus::cancelled: return "cancelled";
  }
  return "failed";
}

std::optional<JobStatus> parse_job_status(std::string_view name) {
  for (const JobStatus s : kJobStatuses)
    if (name == to_string(s)) return s;
  return std::nullopt;
}

bool is_final(JobStatus status) {
  return status == JobStatus::succeeded || status == JobStatus::failed || status == JobStatus::cancelled;
}

bool is_final_status(const std::string& name) {
  const auto status = parse_job_status(name);
  return status && is_final(*status);
}

StatusCounts zero_counts() {
  StatusCounts counts;
  for (const JobStatus s : kJobStatuses) counts[to_string(s)] = 0;
  return counts;
}

int count_of(const StatusCounts& counts, JobStatus status) {
  const auto it = counts.find(to_string(status));
  return it == counts.end() ? 0 : it->second;
}

bool all_final(const StatusCounts& counts) {
  return count_of(counts, JobStatus::queued) == 0 && count_of(counts, JobStatus::running) == 0;
}

namespace {

using sql::exec_sql;
using sql::fail_sql;
using sql::Stmt;
using sql::Tx;

constexpr const char* kStudyColumns = "id, hash, doc, mode, created_at";

StudyRow read_study(const Stmt& s) {
  StudyRow r;
  r.id = s.i64(0);
  r.hash = s.text(1);
  r.doc = s.js(2);
  r.mode = s.text(3);
  r.created_at = s.f64(4);
  return r;
}

// Every column of a job but its spec (kJobColumnCount of them): listings never read the spec.
constexpr const char* kJobColumns =
    "j.id, j.spec_hash, j.scene, j.status, j.attempts, j.max_attempts, j.progress, j.stage, j.error, "
    "j.lease_owner, j.lease_expires, j.created_at, j.started_at, j.finished_at";
constexpr int kJobColumnCount = 14;

// A job's spec: the spec column, and the doc of its base (NULL for a job stored in full).
constexpr const char* kSpecColumns = "j.spec, b.doc";
constexpr const char* kSpecJoin = " LEFT JOIN spec_bases b ON b.id = j.spec_base";

JobRow read_job(const Stmt& s, int c0 = 0) {
  JobRow r;
  r.id = s.i64(c0 + 0);
  r.spec_hash = s.text(c0 + 1);
  r.scene = s.text(c0 + 2);
  const std::string status = s.text(c0 + 3);
  const auto parsed = parse_job_status(status);
  if (!parsed) throw std::runtime_error("sqlite: job " + std::to_string(r.id) + " has the unknown status '" + status + "'");
  r.status = *parsed;
  r.attempts = static_cast<int>(s.i64(c0 + 4));
  r.max_attempts = static_cast<int>(s.i64(c0 + 5));
  r.progress = s.f64(c0 + 6);
  r.stage = s.text(c0 + 7);
  r.error = s.text(c0 + 8);
  r.lease_owner = s.text(c0 + 9);
  r.lease_expires = s.f64(c0 + 10);
  r.created_at = s.f64(c0 + 11);
  r.started_at = s.f64(c0 + 12);
  r.finished_at = s.f64(c0 + 13);
  return r;
}

// The resolved spec from the kSpecColumns at c0: the spec itself, or the patch applied to the base.
json read_spec(const Stmt& s, int c0) {
  json spec = s.js(c0);
  if (s.is_null(c0 + 1)) return spec;
  return s.js(c0 + 1).patch(spec);
}

constexpr const char* kResultColumns =
    "r.job_id, r.attempt, r.summary, r.result, r.h5_path, r.wall_s, r.cpu_s, r.max_rss_kb, r.exit_code, r.stored_at";
constexpr const char* kResultSummaryColumns =
    "r.job_id, r.attempt, r.summary, NULL, r.h5_path, r.wall_s, r.cpu_s, r.max_rss_kb, r.exit_code, r.stored_at";

ResultRow read_result(const Stmt& s, int c0 = 0) {
  ResultRow r;
  r.job_id = s.i64(c0 + 0);
  r.attempt = static_cast<int>(s.i64(c0 + 1));
  r.summary = s.js(c0 + 2);
  r.result = s.js(c0 + 3);
  r.h5_path = s.text(c0 + 4);
  r.stats.wall_s = s.f64(c0 + 5);
  r.stats.cpu_s = s.f64(c0 + 6);
  r.stats.max_rss_kb = static_cast<long>(s.i64(c0 + 7));
  r.stats.exit_code = static_cast<int>(s.i64(c0 + 8));
  r.stored_at = s.f64(c0 + 9);
  return r;
}

}  // namespace

/// Read-only connections, each lent to one read at a time. WAL lets each see the last commit while
/// the writer commits. Why several: with one shared connection behind a mutex, a reader descheduled
/// while holding it (job children on every core) made every other poller wait for it; under 50
/// pollers the waits reached 240 ms (bench_service_load). The lending mutex is held only to pop and
/// push a pointer.
class Store::ReadConnections {
 public:
  static constexpr int kCount = 8;  // 7 lent for reads, 1 for data_version

  class Lease {
   public:
    Lease(ReadConnections& pool, sqlite3* db) : pool_(pool), db_(db) {}
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    ~Lease() { pool_.give_back(db_); }
    sqlite3* db() const { return db_; }

   private:
    ReadConnections& pool_;
    sqlite3* db_;
  };

  ~ReadConnections() {
    sqlite3_finalize(version_);
    for (sqlite3* db : all_) sqlite3_close(db);
  }

  /// Opens kCount read-only connections to path; an Error naming the path when one cannot be opened.
  std::optional<Error> open(const std::string& path) {
    for (int i = 0; i < kCount; ++i) {
      sqlite3* reader = nullptr;
      if (sqlite3_open_v2(path.c_str(), &reader, SQLITE_OPEN_READONLY | SQLITE_OPEN_NOMUTEX, nullptr) != SQLITE_OK) {
        std::string msg = reader ? sqlite3_errmsg(reader) : "out of memory";
        sqlite3_close(reader);
        return Error{"", "cannot open database " + path + " for reading: " + msg, ErrorKind::io};
      }
      sqlite3_busy_timeout(reader, 10000);
      all_.push_back(reader);
    }
    // The last one is kept for data_version, with its statement prepared once.
    if (sqlite3_prepare_v2(all_.back(), "PRAGMA data_version", -1, &version_, nullptr) != SQLITE_OK)
      return Error{"", "cannot prepare PRAGMA data_version on " + path + ": " + sqlite3_errmsg(all_.back()), ErrorKind::io};
    free_.assign(all_.begin(), all_.end() - 1);
    return std::nullopt;
  }

  /// PRAGMA data_version on a connection of its own that only ever runs it: its value changes
  /// exactly when another connection committed.
  std::optional<std::uint64_t> data_version() {
    std::lock_guard lock(version_mutex_);
    if (!version_) return std::nullopt;
    std::optional<std::uint64_t> out;
    if (sqlite3_step(version_) == SQLITE_ROW) out = static_cast<std::uint64_t>(sqlite3_column_int64(version_, 0));
    // Reset at once: a stepped statement holds its read transaction open, and an open reader keeps
    // every checkpoint from passing its snapshot (the WAL would only grow).
    sqlite3_reset(version_);
    return out;
  }

  /// A free connection, waiting for one when all are lent.
  Lease lend() {
    std::unique_lock lock(mutex_);
    returned_.wait(lock, [this] { return !free_.empty(); });
    sqlite3* db = free_.back();
    free_.pop_back();
    return Lease(*this, db);
  }

 private:
  void give_back(sqlite3* db) {
    {
      std::lock_guard lock(mutex_);
      free_.push_back(db);
    }
    returned_.notify_one();
  }

  std::vector<sqlite3*> all_;
  std::vector<sqlite3*> free_;
  std::mutex mutex_;
  std::condition_variable returned_;
  sqlite3_stmt* version_ = nullptr;
  std::mutex version_mutex_;
};

Outcome<std::unique_ptr<Store>> Store::open(const std::string& path, const Clock& clock) {
  sqlite3* db = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                                 nullptr);
  if (rc != SQLITE_OK) {
    std::string msg = db ? sqlite3_errmsg(db) : "out of memory";
    sqlite3_close(db);
    return Error{"", "cannot open database " + path + ": " + msg, ErrorKind::io};
  }
  std::unique_ptr<Store> store(new Store(db, clock));
  try {
    store->migrate();
  } catch (const std::exception& e) {
    return Error{"", e.what(), ErrorKind::io};
  }
  // Read-only connections for the listings and status pages: a poller never waits behind a
  // worker's heartbeat or result transaction (fsync included), nor behind another poller.
  if (auto error = store->readers_->open(path)) return *error;
  return store;
}

Store::Store(sqlite3* db, const Clock& clock) : db_(db), readers_(std::make_unique<ReadConnections>()), clock_(clock) {}

Store::~Store() {
  readers_.reset();
  sqlite3_close(db_);
}

void Store::migrate() {
  sqlite3_busy_timeout(db_, 10000);
  exec_sql(db_, "PRAGMA journal_mode=WAL");
  exec_sql(db_, "PRAGMA synchronous=FULL");
  exec_sql(db_, "PRAGMA foreign_keys=ON");
  Tx tx(db_);
  exec_sql(db_, "CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL)");
  {
    // A database a newer ccmpd has migrated past this one's schema is left as it is: its rows
    // may mean what this code does not know (schema 3 jobs hold patches a schema-2 reader would
    // take for specs).
    Stmt v(db_, "SELECT value FROM meta WHERE key = 'schema_version'");
    if (v.step()) {
      const std::string text = v.text(0);
      const long found = std::strtol(text.c_str(), nullptr, 10);
      if (found > kSchemaVersion)
        throw std::runtime_error("the database has schema " + text + ", newer than this ccmpd's " + std::to_string(kSchemaVersion) +
                                 " (a newer ccmpd wrote it): not opened, so as not to misread or change it");
    }
  }
  exec_sql(db_, R"sql(
    CREATE TABLE IF NOT EXISTS jobs(
      id INTEGER PRIMARY KEY AUTOINCREMENT,
      spec_hash TEXT NOT NULL,
      spec TEXT NOT NULL,
      scene TEXT NOT NULL,
      status TEXT NOT NULL CHECK (status IN ('queued','running','succeeded','failed','cancelled')),
      attempts INTEGER NOT NULL DEFAULT 0,
      max_attempts INTEGER NOT NULL DEFAULT 3,
      progress REAL NOT NULL DEFAULT 0,
      stage TEXT NOT NULL DEFAULT '',
      error TEXT NOT NULL DEFAULT '',
      lease_owner TEXT NOT NULL DEFAULT '',
      lease_expires REAL NOT NULL DEFAULT 0,
      created_at REAL NOT NULL,
      started_at REAL NOT NULL DEFAULT 0,
      finished_at REAL NOT NULL DEFAULT 0);
    CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs(status, id);
    CREATE INDEX IF NOT EXISTS jobs_by_hash ON jobs(spec_hash);
    CREATE TABLE IF NOT EXISTS attempts(
      job_id INTEGER NOT NULL REFERENCES jobs(id),
      attempt INTEGER NOT NULL,
      owner TEXT NOT NULL,
      started_at REAL NOT NULL,
      finished_at REAL NOT NULL DEFAULT 0,
      outcome TEXT NOT NULL DEFAULT 'running',
      detail TEXT NOT NULL DEFAULT '',
      exit_code INTEGER NOT NULL DEFAULT -1,
      signal INTEGER NOT NULL DEFAULT 0,
      wall_s REAL NOT NULL DEFAULT 0,
      cpu_s REAL NOT NULL DEFAULT 0,
      max_rss_kb INTEGER NOT NULL DEFAULT 0,
      PRIMARY KEY(job_id, attempt));
    CREATE TABLE IF NOT EXISTS results(
      job_id INTEGER PRIMARY KEY REFERENCES jobs(id),
      attempt INTEGER NOT NULL,
      summary TEXT NOT NULL,
      result TEXT NOT NULL,
      h5_path TEXT NOT NULL,
      wall_s REAL NOT NULL,
      cpu_s REAL NOT NULL,
      max_rss_kb INTEGER NOT NULL,
      exit_code INTEGER NOT NULL,
      stored_at REAL NOT NULL);
    CREATE TABLE IF NOT EXISTS history(
      job_id INTEGER NOT NULL REFERENCES jobs(id),
      step INTEGER NOT NULL,
      record TEXT NOT NULL,
      PRIMARY KEY(job_id, step));
    CREATE TABLE IF NOT EXISTS studies(
      id INTEGER PRIMARY KEY AUTOINCREMENT,
      hash TEXT NOT NULL,
      doc TEXT NOT NULL,
      mode TEXT NOT NULL,
      created_at REAL NOT NULL);
    CREATE INDEX IF NOT EXISTS studies_by_hash ON studies(hash);
    CREATE TABLE IF NOT EXISTS study_points(
      study_id INTEGER NOT NULL REFERENCES studies(id),
      point INTEGER NOT NULL,
      job_id INTEGER NOT NULL REFERENCES jobs(id),
      vals TEXT NOT NULL,
      PRIMARY KEY(study_id, point));
    CREATE INDEX IF NOT EXISTS study_points_by_job ON study_points(job_id);
    INSERT OR IGNORE INTO meta(key, value) VALUES('schema_version', '1');
  )sql");
  // Schema 2: jobs.not_before, the earliest time a retried job may be claimed again (backoff).
  bool has_not_before = false;
  {
    Stmt cols(db_, "SELECT name FROM pragma_table_info('jobs')");
    while (cols.step()) has_not_before = has_not_before || cols.text(0) == "not_before";
  }
  if (!has_not_before) exec_sql(db_, "ALTER TABLE jobs ADD COLUMN not_before REAL NOT NULL DEFAULT 0");
  // ... and studies.cancelled_at: a cancelled study no longer needs its (shared) jobs.
  bool has_cancelled_at = false;
  {
    Stmt cols(db_, "SELECT name FROM pragma_table_info('studies')");
    while (cols.step()) has_cancelled_at = has_cancelled_at || cols.text(0) == "cancelled_at";
  }
  if (!has_cancelled_at) exec_sql(db_, "ALTER TABLE studies ADD COLUMN cancelled_at REAL NOT NULL DEFAULT 0");
  // Schema 3: a study's base spec stored once (spec_bases); a job with spec_base set holds in
  // jobs.spec the RFC 6902 patch from that base to its resolved spec. Older rows (spec_base NULL)
  // keep their full spec, which is read as it is.
  exec_sql(db_, R"sql(
    CREATE TABLE IF NOT EXISTS spec_bases(
      id INTEGER PRIMARY KEY AUTOINCREMENT,
      hash TEXT NOT NULL UNIQUE,
      doc TEXT NOT NULL);
  )sql");
  bool has_spec_base = false;
  {
    Stmt cols(db_, "SELECT name FROM pragma_table_info('jobs')");
    while (cols.step()) has_spec_base = has_spec_base || cols.text(0) == "spec_base";
  }
  if (!has_spec_base) exec_sql(db_, "ALTER TABLE jobs ADD COLUMN spec_base INTEGER REFERENCES spec_bases(id)");
  exec_sql(db_, ("UPDATE meta SET value = '" + std::to_string(kSchemaVersion) + "' WHERE key = 'schema_version'").c_str());
  tx.commit();
}

std::optional<std::uint64_t> Store::data_version() { return readers_->data_version(); }

bool Store::healthy() {
  // A read connection: the writer's lock is held through every commit's fsync, which waits behind
  // the job children's result files (~100 ms a commit under the load benchmark).
  const auto reader = readers_->lend();
  try {
    Stmt s(reader.db(), "SELECT count(*) FROM meta");
    return s.step();
  } catch (const std::exception&) {
    return false;
  }
}

namespace {

constexpr const char* kLiveJobByHash =
    "SELECT id FROM jobs WHERE spec_hash = ?1 AND status IN ('queued','running','succeeded') "
    "ORDER BY (status = 'succeeded') DESC, id DESC LIMIT 1";
constexpr const char* kInsertJob =
    "INSERT INTO jobs(spec_hash, spec, spec_base, scene, status, max_attempts, created_at) "
    "VALUES(?1, ?2, ?3, ?4, 'queued', ?5, ?6)";

std::optional<std::int64_t> live_job(Stmt& find, const std::string& hash) {
  find.reset().bind(1, hash);
  if (find.step()) return find.i64(0);
  return std::nullopt;
}

std::int64_t insert_job_row(sqlite3* db, Stmt& insert, const std::string& spec_hash, const std::string& spec_text,
                            std::optional<std::int64_t> base, const std::string& scene, int max_attempts, double now) {
  insert.reset().bind(1, spec_hash).bind(2, spec_text).bind(4, scene).bind(5, max_attempts).bind(6, now);
  if (base) insert.bind(3, *base);
  insert.exec();
  return sqlite3_last_insert_rowid(db);
}

// a and b print as the same text: json's == alone equates 1 with 1.0 and 0.0 with -0.0.
bool same_text(const json& a, const json& b) {
  if (a.is_number_float() != b.is_number_float()) return false;
  if (a.is_number_float()) return a == b && std::signbit(a.get<double>()) == std::signbit(b.get<double>());
  if (a.is_object() && b.is_object()) {
    if (a.size() != b.size()) return false;
    for (auto i = a.begin(), k = b.begin(); i != a.end(); ++i, ++k)
      if (i.key() != k.key() || !same_text(*i, *k)) return false;
    return true;
  }
  if (a.is_array() && b.is_array()) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i)
      if (!same_text(a[i], b[i])) return false;
    return true;
  }
  return a == b;
}

// The spec_bases row of a study: the one stored under hash (another study with the same first
// point), else doc stored now. Returns its id and the document the patches are taken against.
std::pair<std::int64_t, json> study_base(sqlite3* db, const std::string& hash, const json& doc) {
  Stmt find(db, "SELECT id, doc FROM spec_bases WHERE hash = ?1");
  find.bind(1, hash);
  if (find.step()) return {find.i64(0), find.js(1)};
  Stmt ins(db, "INSERT INTO spec_bases(hash, doc) VALUES(?1, ?2)");
  ins.bind(1, hash).bind(2, doc.dump());
  ins.exec();
  return {sqlite3_last_insert_rowid(db), doc};
}

}  // namespace

std::optional<std::int64_t> Store::live_job_by_hash(const std::string& hash) {
  Stmt find(db_, kLiveJobByHash);
  return live_job(find, hash);
}

std::int64_t Store::insert_job(const std::string& spec_hash, const std::string& spec_text,
                               std::optional<std::int64_t> base, const std::string& scene, int max_attempts) {
  Stmt insert(db_, kInsertJob);
  return insert_job_row(db_, insert, spec_hash, spec_text, base, scene, max_attempts, clock_.now());
}

SubmitOutcome Store::submit_job(const NewJob& job, bool force, int max_attempts) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  SubmitOutcome out;
  if (!force) {
    if (auto id = live_job_by_hash(job.spec_hash)) {
      out.id = *id;
      out.existing = true;
    }
  }
  if (!out.existing) out.id = insert_job(job.spec_hash, job.spec.dump(), std::nullopt, job.scene, max_attempts);
  Stmt s(db_, "SELECT status FROM jobs WHERE id = ?1");
  s.bind(1, out.id);
  if (s.step()) out.status = s.text(0);
  tx.commit();
  return out;
}

SubmitOutcome Store::submit_study(const std::string& hash, const json& doc, const std::string& mode,
                                  const std::vector<StudyPointInput>& points, bool force, int max_attempts) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  SubmitOutcome out;
  out.status = "submitted";
  if (!force) {
    Stmt s(db_, "SELECT id FROM studies WHERE hash = ?1 ORDER BY id DESC LIMIT 1");
    s.bind(1, hash);
    if (s.step()) {
      out.id = s.i64(0);
      out.existing = true;
      Stmt n(db_, "SELECT count(*) FROM study_points WHERE study_id = ?1");
      n.bind(1, out.id);
      n.step();
      out.points = n.i64(0);
      tx.commit();
      return out;
    }
  }
  const double now = clock_.now();
  Stmt s(db_, "INSERT INTO studies(hash, doc, mode, created_at) VALUES(?1, ?2, ?3, ?4)");
  s.bind(1, hash).bind(2, doc.dump()).bind(3, mode).bind(4, now);
  s.exec();
  out.id = sqlite3_last_insert_rowid(db_);
  Stmt find(db_, kLiveJobByHash);
  Stmt insert(db_, kInsertJob);
  Stmt add_point(db_, "INSERT INTO study_points(study_id, point, job_id, vals) VALUES(?1, ?2, ?3, ?4)");
  std::optional<std::pair<std::int64_t, json>> base;  // stored with the study's first new job
  // Without force, the job each spec hash got in this study: what live_job would find again (the
  // job found, or the one just inserted), without a query per repeated point.
  std::unordered_map<std::string, std::int64_t> job_of_hash;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const NewJob& job = *points[i].job;
    std::optional<std::int64_t> job_id;
    if (!force) {
      if (const auto it = job_of_hash.find(job.spec_hash); it != job_of_hash.end()) job_id = it->second;
      else job_id = live_job(find, job.spec_hash);
    }
    if (!job_id) {
      if (!base) base = study_base(db_, points.front().job->spec_hash, points.front().job->spec);
      // The patch is kept where it gives back the very text that was hashed (json::diff, by ==,
      // may leave a base's 1 where the spec has 1.0; parse_spec's resolved specs have no such pair).
      json patch = json::diff(base->second, job.spec);
      if (same_text(base->second.patch(patch), job.spec))
        job_id = insert_job_row(db_, insert, job.spec_hash, patch.dump(), base->first, job.scene, max_attempts, now);
      else
        job_id = insert_job_row(db_, insert, job.spec_hash, job.spec.dump(), std::nullopt, job.scene, max_attempts, now);
    }
    if (!force) job_of_hash.emplace(job.spec_hash, *job_id);
    add_point.reset().bind(1, out.id).bind(2, static_cast<std::int64_t>(i)).bind(3, *job_id).bind(4, points[i].values.dump());
    add_point.exec();
  }
  out.points = static_cast<std::int64_t>(points.size());
  tx.commit();
  return out;
}

std::optional<JobRow> Store::job(std::int64_t id) {
  const auto reader = readers_->lend();
  Stmt s(reader.db(), (std::string("SELECT ") + kJobColumns + ", " + kSpecColumns + " FROM jobs j" + kSpecJoin + " WHERE j.id = ?1").c_str());
  s.bind(1, id);
  if (!s.step()) return std::nullopt;
  JobRow row = read_job(s);
  row.spec = read_spec(s, kJobColumnCount);
  return row;
}

std::vector<JobRow> Store::jobs(const JobFilter& f) {
  const auto reader = readers_->lend();
  std::string sql = std::string("SELECT ") + kJobColumns + " FROM jobs j WHERE j.id > ?1";
  if (f.status) sql += " AND j.status = ?2";
  if (f.study) sql += " AND j.id IN (SELECT job_id FROM study_points WHERE study_id = ?3)";
  sql += " ORDER BY j.id LIMIT ?4";
  Stmt s(reader.db(), sql.c_str());
  s.bind(1, f.after_id);
  if (f.status) s.bind(2, std::string(to_string(*f.status)));
  if (f.study) s.bind(3, *f.study);
  s.bind(4, f.limit);
  std::vector<JobRow> out;
  while (s.step()) out.push_back(read_job(s));
  return out;
}

std::optional<StudyRow> Store::study(std::int64_t id) {
  const auto reader = readers_->lend();
  Stmt s(reader.db(), (std::string("SELECT ") + kStudyColumns + " FROM studies WHERE id = ?1").c_str());
  s.bind(1, id);
  if (!s.step()) return std::nullopt;
  return read_study(s);
}

std::vector<StudyRow> Store::studies() {
  const auto reader = readers_->lend();
  Stmt s(reader.db(), (std::string("SELECT ") + kStudyColumns + " FROM studies ORDER BY id DESC").c_str());
  std::vector<StudyRow> out;
  while (s.step()) out.push_back(read_study(s));
  return out;
}

std::vector<StudyPointRow> Store::study_points(std::int64_t study_id, std::int64_t offset, std::int64_t limit, ResultDetail detail) {
  const auto reader = readers_->lend();
  // The summary-only form selects NULL for r.result: parsing each point's result document (a crack
  // run's history of every step) was most of a status page's time.
  const std::string results = detail == ResultDetail::full ? std::string(kResultColumns) : kResultSummaryColumns;
  const std::string sql = std::string("SELECT p.point, p.vals, ") + kJobColumns + ", " + results +
                          " FROM study_points p JOIN jobs j ON j.id = p.job_id LEFT JOIN results r ON r.job_id = j.id"
                          " WHERE p.study_id = ?1 ORDER BY p.point LIMIT ?3 OFFSET ?2";
  Stmt s(reader.db(), sql.c_str());
  s.bind(1, study_id).bind(2, std::max<std::int64_t>(0, offset)).bind(3, limit < 0 ? std::int64_t(-1) : limit);
  std::vector<StudyPointRow> out;
  while (s.step()) {
    StudyPointRow row;
    row.point = static_cast<int>(s.i64(0));
    row.values = s.js(1);
    row.job = read_job(s, 2);
    if (!s.is_null(2 + kJobColumnCount)) row.result = read_result(s, 2 + kJobColumnCount);
    out.push_back(std::move(row));
  }
  return out;
}

StatusCounts Store::study_counts(std::int64_t study_id) {
  const auto reader = readers_->lend();
  Stmt s(reader.db(),
         "SELECT j.status, count(*) FROM study_points p JOIN jobs j ON j.id = p.job_id WHERE p.study_id = ?1 "
         "GROUP BY j.status");
  s.bind(1, study_id);
  StatusCounts out = zero_counts();
  while (s.step()) out[s.text(0)] = static_cast<int>(s.i64(1));
  return out;
}

SpecStorage Store::spec_storage() {
  std::lock_guard lock(mutex_);
  SpecStorage out;
  Stmt j(db_, "SELECT count(*), coalesce(sum(spec_base IS NULL), 0), coalesce(sum(length(CAST(spec AS BLOB))), 0) FROM jobs");
  j.step();
  out.jobs = j.i64(0);
  out.full_specs = j.i64(1);
  out.job_spec_bytes = j.i64(2);
  Stmt b(db_, "SELECT count(*), coalesce(sum(length(CAST(doc AS BLOB))), 0) FROM spec_bases");
  b.step();
  out.bases = b.i64(0);
  out.base_bytes = b.i64(1);
  return out;
}

std::optional<ResultRow> Store::result(std::int64_t job_id) {
  const auto reader = readers_->lend();
  Stmt s(reader.db(), (std::string("SELECT ") + kResultColumns + " FROM results r WHERE r.job_id = ?1").c_str());
  s.bind(1, job_id);
  if (s.step()) return read_result(s);
  return std::nullopt;
}

json Store::history(std::int64_t job_id) {
  const auto reader = readers_->lend();
  Stmt s(reader.db(), "SELECT record FROM history WHERE job_id = ?1 ORDER BY step");
  s.bind(1, job_id);
  json out = json::array();
  while (s.step()) out.push_back(s.js(0));
  return out;
}

int Store::result_count() {
  const auto reader = readers_->lend();
  Stmt s(reader.db(), "SELECT count(*) FROM results");
  s.step();
  return static_cast<int>(s.i64(0));
}

std::vector<std::string> Store::result_paths() {
  const auto reader = readers_->lend();
  Stmt s(reader.db(), "SELECT h5_path FROM results");
  std::vector<std::string> out;
  while (s.step()) out.push_back(s.text(0));
  return out;
}

std::optional<Claim> Store::claim(const std::string& owner, double lease_s) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  const double now = clock_.now();
  Stmt pick(db_, (std::string("SELECT j.id, j.spec_hash, j.attempts, ") + kSpecColumns + " FROM jobs j" + kSpecJoin +
                  " WHERE j.status = 'queued' AND j.not_before <= ?1 ORDER BY j.id LIMIT 1").c_str());
  pick.bind(1, now);
  if (!pick.step()) return std::nullopt;
  Claim c;
  c.job_id = pick.i64(0);
  c.spec_hash = pick.text(1);
  c.attempt = static_cast<int>(pick.i64(2)) + 1;
  c.spec = read_spec(pick, 3);
  c.owner = owner;
  Stmt up(db_,
          "UPDATE jobs SET status = 'running', attempts = ?2, lease_owner = ?3, lease_expires = ?4, progress = 0, "
          "stage = 'starting', started_at = ?5 WHERE id = ?1 AND status = 'queued'");
  up.bind(1, c.job_id).bind(2, c.attempt).bind(3, owner).bind(4, now + lease_s).bind(5, now);
  up.exec();
  if (sqlite3_changes(db_) != 1) return std::nullopt;
  Stmt at(db_, "INSERT OR REPLACE INTO attempts(job_id, attempt, owner, started_at) VALUES(?1, ?2, ?3, ?4)");
  at.bind(1, c.job_id).bind(2, c.attempt).bind(3, owner).bind(4, now);
  at.exec();
  tx.commit();
  return c;
}

bool Store::heartbeat(const Claim& c, double lease_s, double progress, const std::string& stage) {
  std::lock_guard lock(mutex_);
  Stmt s(db_,
         "UPDATE jobs SET lease_expires = ?4, progress = ?5, stage = ?6 "
         "WHERE id = ?1 AND status = 'running' AND attempts = ?2 AND lease_owner = ?3");
  s.bind(1, c.job_id).bind(2, c.attempt).bind(3, c.owner).bind(4, clock_.now() + lease_s).bind(5, progress).bind(6, stage);
  s.exec();
  return sqlite3_changes(db_) == 1;
}

namespace {

void finish_attempt(sqlite3* db, const Claim& c, double now, const std::string& outcome, const std::string& detail,
                    const RunStats& st) {
  Stmt s(db,
         "UPDATE attempts SET finished_at = ?3, outcome = ?4, detail = ?5, exit_code = ?6, signal = ?7, wall_s = ?8, "
         "cpu_s = ?9, max_rss_kb = ?10 WHERE job_id = ?1 AND attempt = ?2");
  s.bind(1, c.job_id).bind(2, c.attempt).bind(3, now).bind(4, outcome).bind(5, detail).bind(6, st.exit_code)
      .bind(7, st.signal).bind(8, st.wall_s).bind(9, st.cpu_s).bind(10, st.max_rss_kb);
  s.exec();
}

bool lease_holds(sqlite3* db, const Claim& c) {
  Stmt s(db, "SELECT 1 FROM jobs WHERE id = ?1 AND status = 'running' AND attempts = ?2 AND lease_owner = ?3");
  s.bind(1, c.job_id).bind(2, c.attempt).bind(3, c.owner);
  return s.step();
}

}  // namespace

bool Store::complete(const Claim& c, const ResultRecord& rec) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  if (!lease_holds(db_, c)) return false;
  {
    Stmt exists(db_, "SELECT 1 FROM results WHERE job_id = ?1");
    exists.bind(1, c.job_id);
    if (exists.step()) return false;  // never store a result twice
  }
  const double now = clock_.now();
  Stmt r(db_,
         "INSERT INTO results(job_id, attempt, summary, result, h5_path, wall_s, cpu_s, max_rss_kb, exit_code, stored_at) "
         "VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)");
  r.bind(1, c.job_id).bind(2, c.attempt).bind(3, rec.summary.dump()).bind(4, rec.result.dump()).bind(5, rec.h5_path)
      .bind(6, rec.stats.wall_s).bind(7, rec.stats.cpu_s).bind(8, rec.stats.max_rss_kb).bind(9, rec.stats.exit_code)
      .bind(10, now);
  r.exec();
  if (rec.history.is_array()) {
    for (std::size_t i = 0; i < rec.history.size(); ++i) {
      Stmt hs(db_, "INSERT INTO history(job_id, step, record) VALUES(?1, ?2, ?3)");
      hs.bind(1, c.job_id).bind(2, static_cast<std::int64_t>(i)).bind(3, rec.history[i].dump());
      hs.exec();
    }
  }
  Stmt j(db_,
         "UPDATE jobs SET status = 'succeeded', progress = 1, stage = 'done', error = '', finished_at = ?2, "
         "lease_owner = '', lease_expires = 0 WHERE id = ?1");
  j.bind(1, c.job_id).bind(2, now);
  j.exec();
  finish_attempt(db_, c, now, "succeeded", "", rec.stats);
  tx.commit();
  return true;
}

bool Store::fail(const Claim& c, const std::string& error, const RunStats& stats) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  if (!lease_holds(db_, c)) return false;
  const double now = clock_.now();
  Stmt j(db_,
         "UPDATE jobs SET status = 'failed', error = ?2, finished_at = ?3, lease_owner = '', lease_expires = 0 "
         "WHERE id = ?1");
  j.bind(1, c.job_id).bind(2, error).bind(3, now);
  j.exec();
  finish_attempt(db_, c, now, "failed", error, stats);
  tx.commit();
  return true;
}

RetryResult Store::retry_or_fail(const Claim& c, const std::string& error, const RunStats& stats, double backoff_s) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  if (!lease_holds(db_, c)) return RetryResult::lost;
  Stmt left(db_, "SELECT max_attempts FROM jobs WHERE id = ?1");
  left.bind(1, c.job_id);
  left.step();
  const int max_attempts = static_cast<int>(left.i64(0));
  const double now = clock_.now();
  if (c.attempt < max_attempts) {
    const std::string why = "attempt " + std::to_string(c.attempt) + " of " + std::to_string(max_attempts) + ": " + error;
    Stmt j(db_,
           "UPDATE jobs SET status = 'queued', error = ?2, not_before = ?3, progress = 0, stage = 'retrying', "
           "lease_owner = '', lease_expires = 0 WHERE id = ?1");
    j.bind(1, c.job_id).bind(2, why).bind(3, now + std::max(0.0, backoff_s));
    j.exec();
    finish_attempt(db_, c, now, "retried", error, stats);
    tx.commit();
    return RetryResult::requeued;
  }
  const std::string why = error + " (on every one of " + std::to_string(max_attempts) + " attempts)";
  Stmt j(db_,
         "UPDATE jobs SET status = 'failed', error = ?2, finished_at = ?3, lease_owner = '', lease_expires = 0 "
         "WHERE id = ?1");
  j.bind(1, c.job_id).bind(2, why).bind(3, now);
  j.exec();
  finish_attempt(db_, c, now, "failed", error, stats);
  tx.commit();
  return RetryResult::failed;
}

int Store::retry_failed_points(std::int64_t study_id, int max_attempts) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  struct Failed {
    int point;
    std::string spec_hash, spec_text, scene;  // spec_text: as stored (a patch when base is set)
    std::optional<std::int64_t> base;
  };
  std::vector<Failed> failed;
  {
    Stmt s(db_,
           "SELECT p.point, j.spec_hash, j.spec, j.scene, j.spec_base FROM study_points p JOIN jobs j ON j.id = p.job_id "
           "WHERE p.study_id = ?1 AND j.status = 'failed' ORDER BY p.point");
    s.bind(1, study_id);
    while (s.step()) {
      Failed f{static_cast<int>(s.i64(0)), s.text(1), s.text(2), s.text(3), std::nullopt};
      if (!s.is_null(4)) f.base = s.i64(4);
      failed.push_back(std::move(f));
    }
  }
  for (const auto& f : failed) {
    // A live job with the same spec (another study's rerun, say) serves; otherwise a new one.
    auto job_id = live_job_by_hash(f.spec_hash);
    if (!job_id) job_id = insert_job(f.spec_hash, f.spec_text, f.base, f.scene, max_attempts);
    Stmt u(db_, "UPDATE study_points SET job_id = ?3 WHERE study_id = ?1 AND point = ?2");
    u.bind(1, study_id).bind(2, f.point).bind(3, *job_id);
    u.exec();
  }
  tx.commit();
  return static_cast<int>(failed.size());
}

bool Store::release(const Claim& c, const std::string& why) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  if (!lease_holds(db_, c)) return false;
  Stmt j(db_,
         "UPDATE jobs SET status = 'queued', attempts = attempts - 1, progress = 0, stage = '', lease_owner = '', "
         "lease_expires = 0 WHERE id = ?1");
  j.bind(1, c.job_id);
  j.exec();
  Stmt a(db_, "DELETE FROM attempts WHERE job_id = ?1 AND attempt = ?2");
  a.bind(1, c.job_id).bind(2, c.attempt);
  a.exec();
  (void)why;
  tx.commit();
  return true;
}

CancelResult Store::cancel_job(std::int64_t id) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  Stmt s(db_, "SELECT status, attempts FROM jobs WHERE id = ?1");
  s.bind(1, id);
  if (!s.step()) return CancelResult::not_found;
  const auto status = parse_job_status(s.text(0));
  const auto attempt = s.i64(1);
  if (!status || is_final(*status)) return CancelResult::already_final;
  const double now = clock_.now();
  Stmt u(db_,
         "UPDATE jobs SET status = 'cancelled', finished_at = ?2, lease_owner = '', lease_expires = 0, "
         "error = 'cancelled by request' WHERE id = ?1");
  u.bind(1, id).bind(2, now);
  u.exec();
  if (status == JobStatus::running) {
    Stmt a(db_,
           "UPDATE attempts SET outcome = 'cancelled', finished_at = ?3 WHERE job_id = ?1 AND attempt = ?2 AND "
           "outcome = 'running'");
    a.bind(1, id).bind(2, attempt).bind(3, now);
    a.exec();
  }
  tx.commit();
  return CancelResult::cancelled;
}

int Store::cancel_study(std::int64_t id, int* kept_shared) {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  const double now = clock_.now();
  // The study's unfinished jobs that no other study still needs (one not cancelled): a job
  // deduplicated into several studies is reference-counted by their points.
  const std::string mine = "SELECT p.job_id FROM study_points p WHERE p.study_id = ?1";
  const std::string needed_elsewhere =
      "EXISTS (SELECT 1 FROM study_points p2 JOIN studies s2 ON s2.id = p2.study_id "
      "WHERE p2.job_id = j.id AND p2.study_id <> ?1 AND s2.cancelled_at = 0)";
  const std::string doomed = "SELECT j.id FROM jobs j WHERE j.id IN (" + mine +
                             ") AND j.status IN ('queued','running') AND NOT " + needed_elsewhere;
  if (kept_shared) {
    Stmt k(db_, ("SELECT count(*) FROM jobs j WHERE j.id IN (" + mine + ") AND j.status IN ('queued','running') AND " +
                 needed_elsewhere).c_str());
    k.bind(1, id);
    k.step();
    *kept_shared = static_cast<int>(k.i64(0));
  }
  {
    Stmt a(db_, ("UPDATE attempts SET outcome = 'cancelled', finished_at = ?2 WHERE outcome = 'running' AND job_id IN (" +
                 doomed + " AND j.status = 'running' AND j.attempts = attempts.attempt)").c_str());
    a.bind(1, id).bind(2, now);
    a.exec();
  }
  Stmt u(db_, ("UPDATE jobs SET status = 'cancelled', finished_at = ?2, lease_owner = '', lease_expires = 0, "
               "error = 'cancelled by request' WHERE id IN (" + doomed + ")").c_str());
  u.bind(1, id).bind(2, now);
  u.exec();
  const int n = sqlite3_changes(db_);
  Stmt st(db_, "UPDATE studies SET cancelled_at = ?2 WHERE id = ?1 AND cancelled_at = 0");
  st.bind(1, id).bind(2, now);
  st.exec();
  tx.commit();
  return n;
}

std::string Store::write_probe() {
  std::lock_guard lock(mutex_);
  try {
    Tx tx(db_);
    Stmt s(db_, "INSERT OR REPLACE INTO meta(key, value) VALUES('health_probe', ?1)");
    s.bind(1, std::to_string(clock_.now()));
    s.exec();
    tx.commit();
    return "";
  } catch (const std::exception& e) {
    return e.what();
  }
}

int Store::requeue_expired() {
  std::lock_guard lock(mutex_);
  Tx tx(db_);
  const double now = clock_.now();
  int n = 0;
  {
    Stmt a(db_,
           "UPDATE attempts SET outcome = 'lease_expired', finished_at = ?1 WHERE outcome = 'running' AND "
           "EXISTS (SELECT 1 FROM jobs j WHERE j.id = attempts.job_id AND j.status = 'running' AND "
           "j.attempts = attempts.attempt AND j.lease_expires < ?1)");
    a.bind(1, now);
    a.exec();
    Stmt f(db_,
           "UPDATE jobs SET status = 'failed', finished_at = ?1, lease_owner = '', lease_expires = 0, "
           "error = 'lease expired on every attempt (' || attempts || ' attempts)' "
           "WHERE status = 'running' AND lease_expires < ?1 AND attempts >= max_attempts");
    f.bind(1, now);
    f.exec();
    n += sqlite3_changes(db_);
    Stmt q(db_,
           "UPDATE jobs SET status = 'queued', progress = 0, stage = 'requeued (lease expired)', lease_owner = '', "
           "lease_expires = 0 WHERE status = 'running' AND lease_expires < ?1");
    q.bind(1, now);
    q.exec();
    n += sqlite3_changes(db_);
  }
  tx.commit();
  return n;
}

int Store::expire_foreign_leases(const std::string& owner_prefix) {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "UPDATE jobs SET lease_expires = 0 WHERE status = 'running' AND substr(lease_owner, 1, ?2) <> ?1");
  s.bind(1, owner_prefix).bind(2, static_cast<std::int64_t>(owner_prefix.size()));
  s.exec();
  return sqlite3_changes(db_);
}

json Store::attempts(std::int64_t job_id) {
  const auto reader = readers_->lend();
  Stmt s(reader.db(),
         "SELECT attempt, owner, started_at, finished_at, outcome, detail, exit_code, signal, wall_s, cpu_s, max_rss_kb "
         "FROM attempts WHERE job_id = ?1 ORDER BY attempt");
  s.bind(1, job_id);
  json out = json::array();
  while (s.step()) {
    out.push_back({{"attempt", s.i64(0)}, {"owner", s.text(1)}, {"started_at", s.f64(2)}, {"finished_at", s.f64(3)},
                   {"outcome", s.text(4)}, {"detail", s.text(5)}, {"exit_code", s.i64(6)}, {"signal", s.i64(7)},
                   {"wall_s", s.f64(8)}, {"cpu_s", s.f64(9)}, {"max_rss_kb", s.i64(10)}});
  }
  return out;
}

}  // namespace ccmpd::server
