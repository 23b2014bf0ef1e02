#include "commands/nightly_commands.hpp"

#include <CLI/CLI.hpp>
#include <httplib.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <set>
#include <sstream>
#include <thread>

#include "reports/baseline.hpp"
#include "core/atomic_file.hpp"
#include "reports/compare.hpp"
#include "store/h5_result.hpp"
#include "jobs/launcher.hpp"
#include "studies/report.hpp"
#include "studies/service.hpp"
#include "jobs/slurm_executor.hpp"
#include "store/store.hpp"
#include "store/text_file.hpp"
#include "jobs/worker.hpp"

namespace ccmpd::server {

namespace {

namespace fs = std::filesystem;

constexpr int exit_ok = 0, exit_regression = 1, exit_invalid = 2, exit_unavailable = 3, exit_timeout = 5;

int exit_for(const std::vector<Error>& errors) {
  if (errors.empty()) return exit_regression;
  switch (errors.front().kind) {
    case ErrorKind::invalid_spec: return exit_invalid;
    default: return exit_unavailable;
  }
}

int print_errors(const std::vector<Error>& errors, const std::string& what) {
  for (const auto& e : errors)
    std::fprintf(stderr, "ccmpd: %s: %s%s\n", what.c_str(), e.pointer.empty() ? "" : (e.pointer + ": ").c_str(), e.reason.c_str());
  return exit_for(errors);
}

Outcome<json> read_json_file(const std::string& path) {
  const auto text = read_file(path);
  if (!text) return Error{"", "cannot read " + path, ErrorKind::invalid_spec};
  json doc = json::parse(*text, nullptr, false);
  if (doc.is_discarded()) return Error{"", path + " is not valid JSON", ErrorKind::invalid_spec};
  return doc;
}

/// Creates the parent directories, then write_file_atomic.
bool write_file(const std::string& path, const std::string& text) {
  std::error_code ec;
  const fs::path p(path);
  if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
  return write_file_atomic(path, text).ok();
}

/// A side given on the command line: a snapshot file when such a file exists, else a name/ref.
Outcome<json> side_argument(const std::string& text) {
  if (text.find('/') != std::string::npos || (text.size() > 5 && text.compare(text.size() - 5, 5, ".json") == 0)) {
    if (fs::exists(text)) return read_json_file(text);
  }
  return json(text);
}

// ---------------------------------------------------------------- backends

/// Where baselines, studies and comparisons live: a data directory or a server.
class Backend {
 public:
  virtual ~Backend() = default;
  virtual Outcome<json> create_baseline(const json& body) = 0;
  virtual Outcome<json> baselines() = 0;
  virtual Outcome<json> baseline(const std::string& name) = 0;  // null when there is none
  virtual Outcome<json> compare(const json& body) = 0;
  virtual Outcome<json> snapshot(const std::string& study) = 0;
  /// Submits the studies (always a fresh run: ?force=true) and waits for them.
  virtual Outcome<std::vector<std::string>> run_studies(const std::vector<json>& studies, double timeout_s, bool quiet) = 0;
};

class HttpBackend final : public Backend {
 public:
  HttpBackend(const std::string& url, std::string token) : client_(url), token_(std::move(token)) {
    client_.set_connection_timeout(10, 0);
    client_.set_read_timeout(600, 0);
  }

  Outcome<json> create_baseline(const json& body) override { return post("/v1/baselines", body); }
  Outcome<json> baselines() override { return get("/v1/baselines"); }
  Outcome<json> baseline(const std::string& name) override {
    auto r = get("/v1/baselines/" + name);
    if (!r && status_ == 404) return json();
    return r;
  }
  Outcome<json> compare(const json& body) override { return post("/v1/comparisons", body); }
  Outcome<json> snapshot(const std::string& study) override { return get("/v1/studies/" + study + "/snapshot"); }

