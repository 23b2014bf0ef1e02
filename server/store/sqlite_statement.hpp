#pragma once
// Prepared statements, one-shot SQL and transactions on a sqlite3 handle, shared by the job store
// (store.cpp) and the baseline/comparison tables (baseline.cpp). SQLite failures are exceptions
// inside those files; each maps them to an Error (or HTTP 503) at its own boundary.
#include <sqlite3.h>

#include <cstdint>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace ccmpd::server::sql {

using json = nlohmann::json;

/// SQLite failures inside the store are exceptions; the HTTP layer maps them to 503.
[[noreturn]] inline void fail_sql(sqlite3* db, const std::string& what) {
  throw std::runtime_error("sqlite: " + what + ": " + (db ? sqlite3_errmsg(db) : "no database"));
}

class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) : db_(db) {
    if (sqlite3_prepare_v2(db, sql, -1, &st_, nullptr) != SQLITE_OK) fail_sql(db, std::string("prepare ") + sql);
  }
  ~Stmt() { sqlite3_finalize(st_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  Stmt& bind(int i, std::int64_t v) { check(sqlite3_bind_int64(st_, i, v)); return *this; }
  Stmt& bind(int i, int v) { check(sqlite3_bind_int64(st_, i, v)); return *this; }
  Stmt& bind(int i, double v) { check(sqlite3_bind_double(st_, i, v)); return *this; }
  Stmt& bind(int i, const std::string& v) {
    check(sqlite3_bind_text(st_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
    return *this;
  }
  Stmt& bind_null(int i) { check(sqlite3_bind_null(st_, i)); return *this; }
  /// Rewinds the statement and clears its bindings, so that one prepared statement serves a loop.
  Stmt& reset() {
    sqlite3_reset(st_);
    sqlite3_clear_bindings(st_);
    return *this;
  }

  /// True while a row is available.
  bool step() {
    const int rc = sqlite3_step(st_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    fail_sql(db_, "step");
  }
  void exec() { while (step()) {} }

  std::int64_t i64(int col) const { return sqlite3_column_int64(st_, col); }
  double f64(int col) const { return sqlite3_column_double(st_, col); }
  bool is_null(int col) const { return sqlite3_column_type(st_, col) == SQLITE_NULL; }
  std::string text(int col) const {
    const auto* p = sqlite3_column_text(st_, col);
    return p ? std::string(reinterpret_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(st_, col)))
             : std::string();
  }
  json js(int col) const {
    if (is_null(col)) return nullptr;
    return json::parse(text(col));
  }

 private:
  void check(int rc) { if (rc != SQLITE_OK) fail_sql(db_, "bind"); }
  sqlite3* db_;
  sqlite3_stmt* st_ = nullptr;
};

inline void exec_sql(sqlite3* db, const char* sql) {
  char* msg = nullptr;
  if (sqlite3_exec(db, sql, nullptr, nullptr, &msg) != SQLITE_OK) {
    std::string m = msg ? msg : "?";
    sqlite3_free(msg);
    throw std::runtime_error(std::string("sqlite: ") + m + " in: " + sql);
  }
}

/// BEGIN IMMEDIATE ... COMMIT, rolled back unless commit() ran.
class Tx {
 public:
  explicit Tx(sqlite3* db) : db_(db) { exec_sql(db_, "BEGIN IMMEDIATE"); }
  ~Tx() {
    if (!done_) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
  }
  void commit() { exec_sql(db_, "COMMIT"); done_ = true; }

 private:
  sqlite3* db_;
  bool done_ = false;
};

}  // namespace ccmpd::server::sql
