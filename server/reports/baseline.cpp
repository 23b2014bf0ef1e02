#include "reports/baseline.hpp"

#include <sqlite3.h>

#include <cctype>

#include <set>
#include <sstream>
#include <stdexcept>

#include "reports/compare.hpp"
#include "store/sqlite_statement.hpp"
#include "studies/report.hpp"
#include "studies/service.hpp"

namespace ccmpd::server {

namespace {

Error io_error(const std::string& what) { return Error{"", what, ErrorKind::io}; }

using Q = sql::Stmt;
constexpr auto exec = sql::exec_sql;

constexpr const char* kBaselineCols = "name, studies, code_versions, spec_hashes, snapshot, description, created_at";

BaselineRow read_baseline(const Q& q) {
  BaselineRow r;
  r.name = q.text(0);
  r.studies = q.js(1);
  r.code_versions = q.js(2);
  r.spec_hashes = q.js(3);
  r.snapshot = q.js(4);
  r.description = q.text(5);
  r.created_at = q.f64(6);
  return r;
}

constexpr const char* kComparisonCols = "id, baseline, candidate, verdict, run_time_verdict, doc, created_at";

ComparisonRow read_comparison(const Q& q) {
  ComparisonRow r;
  r.id = q.i64(0);
  r.baseline = q.text(1);
  r.candidate = q.js(2);
  r.verdict = q.text(3);
  r.run_time_verdict = q.text(4);
  r.doc = q.js(5);
  r.created_at = q.f64(6);
  return r;
}

}  // namespace

Outcome<std::unique_ptr<BaselineStore>> BaselineStore::open(const std::string& db_path, const Clock& clock) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(db_path.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX, nullptr) !=
      SQLITE_OK) {
    const std::string msg = db ? sqlite3_errmsg(db) : "out of memory";
    sqlite3_close(db);
    return io_error("cannot open database " + db_path + ": " + msg);
  }
  std::unique_ptr<BaselineStore> store(new BaselineStore(db, clock));
  try {
    sqlite3_busy_timeout(db, 10000);
    exec(db, "PRAGMA journal_mode=WAL");
    exec(db, "PRAGMA synchronous=FULL");
    exec(db, R"sql(
      CREATE TABLE IF NOT EXISTS baselines(
        name TEXT PRIMARY KEY,
        studies TEXT NOT NULL,
        code_versions TEXT NOT NULL,
        spec_hashes TEXT NOT NULL,
        snapshot TEXT NOT NULL,
        description TEXT NOT NULL DEFAULT '',
        created_at REAL NOT NULL);
      CREATE TABLE IF NOT EXISTS comparisons(
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        baseline TEXT NOT NULL,
        candidate TEXT NOT NULL,
        verdict TEXT NOT NULL,
        run_time_verdict TEXT NOT NULL,
        doc TEXT NOT NULL,
        created_at REAL NOT NULL);
    )sql");
  } catch (const std::exception& e) {
    return io_error(e.what());
  }
  return store;
}

BaselineStore::~BaselineStore() { sqlite3_close(db_); }

Outcome<BaselineRow> BaselineStore::create(const std::string& name, const json& snapshot, const std::string& description,
                                           bool replace) {
  BaselineRow row;
  row.name = name;
  row.snapshot = snapshot;
  row.description = description;
  row.code_versions = snapshot.value("code_versions", json::array());
  for (const auto& s : snapshot.value("studies", json::array())) {
    row.studies.push_back(s.value("study", ""));
    json hashes = json::array();
    for (const auto& p : s.value("points", json::array())) hashes.push_back(p.value("spec_sha256", ""));
    row.spec_hashes[s.value("name", s.value("study", ""))] = hashes;
  }
  row.created_at = clock_.now();
  std::lock_guard lock(mutex_);
  try {
    exec(db_, "BEGIN IMMEDIATE");
    Q exists(db_, "SELECT 1 FROM baselines WHERE name = ?1");
    exists.bind(1, name);
    if (exists.step() && !replace) {
      exec(db_, "ROLLBACK");
      return Error{"/name", "a baseline named " + name + " exists (pass replace: true to move it)", ErrorKind::resource};
    }
    Q ins(db_,
          "INSERT OR REPLACE INTO baselines(name, studies, code_versions, spec_hashes, snapshot, description, created_at) "
          "VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7)");
    ins.bind(1, name).bind(2, row.studies.dump()).bind(3, row.code_versions.dump()).bind(4, row.spec_hashes.dump())
        .bind(5, snapshot.dump()).bind(6, description).bind(7, row.created_at);
    ins.step();
    exec(db_, "COMMIT");
  } catch (const std::exception& e) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    return io_error(e.what());
  }
  return row;
}