  Outcome<std::vector<std::string>> run_studies(const std::vector<json>& studies, double timeout_s, bool quiet) override {
    std::vector<std::string> ids;
    for (const auto& s : studies) {
      auto r = post("/v1/studies?force=true", s);
      if (!r) return r.errors();
      ids.push_back((*r)["id"].get<std::string>());
      if (!quiet) std::fprintf(stderr, "ccmpd: nightly: submitted %s as %s (%zu points)\n", s.value("name", "?").c_str(), ids.back().c_str(),
                               static_cast<std::size_t>((*r).value("points", 0)));
    }
    const auto t0 = std::chrono::steady_clock::now();
    std::string last;
    while (true) {
      int done = 0, total = 0, failed = 0;
      bool all = true;
      for (const auto& id : ids) {
        auto st = get("/v1/studies/" + id);
        if (!st) return st.errors();
        all = all && (*st).value("done", false);
        const json counts = (*st).value("counts", json::object());
        for (const auto& [k, v] : counts.items()) {
          total += v.get<int>();
          const auto status = parse_job_status(k);
          if (status == JobStatus::succeeded) done += v.get<int>();
          if (status == JobStatus::failed || status == JobStatus::cancelled) failed += v.get<int>();
        }
      }
      const std::string line = std::to_string(done) + "/" + std::to_string(total) + " succeeded, " + std::to_string(failed) + " failed";
      if (!quiet && line != last) std::fprintf(stderr, "ccmpd: nightly: %s\n", line.c_str());
      last = line;
      if (all) return ids;
      if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > timeout_s)
        return Error{"", "the studies did not finish within " + std::to_string(timeout_s) + " s (" + line + ")", ErrorKind::cancelled};
      std::this_thread::sleep_for(std::chrono::seconds(2));
    }
  }

 private:
  Outcome<json> answer(const httplib::Result& r, const std::string& what) {
    if (!r) {
      status_ = 0;
      return Error{"", what + ": the server cannot be reached (" + httplib::to_string(r.error()) + ")", ErrorKind::io};
    }
    status_ = r->status;
    json body = json::parse(r->body, nullptr, false);
    if (r->status >= 200 && r->status < 300) {
      if (body.is_discarded()) return Error{"", what + ": the answer is not JSON", ErrorKind::io};
      return body;
    }
    std::vector<Error> errors;
    const ErrorKind kind = r->status == 409 ? ErrorKind::resource : (r->status >= 500 || r->status == 401) ? ErrorKind::io : ErrorKind::invalid_spec;
    if (!body.is_discarded() && body.contains("errors"))
      for (const auto& e : body["errors"]) errors.push_back(Error{e.value("pointer", ""), e.value("detail", ""), kind});
    if (errors.empty())
      errors.push_back(Error{"", what + ": HTTP " + std::to_string(r->status) + " " + (body.is_discarded() ? r->body : body.value("detail", "")), kind});
    return errors;
  }
  httplib::Headers headers() const {
    httplib::Headers h;
    if (!token_.empty()) h.emplace("Authorization", "Bearer " + token_);
    return h;
  }
  Outcome<json> get(const std::string& path) { return answer(client_.Get(path.c_str(), headers()), "GET " + path); }
  Outcome<json> post(const std::string& path, const json& body) {
    return answer(client_.Post(path.c_str(), headers(), body.dump(), "application/json"), "POST " + path);
  }

  httplib::Client client_;
  std::string token_;
  int status_ = 0;
};

/// A data directory opened directly. Reading and naming baselines needs no lock (SQLite handles
/// concurrent connections); running studies takes the directory's lock like `ccmpd study`.
class LocalBackend final : public Backend {
 public:
  LocalBackend(std::string dir, int workers, double job_timeout_s) : dir_(std::move(dir)), workers_(workers), job_timeout_s_(job_timeout_s) {}

  std::vector<Error> open() {
    if (!fs::exists(dir_ + "/ccmpd.sqlite") && !running_) return {Error{"", "no data directory at " + dir_ + " (no ccmpd.sqlite)", ErrorKind::invalid_spec}};
    auto s = Store::open(dir_ + "/ccmpd.sqlite", clock_);
    if (!s) return s.errors();
    store_ = std::move(*s);
    auto b = BaselineStore::open(dir_ + "/ccmpd.sqlite", clock_);
    if (!b) return b.errors();
    baselines_ = std::move(*b);
    return {};
  }

