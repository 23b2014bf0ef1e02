#include "http/compare_routes.hpp"

#include <httplib.h>

#include <memory>
#include <mutex>

#include "reports/baseline.hpp"
#include "reports/compare.hpp"
#include "http/http.hpp"
#include "studies/service.hpp"

namespace ccmpd::server {

namespace {

struct Routes {
  Store& store;
  std::string db_path;
  SystemClock clock;
  std::mutex mutex;
  std::unique_ptr<BaselineStore> baselines;

  Routes(Store& s, std::string path) : store(s), db_path(std::move(path)) {}

  static void send_json(httplib::Response& res, int status, const json& body) {
    res.status = status;
    res.set_content(response_body(body), "application/json");
  }
  static void send_problem(httplib::Response& res, const httplib::Request& req, int status, const std::string& title,
                           const std::vector<Error>& errors) {
    res.status = status;
    res.set_content(response_body(problem(status, title, format_errors(errors), errors, req.path)), "application/problem+json");
  }
  /// http_status of the first error, except that an io error here is the baseline store's: 503.
  static int status_of(const std::vector<Error>& errors) {
    if (errors.empty()) return 500;
    if (errors.front().kind == ErrorKind::io) return 503;
    return http_status(errors.front().kind);
  }
  static const char* title_of(int status) {
    return status == 409 ? "Conflict" : status == 503 ? "Store Unavailable" : status == 404 ? "Not Found"
           : status == 500 ? "Internal Error" : "Invalid Request";
  }

  /// The baseline store, opened on first use.
  BaselineStore* open(const httplib::Request& req, httplib::Response& res) {
    std::lock_guard lock(mutex);
    if (!baselines) {
      if (db_path.empty()) {
        send_problem(res, req, 503, "Store Unavailable", {Error{"", "this server has no data directory for baselines", ErrorKind::io}});
        return nullptr;
      }
      auto opened = BaselineStore::open(db_path, clock);
      if (!opened) {
        send_problem(res, req, 503, "Store Unavailable", opened.errors());
        return nullptr;
      }
      baselines = std::move(*opened);
    }
    return baselines.get();
  }

  static bool body(const httplib::Request& req, httplib::Response& res, json& out) {
    if (!read_json_body(req, res, out)) return false;
    if (!out.is_object()) {
      send_problem(res, req, 400, "Malformed JSON", {Error{"", "the request body must be a JSON object", ErrorKind::invalid_spec}});
      return false;
    }
    return true;
  }

  static json comparison_summary(const ComparisonRow& c) {
    return {{"id", "c" + std::to_string(c.id)}, {"baseline", c.baseline}, {"candidate", c.candidate}, {"verdict", c.verdict},
            {"run_time_verdict", c.run_time_verdict}, {"created_at", c.created_at},
            {"links", {{"self", "/v1/comparisons/c" + std::to_string(c.id)},
                       {"html", "/v1/comparisons/c" + std::to_string(c.id) + "?format=html"}}}};
  }