std::optional<BaselineRow> BaselineStore::get(const std::string& name) {
  std::lock_guard lock(mutex_);
  Q q(db_, (std::string("SELECT ") + kBaselineCols + " FROM baselines WHERE name = ?1").c_str());
  q.bind(1, name);
  if (q.step()) return read_baseline(q);
  return std::nullopt;
}

std::vector<BaselineRow> BaselineStore::list() {
  std::lock_guard lock(mutex_);
  Q q(db_, (std::string("SELECT ") + kBaselineCols + " FROM baselines ORDER BY name").c_str());
  std::vector<BaselineRow> out;
  while (q.step()) out.push_back(read_baseline(q));
  return out;
}

bool BaselineStore::remove(const std::string& name) {
  std::lock_guard lock(mutex_);
  Q q(db_, "DELETE FROM baselines WHERE name = ?1");
  q.bind(1, name);
  q.step();
  return sqlite3_changes(db_) == 1;
}

Outcome<ComparisonRow> BaselineStore::add_comparison(const std::string& baseline, const json& doc) {
  ComparisonRow row;
  row.baseline = baseline;
  row.candidate = doc["candidate"].value("studies", json::array());
  row.verdict = doc.value("verdict", "");
  row.run_time_verdict = doc.value("run_time_verdict", "");
  row.created_at = clock_.now();
  std::lock_guard lock(mutex_);
  try {
    Q q(db_,
        "INSERT INTO comparisons(baseline, candidate, verdict, run_time_verdict, doc, created_at) VALUES(?1, ?2, ?3, ?4, ?5, ?6)");
    q.bind(1, baseline).bind(2, row.candidate.dump()).bind(3, row.verdict).bind(4, row.run_time_verdict).bind(5, std::string())
        .bind(6, row.created_at);
    q.step();
    row.id = sqlite3_last_insert_rowid(db_);
    row.doc = doc;
    row.doc["id"] = "c" + std::to_string(row.id);
    Q u(db_, "UPDATE comparisons SET doc = ?2 WHERE id = ?1");
    u.bind(1, row.id).bind(2, row.doc.dump());
    u.step();
  } catch (const std::exception& e) {
    return io_error(e.what());
  }
  return row;
}

std::optional<ComparisonRow> BaselineStore::comparison(std::int64_t id) {
  std::lock_guard lock(mutex_);
  Q q(db_, (std::string("SELECT ") + kComparisonCols + " FROM comparisons WHERE id = ?1").c_str());
  q.bind(1, id);
  if (q.step()) return read_comparison(q);
  return std::nullopt;
}

std::vector<ComparisonRow> BaselineStore::comparisons(int limit) {
  std::lock_guard lock(mutex_);
  Q q(db_, (std::string("SELECT ") + kComparisonCols + " FROM comparisons ORDER BY id DESC LIMIT ?1").c_str());
  q.bind(1, static_cast<std::int64_t>(limit));
  std::vector<ComparisonRow> out;
  while (q.step()) out.push_back(read_comparison(q));
  return out;
}