  Outcome<json> create_baseline(const json& body) override {
    auto row = ccmpd::server::create_baseline(*store_, *baselines_, body);
    if (!row) return row.errors();
    return baseline_view(*row, false);
  }
  Outcome<json> baselines() override {
    json list = json::array();
    for (const auto& r : baselines_->list()) list.push_back(baseline_view(r, false));
    return json{{"baselines", list}};
  }
  Outcome<json> baseline(const std::string& name) override {
    auto r = baselines_->get(name);
    return r ? baseline_view(*r, true) : json();
  }
  Outcome<json> compare(const json& body) override {
    auto tol = parse_tolerances(body.value("tolerances", json()));
    if (!tol) return tol.errors();
    auto base = resolve_side(*store_, *baselines_, body["baseline"], true);
    if (!base) return base.errors();
    auto cand = resolve_side(*store_, *baselines_, body["candidate"], false);
    if (!cand) return cand.errors();
    json cmp = compare_snapshots(base->snapshot, cand->snapshot, *tol);
    auto row = baselines_->add_comparison(base->name, cmp);
    if (!row) return row.errors();
    return row->doc;
  }
  Outcome<json> snapshot(const std::string& study) override {
    return snapshot_of(*store_, parse_study_list(json(study)), false);
  }

  Outcome<std::vector<std::string>> run_studies(const std::vector<json>& studies, double timeout_s, bool quiet) override {
    auto d = DataDir::open(dir_);
    if (!d) return d.errors();
    data_ = std::move(*d);
    running_ = true;
    data_->clean_scratch();
    if (auto errors = open(); !errors.empty()) return errors;
    char host[256] = "host";
    ::gethostname(host, sizeof host - 1);
    const std::string owner = std::string(host) + ":" + std::to_string(::getpid()) + ":nightly";
    store_->expire_foreign_leases(owner);
    store_->requeue_expired();
    std::vector<std::string> ids;
    std::vector<std::int64_t> nums;
    for (const auto& s : studies) {
      auto submitted = submit_study(*store_, s, true);
      if (!submitted) return submitted.errors();
      nums.push_back(submitted->id);
      ids.push_back(study_ref(submitted->id));
      if (!quiet) std::fprintf(stderr, "ccmpd: nightly: submitted %s as %s\n", s.value("name", "?").c_str(), ids.back().c_str());
    }
    Hdf5ResultWriter writer(data_->results_dir());
    WorkerConfig config;
    config.work_dir = data_->work_dir();
    config.engine = self_executable();
    config.lease_s = 10.0;
    config.heartbeat_s = 1.0;
    config.limits.wall_s = job_timeout_s_;
    config.limits.cpu_s = job_timeout_s_ + 5.0;
#if defined(__SANITIZE_ADDRESS__)
    config.limits.memory_bytes = 0;
#endif
    WorkerPool pool(data_->db_path(), launcher_, writer, clock_, config, workers_, owner);
    pool.start();
    const auto t0 = std::chrono::steady_clock::now();
    std::string last;
    Outcome<std::vector<std::string>> out = ids;
    while (true) {
      int done = 0, total = 0, failed = 0;
      bool all = true;
      for (const auto id : nums) {
        const StatusCounts counts = store_->study_counts(id);
        for (const auto& [k, v] : counts) total += v;
        done += count_of(counts, JobStatus::succeeded);
        failed += count_of(counts, JobStatus::failed) + count_of(counts, JobStatus::cancelled);
        all = all && all_final(counts);
      }
      const std::string line = std::to_string(done) + "/" + std::to_string(total) + " succeeded, " + std::to_string(failed) + " failed";
      if (!quiet && line != last) std::fprintf(stderr, "ccmpd: nightly: %s\n", line.c_str());
      last = line;
      if (all) break;
      if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > timeout_s) {
        for (const auto id : nums) store_->cancel_study(id);
        out = Error{"", "the studies did not finish within " + std::to_string(timeout_s) + " s (" + line + "); cancelled", ErrorKind::cancelled};
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(300));
    }
    pool.stop();
    return out;
  }