  /// Every handler holds `self`, so the routes live as long as the server's handlers.
  void install(httplib::Server& server, const std::shared_ptr<Routes>& self) {
    using httplib::Request;
    using httplib::Response;
    server.Post("/v1/baselines", [this, self](const Request& req, Response& res) {
      json b;
      if (!body(req, res, b)) return;
      auto* bs = open(req, res);
      if (!bs) return;
      auto row = create_baseline(store, *bs, b);
      if (!row) {
        const int st = status_of(row.errors());
        return send_problem(res, req, st, title_of(st), row.errors());
      }
      res.set_header("Location", "/v1/baselines/" + row->name);
      send_json(res, 201, baseline_view(*row, false));
    });
    server.Get("/v1/baselines", [this, self](const Request& req, Response& res) {
      auto* bs = open(req, res);
      if (!bs) return;
      json list = json::array();
      for (const auto& r : bs->list()) list.push_back(baseline_view(r, false));
      send_json(res, 200, {{"baselines", list}});
    });
    server.Get(R"(/v1/baselines/([A-Za-z0-9._-]+))", [this, self](const Request& req, Response& res) {
      auto* bs = open(req, res);
      if (!bs) return;
      auto row = bs->get(req.matches[1]);
      if (!row) return send_problem(res, req, 404, "Not Found", {Error{"", "no baseline " + std::string(req.matches[1]), ErrorKind::invalid_spec}});
      send_json(res, 200, baseline_view(*row, true));
    });
    server.Delete(R"(/v1/baselines/([A-Za-z0-9._-]+))", [this, self](const Request& req, Response& res) {
      auto* bs = open(req, res);
      if (!bs) return;
      if (!bs->remove(req.matches[1]))
        return send_problem(res, req, 404, "Not Found", {Error{"", "no baseline " + std::string(req.matches[1]), ErrorKind::invalid_spec}});
      send_json(res, 200, {{"name", std::string(req.matches[1])}, {"deleted", true}});
    });
    server.Post("/v1/comparisons", [this, self](const Request& req, Response& res) {
      json b;
      if (!body(req, res, b)) return;
      auto* bs = open(req, res);
      if (!bs) return;
      std::vector<Error> errors;
      for (const auto& [k, v] : b.items())
        if (k != "baseline" && k != "candidate" && k != "tolerances")
          errors.push_back(Error{"/" + k, "unknown key (allowed: baseline, candidate, tolerances)", ErrorKind::invalid_spec});
      if (!b.contains("baseline")) errors.push_back(Error{"/baseline", "missing: a baseline name or study ids", ErrorKind::invalid_spec});
      if (!b.contains("candidate")) errors.push_back(Error{"/candidate", "missing: study ids (\"s7\" or [\"s7\", \"s8\"])", ErrorKind::invalid_spec});
      if (!errors.empty()) return send_problem(res, req, 422, "Invalid Request", errors);
      auto tol = parse_tolerances(b.value("tolerances", json()));
      if (!tol) {
        std::vector<Error> e = tol.errors();
        for (auto& x : e) x.pointer = "/tolerances" + x.pointer;
        return send_problem(res, req, 422, "Invalid Tolerances", e);
      }
      auto base = resolve_side(store, *bs, b["baseline"], true);
      auto cand = base ? resolve_side(store, *bs, b["candidate"], false) : Outcome<Side>(base.errors());
      if (!base || !cand) {
        std::vector<Error> e = !base ? base.errors() : cand.errors();
        for (auto& x : e) x.pointer = (!base ? "/baseline" : "/candidate") + (x.pointer == "/study" ? std::string() : x.pointer);
        const int st = status_of(e);
        return send_problem(res, req, st, title_of(st), e);
      }
      json cmp = compare_snapshots(base->snapshot, cand->snapshot, *tol);
      auto row = bs->add_comparison(base->name, cmp);
      if (!row) return send_problem(res, req, 503, "Store Unavailable", row.errors());
      res.set_header("Location", "/v1/comparisons/c" + std::to_string(row->id));
      send_json(res, 201, row->doc);
    });
    server.Get(R"(/v1/studies/([^/]+)/snapshot)", [this, self](const Request& req, Response& res) {
      const auto id = parse_ref(req.matches[1], 's');
      auto snap = snapshot_of(store, {id}, false);
      if (!snap) return send_problem(res, req, 404, "Not Found", snap.errors());
      send_json(res, 200, *snap);
    });
    server.Get("/v1/comparisons", [this, self](const Request& req, Response& res) {
      auto* bs = open(req, res);
      if (!bs) return;
      json list = json::array();
      for (const auto& c : bs->comparisons(100)) list.push_back(comparison_summary(c));
      send_json(res, 200, {{"comparisons", list}});
    });
    server.Get(R"(/v1/comparisons/([^/]+))", [this, self](const Request& req, Response& res) {
      auto* bs = open(req, res);
      if (!bs) return;
      const auto id = parse_ref(req.matches[1], 'c');
      auto row = id > 0 ? bs->comparison(id) : std::nullopt;
      if (!row) return send_problem(res, req, 404, "Not Found", {Error{"", "no comparison " + std::string(req.matches[1]), ErrorKind::invalid_spec}});
      const std::string format = req.has_param("format") ? req.get_param_value("format") : "json";
      if (format == "html") {
        res.status = 200;
        res.set_content(comparison_html(row->doc), "text/html; charset=utf-8");
      } else if (format == "json") {
        send_json(res, 200, row->doc);
      } else {
        send_problem(res, req, 400, "Bad Query", {Error{"", "format must be json or html", ErrorKind::invalid_spec}});
      }
    });
  }
};

}  // namespace

void register_comparison_routes(httplib::Server& server, Store& store, const std::string& db_path) {
  auto routes = std::make_shared<Routes>(store, db_path);
  routes->install(server, routes);
}

}  // namespace ccmpd::server
