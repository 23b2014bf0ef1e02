// The dashboard's server side (issue 6): GET /v1/studies, /v1/examples, /v1/jobs/{id}/spec and
// /nodes, and the embedded web-static/ files at `/`. A store and the HTTP API on an ephemeral
// 127.0.0.1 port, without workers (jobs stay queued) unless a test runs one.
#include <gtest/gtest.h>
#include <httplib.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <set>
#include <thread>

#include "store/clock.hpp"
#include "store/h5_result.hpp"
#include "http/http.hpp"
#include "jobs/launcher.hpp"
#include "studies/service.hpp"
#include "store/store.hpp"
#include "test_support.hpp"
#include "service_fixture.hpp"
#include "jobs/worker.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;

namespace {

/// workers = 0: no pool (jobs stay queued).
class WebServer : public ccmpd::test::InProcessService {
 public:
  explicit WebServer(int workers = 0) : InProcessService(options(workers)) {}

 private:
  static ccmpd::test::ServiceOptions options(int workers) {
    ccmpd::test::ServiceOptions o;
    o.start_workers = workers > 0;
    o.worker_count = workers;
    o.owner = "web";
    return o;
  }
};

json get_json(httplib::Client& c, const std::string& path, int expect = 200) {
  auto r = c.Get(path.c_str());
  EXPECT_TRUE(r);
  if (!r) return json();
  EXPECT_EQ(r->status, expect) << path << ": " << r->body;
  return json::parse(r->body);
}

std::string post_file(httplib::Client& c, const std::string& path, const std::string& file) {
  auto r = c.Post(path.c_str(), ccmpd::test::read_file(ccmpd::test::source_path(file)), "application/json");
  EXPECT_TRUE(r);
  EXPECT_EQ(r->status, 202) << r->body;
  return json::parse(r->body)["id"].get<std::string>();
}

}  // namespace

TEST(Web, StudyListHasCountsAndProgressNewestFirst) {
  WebServer s;
  auto c = s.client();
  EXPECT_TRUE(get_json(c, "/v1/studies")["studies"].empty());
  const auto t3 = post_file(c, "/v1/studies", "jobs/studies/table3.json");
  const auto t2 = post_file(c, "/v1/studies", "jobs/studies/table2.json");
  const json list = get_json(c, "/v1/studies")["studies"];
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0]["id"], t2);
  EXPECT_EQ(list[1]["id"], t3);
  for (const auto& [study, file] : {std::pair{list[0], "jobs/studies/table2.json"}, std::pair{list[1], "jobs/studies/table3.json"}}) {
    const json doc = ccmpd::test::read_json(ccmpd::test::source_path(file));
    const auto n = doc["sweep"].begin()->size();
    EXPECT_EQ(study["name"], doc["name"]);
    EXPECT_EQ(study["scene"], "bar1d");
    EXPECT_EQ(study["points"], n);
    EXPECT_EQ(study["counts"]["queued"], n);  // no workers here
    EXPECT_EQ(study["done"], false);
    EXPECT_DOUBLE_EQ(study["progress"].get<double>(), 0.0);
    EXPECT_EQ(study["sweep_keys"].size(), doc["sweep"].size());
  }
  // Cancelled points count as finished: the study is done, progress 1.
  ASSERT_EQ(c.Post(("/v1/studies/" + t3 + "/cancel").c_str(), "", "application/json")->status, 200);
  const json after = get_json(c, "/v1/studies")["studies"];
  EXPECT_EQ(after[1]["done"], true);
  EXPECT_DOUBLE_EQ(after[1]["progress"].get<double>(), 1.0);
  EXPECT_EQ(after[1]["counts"]["cancelled"], after[1]["points"]);
  EXPECT_EQ(after[0]["done"], false);
}

TEST(Web, ExamplesAreTheJsonFilesOfJobs) {
  WebServer s;
  auto c = s.client();
  const json ex = get_json(c, "/v1/examples")["examples"];
  std::set<std::string> expected;
  for (const auto& e : std::filesystem::recursive_directory_iterator(ccmpd::test::source_path("jobs")))
    if (e.path().extension() == ".json") {
      const json doc = ccmpd::test::read_json(e.path().string());
      if (doc.contains("scene") || (doc.contains("base") && doc.contains("sweep")))  // specs and studies
        expected.insert(std::filesystem::relative(e.path(), CCMPD_SOURCE_DIR).string());
    }
  std::set<std::string> got;
  for (const auto& e : ex) {
    got.insert(e["path"].get<std::string>());
    const json disk = ccmpd::test::read_json(ccmpd::test::source_path(e["path"].get<std::string>()));
    EXPECT_EQ(e["doc"], disk) << e["path"];
    EXPECT_EQ(e["kind"], disk.contains("sweep") ? "study" : "spec") << e["path"];
  }
  EXPECT_EQ(got, expected);
}

TEST(Web, JobSpecAndNodes) {
  WebServer s;
  auto c = s.client();
  const auto id = post_file(c, "/v1/jobs", "jobs/bar1d/case_a.json");
  const json spec = get_json(c, "/v1/jobs/" + id + "/spec");
  const auto row = s.store().job(parse_ref(id, 'j'));
  ASSERT_TRUE(row);
  EXPECT_EQ(spec["spec"], row->spec);
  EXPECT_EQ(spec["spec_sha256"], row->spec_hash);
  EXPECT_EQ(spec["spec"]["scene"], "bar1d");
  // Queued: no result file yet.
  const json p = get_json(c, "/v1/jobs/" + id + "/nodes", 404);
  EXPECT_EQ(p["status"], 404);
  get_json(c, "/v1/jobs/j999/spec", 404);
}