 private:
  std::string dir_;
  int workers_;
  double job_timeout_s_;
  bool running_ = false;
  SystemClock clock_;
  PosixLauncher launcher_;
  std::unique_ptr<DataDir> data_;
  std::unique_ptr<Store> store_;
  std::unique_ptr<BaselineStore> baselines_;
};

// ---------------------------------------------------------------- the nightly suite

/// jobs/nightly.json: {"name", "studies": [path | study | {"name", "base": path, ...}], "tolerances": path | object}.
/// Paths are relative to the suite file.
struct Suite {
  std::string name;
  std::vector<json> studies;
  json tolerances;
};

Outcome<Suite> load_suite(const std::string& path) {
  auto doc = read_json_file(path);
  if (!doc) return doc.errors();
  const fs::path dir = fs::path(path).parent_path();
  Suite suite;
  std::vector<Error> errors;
  if (!doc->is_object() || !doc->contains("studies") || !(*doc)["studies"].is_array() || (*doc)["studies"].empty())
    return Error{"/studies", "the nightly suite needs a non-empty array of studies", ErrorKind::invalid_spec};
  suite.name = doc->value("name", "nightly");
  std::set<std::string> names;
  for (std::size_t i = 0; i < (*doc)["studies"].size(); ++i) {
    const json& entry = (*doc)["studies"][i];
    const std::string ptr = "/studies/" + std::to_string(i);
    json study;
    if (entry.is_string()) {
      auto s = read_json_file((dir / entry.get<std::string>()).string());
      if (!s) { errors.push_back(Error{ptr, s.errors().front().reason, ErrorKind::invalid_spec}); continue; }
      study = *s;
    } else if (entry.is_object()) {
      study = entry;
      if (study.contains("base") && study["base"].is_string()) {
        auto b = read_json_file((dir / study["base"].get<std::string>()).string());
        if (!b) { errors.push_back(Error{ptr + "/base", b.errors().front().reason, ErrorKind::invalid_spec}); continue; }
        study["base"] = *b;
        if (study["base"].contains("description") && !study.contains("description")) study["description"] = study["base"]["description"];
      }
    } else {
      errors.push_back(Error{ptr, "must be a study file path or a study object", ErrorKind::invalid_spec});
      continue;
    }
    const std::string name = study.value("name", "");
    if (name.empty()) errors.push_back(Error{ptr + "/name", "every study of the suite needs a name (studies are matched by name)", ErrorKind::invalid_spec});
    else if (!names.insert(name).second) errors.push_back(Error{ptr + "/name", "the name " + name + " is used twice", ErrorKind::invalid_spec});
    suite.studies.push_back(study);
  }
  if (doc->contains("tolerances")) {
    const json& t = (*doc)["tolerances"];
    if (t.is_string()) {
      auto tf = read_json_file((dir / t.get<std::string>()).string());
      if (!tf) errors.push_back(Error{"/tolerances", tf.errors().front().reason, ErrorKind::invalid_spec});
      else suite.tolerances = *tf;
    } else suite.tolerances = t;
  }
  if (!errors.empty()) return errors;
  return suite;
}

std::string utc_stamp() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y%m%dT%H%M%SZ", &tm);
  return buf;
}

void print_summary(const json& cmp) {
  const json c = cmp.value("counts", json::object());
  std::fprintf(stderr, "ccmpd: compare: %s: %d point(s), %d metric(s) checked, %d out of tolerance; accuracy %s, run time %s\n",
               cmp.value("id", std::string("comparison")).c_str(), c.value("points", 0), c.value("metrics_checked", 0),
               c.value("metrics_failed", 0), cmp.value("verdict", "?").c_str(), cmp.value("run_time_verdict", "?").c_str());
  int shown = 0;
  for (const auto& a : cmp.value("accuracy_regressions", json::array())) {
    if (++shown > 10) { std::fprintf(stderr, "  ...\n"); break; }
    std::fprintf(stderr, "  accuracy: %s point %s %s: baseline %s candidate %s%s\n", a.value("study", "").c_str(),
                 a.value("point", json()).dump().c_str(), a.value("metric", "").c_str(), a.value("baseline", json()).dump().c_str(),
                 a.value("candidate", json()).dump().c_str(), a.contains("reason") ? (" (" + a["reason"].get<std::string>() + ")").c_str() : "");
  }
  for (const auto& s : cmp.value("run_time_regressions", json::array()))
    std::fprintf(stderr, "  run time: %s point %s: %.3g s -> %.3g s (x%.3g)\n", s.value("study", "").c_str(), s.value("point", json()).dump().c_str(),
                 s.value("baseline_s", 0.0), s.value("candidate_s", 0.0), s.value("ratio", 0.0));
}

