// The dashboard's server side (issue 6): GET /v1/studies, /v1/examples, /v1/jobs/{id}/spec and
// /nodes, and the embedded web-static/ files at `/`. A store and the HTTP API on an ephemeral
// 127.0.0.1 port, without workers (jobs stay queued) unless a test runs one.
#include <gtest/gtest.h>
#include <httplib.h>

#include <filesystem>
#include <set>
#include <thread>

#include "clock.hpp"
#include "http.hpp"
#include "service.hpp"
#include "store.hpp"
#include "test_support.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;

namespace {

class WebServer {
 public:
  WebServer() {
    data_ = std::move(*DataDir::open(dir_ / "data"));
    store_ = std::move(*Store::open(data_->db_path(), clock_));
    HttpConfig hc;
    hc.port = 0;
    http_ = std::make_unique<HttpService>(*store_, hc, [] {}, 0);
    port_ = http_->bind();
    thread_ = std::thread([this] { http_->listen(); });
  }
  ~WebServer() {
    http_->stop();
    thread_.join();
  }
  httplib::Client client() const {
    httplib::Client c("127.0.0.1", port_);
    c.set_read_timeout(30, 0);
    return c;
  }
  Store& store() { return *store_; }

 private:
  TempDir dir_;
  SystemClock clock_;
  std::unique_ptr<DataDir> data_;
  std::unique_ptr<Store> store_;
  std::unique_ptr<HttpService> http_;
  std::thread thread_;
  int port_ = -1;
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