TEST(Web, ServesTheEmbeddedDashboard) {
  WebServer s;
  auto c = s.client();
  auto index = c.Get("/");
  ASSERT_TRUE(index);
  EXPECT_EQ(index->status, 200);
  EXPECT_EQ(index->get_header_value("Content-Type").rfind("text/html", 0), 0u);
  EXPECT_EQ(index->body, ccmpd::test::read_file(ccmpd::test::source_path("web-static/index.html")));
  for (const char* f : {"app.js", "plot.js", "app.css"}) {
    auto r = c.Get((std::string("/") + f).c_str());
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200) << f;
    EXPECT_EQ(r->body, ccmpd::test::read_file(ccmpd::test::source_path(std::string("web-static/") + f))) << f;
  }
  EXPECT_EQ(c.Get("/app.js")->get_header_value("Content-Type").rfind("text/javascript", 0), 0u);
  auto missing = c.Get("/no-such-file.js");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
  EXPECT_EQ(missing->get_header_value("Content-Type"), "application/problem+json");
  // The API is unchanged beside it.
  EXPECT_EQ(get_json(c, "/v1/health")["status"], "ok");
}

// A plate2d run through a worker: /nodes gives every node, the reactions, and the per-node
// out-of-balance map b of out_of_balance.csv, which sums to the result's sum_F (docs/plate2d.md) and
// vanishes farther than delta + dx from the interface.
TEST(Web, Plate2dNodesCarryTheOutOfBalanceMap) {
  WebServer s(1);
  auto c = s.client();
  const auto id = post_file(c, "/v1/jobs", "jobs/plate2d/case_I.json");
  json job;
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  do {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    job = get_json(c, "/v1/jobs/" + id);
  } while (job["status"] != "succeeded" && job["status"] != "failed" && std::chrono::steady_clock::now() < end);
  ASSERT_EQ(job["status"], "succeeded") << job.dump();
  const json& r = job["result"];
  const json nodes = get_json(c, "/v1/jobs/" + id + "/nodes");
  ASSERT_EQ(nodes["dim"], 2);
  const std::size_t n = r["nodes"].get<std::size_t>();
  ASSERT_EQ(nodes["coordinates"].size(), 2 * n);
  ASSERT_EQ(nodes["reactions"].size(), 2 * n);
  ASSERT_TRUE(nodes.contains("out_of_balance"));
  ASSERT_EQ(nodes["out_of_balance"].size(), 2 * n);
  double sum_b[2] = {0, 0}, sum_f[2] = {0, 0}, abs_f[2] = {0, 0};
  std::size_t nonzero = 0, far = 0;
  // Gamma: the rectangle of the four interface sides.
  double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
  for (const auto& itf : r["interfaces"]) {
    const int axis = std::fabs(itf["normal"][0].get<double>()) > 0.5 ? 0 : 1;
    lo[axis] = std::min(lo[axis], itf["position"].get<double>());
    hi[axis] = std::max(hi[axis], itf["position"].get<double>());
  }
  const double band = r["horizon"].get<double>() + 2 * r["dx"].get<double>();
  for (std::size_t i = 0; i < n; ++i) {
    const double x = nodes["coordinates"][2 * i], y = nodes["coordinates"][2 * i + 1];
    const double bx = nodes["out_of_balance"][2 * i], by = nodes["out_of_balance"][2 * i + 1];
    for (int k = 0; k < 2; ++k) {
      sum_b[k] += nodes["out_of_balance"][2 * i + k].get<double>();
      sum_f[k] += nodes["reactions"][2 * i + k].get<double>();
      abs_f[k] += std::fabs(nodes["reactions"][2 * i + k].get<double>());
    }
    if (bx == 0 && by == 0) continue;
    ++nonzero;
    const double dxg = std::max({lo[0] - x, x - hi[0], 0.0}), dyg = std::max({lo[1] - y, y - hi[1], 0.0});
    const bool inside = dxg == 0 && dyg == 0;
    const double dist = inside ? std::min({x - lo[0], hi[0] - x, y - lo[1], hi[1] - y}) : std::hypot(dxg, dyg);
    if (dist > band) ++far;
  }
  EXPECT_GT(nonzero, 0u);
  EXPECT_EQ(far, 0u) << "b must vanish farther than delta + dx from Gamma";
  for (int k = 0; k < 2; ++k) {
    const double scale = std::max(1e-300, r["sum_abs_F"][k].get<double>());
    EXPECT_NEAR(sum_b[k], r["sum_F"][k].get<double>(), 1e-9 * scale) << k;
    EXPECT_NEAR(sum_f[k], r["sum_F"][k].get<double>(), 1e-9 * scale) << k;
    EXPECT_NEAR(abs_f[k], r["sum_abs_F"][k].get<double>(), 1e-9 * scale) << k;
  }
  // A 1D run has reactions but no map.
  const auto bar = post_file(c, "/v1/jobs", "jobs/bar1d/case_a.json");
  do {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    job = get_json(c, "/v1/jobs/" + bar);
  } while (job["status"] != "succeeded" && job["status"] != "failed" && std::chrono::steady_clock::now() < end);
  ASSERT_EQ(job["status"], "succeeded");
  const json bar_nodes = get_json(c, "/v1/jobs/" + bar + "/nodes");
  EXPECT_EQ(bar_nodes["dim"], 1);
  EXPECT_EQ(bar_nodes["coordinates"].size(), job["result"]["nodes"].get<std::size_t>());
  EXPECT_FALSE(bar_nodes.contains("out_of_balance"));
}