std::string read_token(const std::string& file) {
  if (file.empty()) return {};
  std::string t = read_text(file);
  while (!t.empty() && std::isspace(static_cast<unsigned char>(t.back()))) t.pop_back();
  return t;
}

// ---------------------------------------------------------------- commands

struct Where {
  std::string data = "./ccmpd-data";
  std::string server;
  std::string token_file;
  void add(CLI::App* cmd) {
    cmd->add_option("--data", data, "data directory (used when --server is not given)")->capture_default_str();
    cmd->add_option("--server", server, "service URL, e.g. http://127.0.0.1:8080");
    cmd->add_option("--token-file", token_file, "bearer token for the server's POST endpoints");
  }
};

class Commands final : public ServiceCommands {
 public:
  explicit Commands(CLI::App& app) {
    baseline_ = app.add_subcommand("baseline", "Name finished studies as a baseline; list and show baselines");
    baseline_->require_subcommand(1);
    b_create_ = baseline_->add_subcommand("create", "Name a finished study (or several: s3,s4) as baseline NAME");
    b_create_->add_option("name", name_, "baseline name")->required();
    b_create_->add_option("study", study_, "study id(s): s3 or s3,s4,s5")->required();
    b_create_->add_option("--description", description_, "free text kept with the baseline");
    b_create_->add_flag("--replace", replace_, "move an existing baseline of that name");
    where_b_create_.add(b_create_);
    b_list_ = baseline_->add_subcommand("list", "List baselines");
    where_b_list_.add(b_list_);
    b_show_ = baseline_->add_subcommand("show", "Print a baseline with its snapshot");
    b_show_->add_option("name", name_, "baseline name")->required();
    where_b_show_.add(b_show_);

    compare_ = app.add_subcommand("compare", "Compare a candidate study against a baseline: verdict per point and metric");
    compare_->add_option("baseline", baseline_ref_, "baseline name, study id(s) (s3,s4) or a snapshot file")->required();
    compare_->add_option("candidate", candidate_ref_, "study id(s) or a snapshot file")->required();
    compare_->add_option("--tolerances", tolerances_file_, "tolerances file (JSON: default, metrics, run_time)");
    compare_->add_option("--html", html_, "write the self-contained HTML report here");
    compare_->add_option("--json", json_out_, "write the comparison JSON here (default: stdout)");
    compare_->add_flag("--fail-on-slowdown", fail_on_slowdown_, "exit 4 on a run-time regression");
    compare_->add_flag("-q,--quiet", quiet_, "no summary on stderr");
    where_compare_.add(compare_);

    snapshot_ = app.add_subcommand("snapshot", "Print the snapshot (the form a baseline keeps) of studies");
    snapshot_->add_option("study", study_, "study id(s): s3 or s3,s4")->required();
    where_snapshot_.add(snapshot_);

    nightly_ = app.add_subcommand("nightly", "Run the nightly suite, compare it against a baseline, write the report");
    nightly_->add_option("--baseline", baseline_ref_, "baseline name")->required();
    nightly_->add_option("--suite", suite_, "the nightly suite")->capture_default_str();
    nightly_->add_option("--tolerances", tolerances_file_, "tolerances file (default: the suite's)");
    nightly_->add_option("--report-dir", report_dir_, "where STAMP-comparison.{json,html} and latest.{json,html} go")->capture_default_str();
    nightly_->add_option("--workers", workers_, "local workers (without --server)")->capture_default_str()->check(CLI::Range(1, 256));
    nightly_->add_option("--timeout", timeout_s_, "give up (exit 5) when the suite is not done after this many seconds")
        ->capture_default_str()->check(CLI::Range(1.0, 1e7));
    nightly_->add_option("--job-timeout", job_timeout_s_, "wall-time limit per job (without --server)")->capture_default_str();
    nightly_->add_flag("--init", init_, "when the baseline does not exist, name this run as the baseline (exit 0)");
    nightly_->add_flag("--promote", promote_, "when the comparison passes, move the baseline to this run");
    nightly_->add_flag("--fail-on-slowdown", fail_on_slowdown_, "exit 4 on a run-time regression");
    nightly_->add_flag("-q,--quiet", quiet_, "less on stderr");
    where_nightly_.add(nightly_);

    task_ = app.add_subcommand("slurm-task", "Run one task of a Slurm chunk (used by the job arrays of `serve --executor slurm`)");
    task_->add_option("manifest", manifest_, "the chunk's manifest.json")->required();
    task_->add_option("--index", task_index_, "task index (default: $SLURM_ARRAY_TASK_ID)");
  }