bool valid_baseline_name(const std::string& name) {
  if (name.empty() || name.size() > 64) return false;
  for (char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-')) return false;
  return parse_ref(name, 's') == 0;  // "s3" / "3" would read as a study
}

std::vector<std::int64_t> parse_study_list(const json& ref) {
  std::vector<std::string> parts;
  if (ref.is_string()) {
    std::stringstream in(ref.get<std::string>());
    std::string part;
    while (std::getline(in, part, ',')) parts.push_back(part);
  } else if (ref.is_array()) {
    for (const auto& r : ref) {
      if (!r.is_string()) return {};
      parts.push_back(r.get<std::string>());
    }
  } else if (ref.is_number_integer()) {
    parts.push_back(std::to_string(ref.get<std::int64_t>()));
  }
  std::vector<std::int64_t> ids;
  for (const auto& p : parts) {
    const auto id = parse_ref(p, 's');
    if (id <= 0) return {};
    ids.push_back(id);
  }
  return ids;
}

Outcome<json> snapshot_of(Store& store, const std::vector<std::int64_t>& ids, bool require_final) {
  std::vector<json> studies;
  std::vector<Error> errors;
  if (ids.empty()) return Error{"/study", "no study given", ErrorKind::invalid_spec};
  for (const auto id : ids) {
    auto study = store.study(id);
    if (!study) {
      errors.push_back(Error{"/study", "no study " + study_ref(id), ErrorKind::invalid_spec});
      continue;
    }
    const auto points = store.study_points(id);
    if (require_final)
      for (const auto& p : points)
        if (!is_final(p.job.status)) {
          errors.push_back(Error{"/study", "study " + study_ref(id) + " is not finished (point " + std::to_string(p.point) +
                                               " is " + to_string(p.job.status) + ")",
                                 ErrorKind::resource});
          break;
        }
    studies.push_back(study_snapshot(*study, points));
  }
  if (!errors.empty()) return errors;
  return snapshot_document(studies);
}

Outcome<Side> resolve_side(Store& store, BaselineStore& baselines, const json& ref, bool prefer_baseline) {
  Side side;
  if (ref.is_object() && ref.contains("studies")) {
    side.snapshot = ref;
    side.name = ref.value("name", "inline snapshot");
    for (const auto& s : ref["studies"]) side.studies.push_back(s.value("study", ""));
    return side;
  }
  if (ref.is_string() && prefer_baseline) {
    if (auto b = baselines.get(ref.get<std::string>())) {
      side.snapshot = b->snapshot;
      side.snapshot["name"] = b->name;
      side.name = b->name;
      side.studies = b->studies;
      return side;
    }
  }
  const auto ids = parse_study_list(ref);
  if (ids.empty())
    return Error{"", (prefer_baseline ? "no baseline and no study " : "no study ") + (ref.is_string() ? ref.get<std::string>() : ref.dump()),
                 ErrorKind::invalid_spec};
  auto snap = snapshot_of(store, ids, true);
  if (!snap) return snap.errors();
  side.snapshot = *snap;
  for (const auto id : ids) side.studies.push_back(study_ref(id));
  side.name = ref.is_string() ? ref.get<std::string>() : ref.dump();
  side.snapshot["name"] = side.name;
  return side;
}

Outcome<BaselineRow> create_baseline(Store& store, BaselineStore& baselines, const json& body) {
  if (!body.is_object()) return Error{"", "the body must be an object {\"name\", \"study\"}", ErrorKind::invalid_spec};
  std::vector<Error> errors;
  const json name = body.value("name", json());
  if (!name.is_string() || !valid_baseline_name(name.get<std::string>()))
    errors.push_back(Error{"/name", "must be 1-64 characters of A-Z a-z 0-9 . _ - and not a study id", ErrorKind::invalid_spec});
  json ref = body.contains("studies") ? body["studies"] : body.value("study", json());
  const auto ids = parse_study_list(ref);
  if (ids.empty())
    errors.push_back(Error{body.contains("studies") ? "/studies" : "/study", "must name finished studies: \"s3\", \"s3,s4\" or [\"s3\", \"s4\"]",
                           ErrorKind::invalid_spec});
  if (body.contains("replace") && !body["replace"].is_boolean())
    errors.push_back(Error{"/replace", "must be true or false", ErrorKind::invalid_spec});
  if (body.contains("description") && !body["description"].is_string())
    errors.push_back(Error{"/description", "must be a string", ErrorKind::invalid_spec});
  for (const auto& [k, v] : body.items())
    if (k != "name" && k != "study" && k != "studies" && k != "replace" && k != "description")
      errors.push_back(Error{"/" + k, "unknown key (allowed: name, study, studies, description, replace)", ErrorKind::invalid_spec});
  if (!errors.empty()) return errors;
  auto snap = snapshot_of(store, ids, true);
  if (!snap) return snap.errors();
  auto incomplete = snapshot_complete(*snap);
  if (!incomplete.empty()) return incomplete;
  return baselines.create(name.get<std::string>(), *snap, body.value("description", ""), body.value("replace", false));
}

json baseline_view(const BaselineRow& row, bool with_snapshot) {
  json v = {{"name", row.name},          {"studies", row.studies},         {"code_versions", row.code_versions},
            {"spec_hashes", row.spec_hashes}, {"description", row.description}, {"created_at", row.created_at}};
  int points = 0;
  for (const auto& s : row.snapshot.value("studies", json::array())) points += static_cast<int>(s.value("points", json::array()).size());
  v["points"] = points;
  v["links"] = {{"self", "/v1/baselines/" + row.name}};
  if (with_snapshot) v["snapshot"] = row.snapshot;
  return v;
}

}  // namespace ccmpd::server