  bool selected() const override {
    return baseline_->parsed() || compare_->parsed() || snapshot_->parsed() || nightly_->parsed() || task_->parsed();
  }

  int run() override {
    ::signal(SIGPIPE, SIG_IGN);
    if (task_->parsed()) return slurm_task();
    if (nightly_->parsed()) return nightly();
    if (compare_->parsed()) return compare();
    if (snapshot_->parsed()) return simple(where_snapshot_, [&](Backend& b) { return b.snapshot(study_); });
    if (b_create_->parsed())
      return simple(where_b_create_, [&](Backend& b) {
        json body = {{"name", name_}, {"studies", parse_list(study_)}, {"replace", replace_}};
        if (!description_.empty()) body["description"] = description_;
        return b.create_baseline(body);
      });
    if (b_list_->parsed()) return simple(where_b_list_, [&](Backend& b) { return b.baselines(); });
    return simple(where_b_show_, [&](Backend& b) -> Outcome<json> {
      auto r = b.baseline(name_);
      if (r && r->is_null()) return Error{"", "no baseline " + name_, ErrorKind::invalid_spec};
      return r;
    });
  }

 private:
  static json parse_list(const std::string& text) {
    json list = json::array();
    std::stringstream in(text);
    std::string part;
    while (std::getline(in, part, ',')) list.push_back(part);
    return list;
  }

  static Outcome<std::unique_ptr<Backend>> backend(const Where& w, bool must_exist) {
    if (!w.server.empty()) return std::unique_ptr<Backend>(std::make_unique<HttpBackend>(w.server, read_token(w.token_file)));
    auto local = std::make_unique<LocalBackend>(w.data, 1, 3600.0);
    if (must_exist)
      if (auto errors = local->open(); !errors.empty()) return errors;
    return std::unique_ptr<Backend>(std::move(local));
  }

  template <class F>
  int simple(const Where& w, F&& f) {
    auto b = backend(w, true);
    if (!b) return print_errors(b.errors(), "baseline");
    auto r = f(**b);
    if (!r) return print_errors(r.errors(), "ccmpd");
    std::cout << r->dump(2) << std::endl;
    return exit_ok;
  }

  Outcome<json> tolerances(const json& fallback) const {
    if (tolerances_file_.empty()) return fallback;
    return read_json_file(tolerances_file_);
  }

  int write_reports(const json& cmp, const std::string& json_path, const std::string& html_path) const {
    if (!json_path.empty() && !write_file(json_path, cmp.dump(2) + "\n")) {
      std::fprintf(stderr, "ccmpd: cannot write %s\n", json_path.c_str());
      return exit_unavailable;
    }
    if (!html_path.empty() && !write_file(html_path, comparison_html(cmp))) {
      std::fprintf(stderr, "ccmpd: cannot write %s\n", html_path.c_str());
      return exit_unavailable;
    }
    return exit_ok;
  }

  int compare() {
    auto tol = tolerances(json());
    if (!tol) return print_errors(tol.errors(), "compare");
    auto parsed = parse_tolerances(*tol);
    if (!parsed) return print_errors(parsed.errors(), "compare: tolerances " + tolerances_file_);
    auto base = side_argument(baseline_ref_);
    if (!base) return print_errors(base.errors(), "compare");
    auto cand = side_argument(candidate_ref_);
    if (!cand) return print_errors(cand.errors(), "compare");
    Outcome<json> cmp = json();
    const auto is_snapshot = [](const json& side) { return side.is_object() && side.contains("studies"); };
    if (where_compare_.server.empty() && is_snapshot(*base) && is_snapshot(*cand) && !fs::exists(where_compare_.data + "/ccmpd.sqlite")) {
      // Two snapshot files and no data directory: nothing to look up and nowhere to record the
      // comparison, so it is made here (a data directory, when there is one, records it as before).
      json b = *base, c = *cand;
      if (!b.contains("name")) b["name"] = baseline_ref_;
      if (!c.contains("name")) c["name"] = candidate_ref_;
      cmp = compare_snapshots(b, c, *parsed);
    } else {
      auto b = backend(where_compare_, true);
      if (!b) return print_errors(b.errors(), "compare");
      cmp = (*b)->compare({{"baseline", *base}, {"candidate", *cand}, {"tolerances", *tol}});
    }
    if (!cmp) return print_errors(cmp.errors(), "compare");
    if (int rc = write_reports(*cmp, json_out_, html_); rc != 0) return rc;
    if (json_out_.empty()) std::cout << cmp->dump(2) << std::endl;
    if (!quiet_) print_summary(*cmp);
    return comparison_exit_code(*cmp, fail_on_slowdown_);
  }

  int nightly() {
    auto suite = load_suite(suite_);
    if (!suite) return print_errors(suite.errors(), "nightly: suite " + suite_);
    auto tol = tolerances(suite->tolerances);
    if (!tol) return print_errors(tol.errors(), "nightly");
    if (auto parsed = parse_tolerances(*tol); !parsed) return print_errors(parsed.errors(), "nightly: tolerances");
    if (!valid_baseline_name(baseline_ref_))
      return print_errors({Error{"--baseline", "not a valid baseline name: " + baseline_ref_, ErrorKind::invalid_spec}}, "nightly");
    std::unique_ptr<Backend> b;
    if (!where_nightly_.server.empty()) b = std::make_unique<HttpBackend>(where_nightly_.server, read_token(where_nightly_.token_file));
    else b = std::make_unique<LocalBackend>(where_nightly_.data, workers_, job_timeout_s_);
    // The baseline must exist before anything runs (unless --init), so a typo costs nothing.
    Outcome<json> existing = json();
    if (where_nightly_.server.empty() && !init_ && !fs::exists(where_nightly_.data + "/ccmpd.sqlite"))
      return print_errors({Error{"", "no baseline " + baseline_ref_ + " (no store in " + where_nightly_.data +
                                         "; run once with --init to create it)", ErrorKind::invalid_spec}}, "nightly");
    if (where_nightly_.server.empty() && fs::exists(where_nightly_.data + "/ccmpd.sqlite")) {
      LocalBackend probe(where_nightly_.data, 1, job_timeout_s_);
      if (auto errors = probe.open(); !errors.empty()) return print_errors(errors, "nightly");
      existing = probe.baseline(baseline_ref_);
      if (existing && existing->is_null() && !init_)
        return print_errors({Error{"", "no baseline " + baseline_ref_ + " (run once with --init to create it)", ErrorKind::invalid_spec}}, "nightly");
    }
    if (!where_nightly_.server.empty()) {
      existing = b->baseline(baseline_ref_);
      if (!existing) return print_errors(existing.errors(), "nightly");
      if (existing->is_null() && !init_)
        return print_errors({Error{"", "no baseline " + baseline_ref_ + " (run once with --init to create it)", ErrorKind::invalid_spec}}, "nightly");
    }
    auto ids = b->run_studies(suite->studies, timeout_s_, quiet_);
    if (!ids) {
      const int rc = print_errors(ids.errors(), "nightly");
      return ids.errors().front().kind == ErrorKind::cancelled ? exit_timeout : rc;
    }
    json candidate = json(*ids);
    if (where_nightly_.server.empty()) {
      existing = b->baseline(baseline_ref_);
      if (!existing) return print_errors(existing.errors(), "nightly");
    }
    if (existing->is_null()) {
      if (!init_)
        return print_errors({Error{"", "no baseline " + baseline_ref_ + " (run once with --init to create it)", ErrorKind::invalid_spec}}, "nightly");
      auto created = b->create_baseline({{"name", baseline_ref_}, {"studies", candidate}, {"description", "nightly --init " + utc_stamp()}});
      if (!created) return print_errors(created.errors(), "nightly: cannot name the run as the baseline");
      std::fprintf(stderr, "ccmpd: nightly: baseline %s created from %s\n", baseline_ref_.c_str(), candidate.dump().c_str());
      std::cout << created->dump(2) << std::endl;
      return exit_ok;
    }
    auto cmp = b->compare({{"baseline", baseline_ref_}, {"candidate", candidate}, {"tolerances", *tol}});
    if (!cmp) return print_errors(cmp.errors(), "nightly");
    const std::string stamp = utc_stamp();
    const std::string base = report_dir_ + "/" + stamp + "-" + suite->name;
    if (int rc = write_reports(*cmp, base + "-comparison.json", base + "-comparison.html"); rc != 0) return rc;
    if (int rc = write_reports(*cmp, report_dir_ + "/latest.json", report_dir_ + "/latest.html"); rc != 0) return rc;
    if (!quiet_) print_summary(*cmp);
    std::fprintf(stderr, "ccmpd: nightly: report %s-comparison.html\n", base.c_str());
    std::cout << json{{"comparison", cmp->value("id", "")}, {"verdict", (*cmp)["verdict"]}, {"run_time_verdict", (*cmp)["run_time_verdict"]},
                      {"candidate", candidate}, {"baseline", baseline_ref_}, {"report_html", base + "-comparison.html"},
                      {"report_json", base + "-comparison.json"}, {"counts", (*cmp)["counts"]}}.dump(2)
              << std::endl;
    const int rc = comparison_exit_code(*cmp, fail_on_slowdown_);
    if (rc == exit_ok && promote_) {
      auto moved = b->create_baseline({{"name", baseline_ref_}, {"studies", candidate}, {"replace", true},
                                       {"description", "nightly --promote " + stamp}});
      if (!moved) return print_errors(moved.errors(), "nightly: cannot move the baseline");
      std::fprintf(stderr, "ccmpd: nightly: baseline %s moved to %s\n", baseline_ref_.c_str(), candidate.dump().c_str());
    }
    return rc;
  }

  int slurm_task() {
    int index = task_index_;
    if (index < 0) {
      const char* env = std::getenv("SLURM_ARRAY_TASK_ID");
      if (!env || !*env) {
        std::fprintf(stderr, "ccmpd: slurm-task: no --index and no SLURM_ARRAY_TASK_ID\n");
        return exit_invalid;
      }
      index = std::atoi(env);
    }
    PosixLauncher launcher;
    return run_slurm_task(manifest_, index, "", launcher);
  }

  CLI::App *baseline_ = nullptr, *b_create_ = nullptr, *b_list_ = nullptr, *b_show_ = nullptr, *compare_ = nullptr,
           *snapshot_ = nullptr, *nightly_ = nullptr, *task_ = nullptr;
  Where where_b_create_, where_b_list_, where_b_show_, where_compare_, where_snapshot_, where_nightly_;
  std::string name_, study_, description_, baseline_ref_, candidate_ref_, tolerances_file_, html_, json_out_;
  std::string suite_ = "jobs/nightly.json", report_dir_ = "./ccmpd-nightly", manifest_;
  bool replace_ = false, fail_on_slowdown_ = false, quiet_ = false, init_ = false, promote_ = false;
  int workers_ = 1, task_index_ = -1;
  double timeout_s_ = 6 * 3600.0, job_timeout_s_ = 3600.0;
};

}  // namespace

std::unique_ptr<ServiceCommands> register_nightly_commands(CLI::App& app) { return std::make_unique<Commands>(app); }

}  // namespace ccmpd::server
