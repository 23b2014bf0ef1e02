// HTTP integration: a real server (store, workers running the ccmpd binary in child processes) on
// an ephemeral port of 127.0.0.1, driven with cpp-httplib's client and raw sockets.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <thread>

#include "store/clock.hpp"
#include "store/h5_result.hpp"
#include "http/http.hpp"
#include "jobs/launcher.hpp"
#include "studies/report.hpp"
#include "studies/service.hpp"
#include "spec/spec.hpp"
#include "store/store.hpp"
#include "studies/sweep.hpp"
#include "test_support.hpp"
#include "result_fixture.hpp"
#include "service_fixture.hpp"
#include "jobs/worker.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;

namespace {

using Options = ccmpd::test::ServiceOptions;
using TestServer = ccmpd::test::InProcessService;

Options opts(bool workers, int worker_count = 2, std::string token = "", std::size_t max_body = 1u << 20) {
  Options o;
  o.start_workers = workers;
  o.worker_count = worker_count;
  o.token = std::move(token);
  o.max_body = max_body;
  return o;
}

std::string case_text(const std::string& name) {
  return ccmpd::test::read_file(ccmpd::test::source_path("jobs/bar1d/" + name + ".json"));
}

json body_of(const httplib::Result& r) { return json::parse(r->body); }

/// Polls GET path until pred(body) or the deadline.
json poll(httplib::Client& c, const std::string& path, const std::function<bool(const json&)>& pred, double seconds = 60) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  json last;
  while (std::chrono::steady_clock::now() < end) {
    auto r = c.Get(path.c_str());
    if (r && r->status == 200) {
      last = json::parse(r->body);
      if (pred(last)) return last;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ADD_FAILURE() << "timed out polling " << path << ": " << last.dump();
  return last;
}

/// Sends raw bytes and returns the status line of the answer.
std::string raw_status(int port, const std::string& request) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) { ::close(fd); return "connect failed"; }
  timeval tv{5, 0};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  ssize_t sent = ::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  (void)sent;
  std::string answer;
  char buf[4096];
  while (answer.find("\r\n") == std::string::npos) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    answer.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return answer.substr(0, answer.find("\r\n"));
}

}  // namespace

TEST(Http, HealthSchemaAndOpenApi) {
  TestServer s(opts(false));
  auto c = s.client();
  auto health = c.Get("/v1/health");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  EXPECT_EQ(body_of(health)["status"], "ok");
  auto schema = c.Get("/v1/schemas/spec");
  ASSERT_TRUE(schema);
  EXPECT_EQ(body_of(schema), ccmpd::spec_schema());
  auto api = c.Get("/v1/openapi.json");
  ASSERT_TRUE(api);
  const json doc = body_of(api);
  EXPECT_EQ(doc["openapi"].get<std::string>().substr(0, 2), "3.");
  for (const char* path : {"/v1/jobs", "/v1/jobs/{id}", "/v1/jobs/{id}/history", "/v1/jobs/{id}/cancel",
                           "/v1/jobs/{id}/result.h5", "/v1/studies", "/v1/studies/{id}", "/v1/studies/{id}/report",
                           "/v1/studies/{id}/cancel", "/v1/health", "/v1/schemas/spec", "/v1/openapi.json", "/v1/studies/{id}/snapshot",
                           "/v1/baselines", "/v1/baselines/{name}", "/v1/comparisons", "/v1/comparisons/{id}"})
    EXPECT_TRUE(doc["paths"].contains(path)) << path;
  auto missing = c.Get("/v1/nothing");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
  EXPECT_EQ(missing->get_header_value("Content-Type"), "application/problem+json");
  EXPECT_EQ(body_of(missing)["status"], 404);
}

// The API description and the server agree: every method of every path in openapi.json reaches a
// handler of its own (unknown ids give that handler's 404 or 422, never the fallback "no such
// resource"), and a route the document lacks does fall back.
TEST(Http, EveryOpenApiOperationHasARoute) {
  TestServer s(opts(false));
  auto c = s.client();
  auto api = c.Get("/v1/openapi.json");
  ASSERT_TRUE(api);
  const json doc = body_of(api);
  int operations = 0;
  for (const auto& [path, item] : doc["paths"].items()) {
    std::string url = path;
    for (const auto& [from, to] : std::vector<std::pair<std::string, std::string>>{{"{id}", "999"}, {"{name}", "no-such-baseline"}})
      if (auto k = url.find(from); k != std::string::npos) url.replace(k, from.size(), to);
    for (const auto& [method, op] : item.items()) {
      if (method == "parameters") continue;
      ++operations;
      httplib::Result r = method == "get"      ? c.Get(url.c_str())
                          : method == "delete" ? c.Delete(url.c_str())
                                               : c.Post(url.c_str(), "{}", "application/json");
      ASSERT_TRUE(r) << method << " " << url;
      const std::string detail = r->body.find("no such resource") != std::string::npos ? "fallback" : "handler";
      EXPECT_EQ(detail, "handler") << method << " " << url << " -> " << r->status << " " << r->body.substr(0, 200);
    }
  }
  EXPECT_GE(operations, 24);
  auto undocumented = c.Post("/v1/baselines/x/promote", "{}", "application/json");
  ASSERT_TRUE(undocumented);
  EXPECT_NE(undocumented->body.find("no such resource"), std::string::npos);
}

TEST(Http, SubmitPollResultAndHdf5) {
  TestServer s;
  auto c = s.client();
  auto r = c.Post("/v1/jobs", case_text("case_e"), "application/json");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 202) << r->body;
  const std::string location = r->get_header_value("Location");
  EXPECT_EQ(location, "/v1/jobs/" + body_of(r)["id"].get<std::string>());
  const json job = poll(c, location, [](const json& j) { return is_final_status(j["status"]); });
  ASSERT_EQ(job["status"], "succeeded") << job.dump();
  EXPECT_DOUBLE_EQ(job["progress"].get<double>(), 1.0);
  const double e_r = job["result"]["e_r"][0].get<double>();
  EXPECT_NEAR(e_r, 5.7837e-4, 5e-8);  // table 2, case (e)
  EXPECT_EQ(job["result"]["nodes"], 31);
  EXPECT_GT(job["run"]["max_rss_kb"].get<long>(), 0);

  // The HDF5 file holds the same numbers, and per-node reactions that add up to sum_F.
  auto h5 = c.Get((location + "/result.h5").c_str());
  ASSERT_TRUE(h5);
  ASSERT_EQ(h5->status, 200);
  ASSERT_GE(h5->body.size(), 8u);
  EXPECT_EQ(h5->body.substr(0, 8), std::string("\x89HDF\r\n\x1a\n", 8));
  const std::string local = s.dir() / "download.h5";
  { std::ofstream(local, std::ios::binary) << h5->body; }
  auto file = read_result_file(local);
  ASSERT_TRUE(file.ok());
  EXPECT_EQ((*file)["summary"]["e_r"]["data"][0].get<double>(), e_r);
  EXPECT_EQ((*file)["spec_sha256"], job["spec_sha256"]);
  const auto& reactions = (*file)["nodes"]["reactions"]["data"];
  ASSERT_EQ(reactions.size(), 31u);
  double sum = 0;
  for (const auto& f : reactions) sum += f.get<double>();
  EXPECT_NEAR(sum, job["result"]["sum_F"][0].get<double>(), 1e-15);

  // Same canonical spec -> same job; ?force=true -> a new one.
  json reordered = json::parse(case_text("case_e"));
  reordered["grid"]["dx"] = 1;  // an integer: normalised to the same double
  auto again = c.Post("/v1/jobs", reordered.dump(), "application/json");
  ASSERT_EQ(again->status, 202);
  EXPECT_EQ(body_of(again)["id"], body_of(r)["id"]);
  EXPECT_EQ(body_of(again)["existing"], true);
  auto forced = c.Post("/v1/jobs?force=true", case_text("case_e"), "application/json");
  ASSERT_EQ(forced->status, 202);
  EXPECT_NE(body_of(forced)["id"], body_of(r)["id"]);

  auto history = c.Get((location + "/history").c_str());
  ASSERT_EQ(history->status, 200);
  EXPECT_EQ(body_of(history)["history"], json::array());
  EXPECT_EQ(body_of(history)["attempts"][0]["outcome"], "succeeded");
}

TEST(Http, InvalidAndMalformedSpecs) {
  TestServer s(opts(false));
  auto c = s.client();
  json bad = json::parse(case_text("case_e"));
  bad["grid"]["dx"] = -1;
  auto r = c.Post("/v1/jobs", bad.dump(), "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 422);
  EXPECT_EQ(r->get_header_value("Content-Type"), "application/problem+json");
  EXPECT_EQ(body_of(r)["pointer"], "/grid/dx");
  EXPECT_EQ(body_of(r)["errors"][0]["pointer"], "/grid/dx");
  bad = json::parse(case_text("case_e"));
  bad["m"] = 3;  // horizon and m both given
  r = c.Post("/v1/jobs", bad.dump(), "application/json");
  EXPECT_EQ(r->status, 422);
  auto malformed = c.Post("/v1/jobs", "{\"scene\": ", "application/json");
  ASSERT_TRUE(malformed);
  EXPECT_EQ(malformed->status, 400);
  EXPECT_EQ(malformed->get_header_value("Content-Type"), "application/problem+json");
  EXPECT_EQ(s.store().jobs({}).size(), 0u);  // nothing was queued
}

TEST(Http, RefusesChunkedCompressedAndOversizedBodies) {
  TestServer s(opts(false, 2, "", 1024));
  EXPECT_EQ(raw_status(s.port(), "POST /v1/jobs HTTP/1.1\r\nHost: t\r\nTransfer-Encoding: chunked\r\n\r\n5\r\nhello\r\n0\r\n\r\n"),
            "HTTP/1.1 411 Length Required");
  EXPECT_EQ(raw_status(s.port(), "POST /v1/jobs HTTP/1.1\r\nHost: t\r\nContent-Encoding: gzip\r\nContent-Length: 4\r\n\r\nabcd"),
            "HTTP/1.1 415 Unsupported Media Type");
  EXPECT_EQ(raw_status(s.port(), "POST /v1/jobs HTTP/1.1\r\nHost: t\r\nContent-Length: 999999\r\n\r\n"),
            "HTTP/1.1 413 Payload Too Large");
  auto c = s.client();
  auto big = c.Post("/v1/jobs", std::string(4096, ' '), "application/json");
  ASSERT_TRUE(big);
  EXPECT_EQ(big->status, 413);
  EXPECT_EQ(c.Get("/v1/health")->status, 200);  // still serving
}

TEST(Http, BearerTokenGuardsMutatingEndpoints) {
  TestServer s(opts(false, 2, "s3cret"));
  auto c = s.client();
  auto none = c.Post("/v1/jobs", case_text("case_e"), "application/json");
  ASSERT_TRUE(none);
  EXPECT_EQ(none->status, 401);
  EXPECT_EQ(none->get_header_value("Content-Type"), "application/problem+json");
  httplib::Headers wrong = {{"Authorization", "Bearer nope"}};
  EXPECT_EQ(c.Post("/v1/jobs", wrong, case_text("case_e"), "application/json")->status, 401);
  httplib::Headers right = {{"Authorization", "Bearer s3cret"}};
  auto ok = c.Post("/v1/jobs", right, case_text("case_e"), "application/json");
  EXPECT_EQ(ok->status, 202);
  EXPECT_EQ(c.Post("/v1/jobs/j1/cancel", "", "application/json")->status, 401);
  EXPECT_EQ(c.Get("/v1/jobs/j1")->status, 200);  // reading needs no token
}

TEST(Http, ListingCancelAndErrors) {
  TestServer s(opts(false));
  auto c = s.client();
  for (const char* name : {"case_a", "case_b", "case_c"})
    ASSERT_EQ(c.Post("/v1/jobs", case_text(name), "application/json")->status, 202);
  auto page1 = c.Get("/v1/jobs?limit=2");
  ASSERT_EQ(page1->status, 200);
  const json p1 = body_of(page1);
  ASSERT_EQ(p1["jobs"].size(), 2u);
  EXPECT_EQ(p1["jobs"][0]["id"], "j1");
  ASSERT_TRUE(p1["next_cursor"].is_string());
  auto page2 = c.Get(("/v1/jobs?limit=2&cursor=" + p1["next_cursor"].get<std::string>()).c_str());
  const json p2 = body_of(page2);
  ASSERT_EQ(p2["jobs"].size(), 1u);
  EXPECT_EQ(p2["jobs"][0]["id"], "j3");
  EXPECT_TRUE(p2["next_cursor"].is_null());
  auto cancel = c.Post("/v1/jobs/j2/cancel", "", "application/json");
  ASSERT_EQ(cancel->status, 200);
  EXPECT_EQ(body_of(cancel)["status"], "cancelled");
  EXPECT_EQ(c.Post("/v1/jobs/j2/cancel", "", "application/json")->status, 409);
  EXPECT_EQ(c.Post("/v1/jobs/j99/cancel", "", "application/json")->status, 404);
  auto queued = body_of(c.Get("/v1/jobs?status=queued"));
  EXPECT_EQ(queued["jobs"].size(), 2u);
  auto cancelled = body_of(c.Get("/v1/jobs?status=cancelled"));
  ASSERT_EQ(cancelled["jobs"].size(), 1u);
  EXPECT_EQ(cancelled["jobs"][0]["id"], "j2");
  EXPECT_EQ(c.Get("/v1/jobs?status=bogus")->status, 400);
  EXPECT_EQ(c.Get("/v1/jobs/j1/result.h5")->status, 404);
  EXPECT_EQ(c.Get("/v1/jobs/zzz")->status, 404);
  EXPECT_EQ(c.Get("/v1/studies/s5")->status, 404);
}

TEST(Http, StudyRunsAndReports) {
  TestServer s;
  auto c = s.client();
  const std::string study = ccmpd::test::read_file(ccmpd::test::source_path("jobs/studies/table3.json"));
  auto r = c.Post("/v1/studies", study, "application/json");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 202) << r->body;
  const std::string location = r->get_header_value("Location");
  EXPECT_EQ(location, "/v1/studies/s1");
  EXPECT_EQ(body_of(r)["points"], 5);
  const json done = poll(c, location, [](const json& j) { return j["done"] == true; });
  ASSERT_EQ(done["counts"]["succeeded"], 5) << done.dump();
  for (const auto& p : done["points"]) {
    EXPECT_TRUE(p["e_r"].is_array());
    EXPECT_GT(p["wall_s"].get<double>(), 0.0);
  }
  // Case (e) of table 3 is point 0; case (i) (delta = 0.5) point 4.
  EXPECT_NEAR(done["points"][0]["e_r"][0].get<double>(), 5.7837e-4, 5e-8);
  const json report = body_of(c.Get((location + "/report").c_str()));
  ASSERT_EQ(report["convergence"].size(), 1u);
  EXPECT_EQ(report["convergence"][0]["points"], json::array({0, 3, 4}));
  EXPECT_NEAR(report["convergence"][0]["slope"].get<double>(), 2.0, 0.05);  // F ~ delta^2 in 1D
  EXPECT_EQ(report["convergence"][0]["theory"], 2);
  auto csv = c.Get((location + "/report?format=csv").c_str());
  ASSERT_EQ(csv->status, 200);
  EXPECT_EQ(csv->get_header_value("Content-Type").rfind("text/csv", 0), 0u);
  EXPECT_EQ(csv->body.rfind("point,job,status,/grid/dx,/m,horizon,m,dx,nodes,e_r_x,", 0), 0u) << csv->body;
  EXPECT_NE(csv->body.find("# convergence at m=3"), std::string::npos);
  // The same study again is the same study; the listing by study finds its 5 jobs.
  auto again = c.Post("/v1/studies", study, "application/json");
  EXPECT_EQ(again->get_header_value("Location"), location);
  EXPECT_EQ(body_of(c.Get("/v1/jobs?study=s1"))["jobs"].size(), 5u);
}

TEST(Http, StudyErrorsNameTheSweepPointer) {
  TestServer s(opts(false));
  auto c = s.client();
  json study = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table3.json"));
  study["sweep"]["/m"] = {3, 6};
  auto r = c.Post("/v1/studies", study.dump(), "application/json");
  ASSERT_EQ(r->status, 422);
  EXPECT_EQ(body_of(r)["pointer"], "/sweep/~1m");
  study = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table3.json"));
  study["sweep"]["/grid/dx"][2] = 0;
  r = c.Post("/v1/studies", study.dump(), "application/json");
  ASSERT_EQ(r->status, 422);
  EXPECT_EQ(body_of(r)["pointer"], "/sweep/~1grid~1dx/2");
  EXPECT_EQ(c.Post("/v1/studies", "[1,", "application/json")->status, 400);
}

TEST(Http, CancelKillsARunningJobAndFreesTheWorker) {
  TestServer s(opts(true, 1));
  auto c = s.client();
  json slow = json::parse(case_text("case_e"));
  slow["grid"]["dx"] = 1e-4;  // about a minute of work
  auto r = c.Post("/v1/jobs", slow.dump(), "application/json");
  ASSERT_EQ(r->status, 202);
  const std::string location = r->get_header_value("Location");
  const json running = poll(c, location, [](const json& j) { return j["status"] == "running" && j["progress"] > 0.0; }, 30);
  EXPECT_EQ(running["status"], "running");
  EXPECT_FALSE(running["stage"].get<std::string>().empty());
  auto cancel = c.Post((location + "/cancel").c_str(), "", "application/json");
  ASSERT_EQ(cancel->status, 200);
  EXPECT_EQ(body_of(cancel)["status"], "cancelled");
  // The single worker is free again within seconds: the child was killed.
  const auto t0 = std::chrono::steady_clock::now();
  auto quick = c.Post("/v1/jobs", case_text("case_d"), "application/json");
  const json done = poll(c, quick->get_header_value("Location"), [](const json& j) { return is_final_status(j["status"]); }, 30);
  EXPECT_EQ(done["status"], "succeeded");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 20.0);
  EXPECT_EQ(body_of(c.Get(location.c_str()))["status"], "cancelled");
  EXPECT_EQ(s.store().result_count(), 1);
}

TEST(Http, CancelWithoutABody) {
  TestServer s(opts(false));
  auto c = s.client();
  ASSERT_EQ(c.Post("/v1/jobs", case_text("case_a"), "application/json")->status, 202);
  // What `curl -X POST URL` sends: no Content-Length at all.
  EXPECT_EQ(raw_status(s.port(), "POST /v1/jobs/j1/cancel HTTP/1.1\r\nHost: t\r\n\r\n"), "HTTP/1.1 200 OK");
  EXPECT_EQ(body_of(c.Get("/v1/jobs/j1"))["status"], "cancelled");
  EXPECT_EQ(raw_status(s.port(), "POST /v1/studies/s1/cancel HTTP/1.1\r\nHost: t\r\n\r\n"), "HTTP/1.1 404 Not Found");
  // Any other body-carrying request without Content-Length would be read until the peer closes.
  EXPECT_EQ(raw_status(s.port(), "POST /v1/jobs HTTP/1.1\r\nHost: t\r\n\r\n"), "HTTP/1.1 411 Length Required");
}

namespace {

struct RawAnswer {
  int status = 0;  // 0: no answer (the connection was dropped)
  std::string content_type;
  std::string body;
};

/// Sends raw bytes (with Connection: close) and reads the whole answer.
RawAnswer raw_exchange(int port, const std::string& request) {
  RawAnswer a;
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) { ::close(fd); return a; }
  timeval tv{10, 0};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  for (std::size_t off = 0; off < request.size();) {
    const ssize_t n = ::send(fd, request.data() + off, request.size() - off, MSG_NOSIGNAL);
    if (n <= 0) break;
    off += static_cast<std::size_t>(n);
  }
  std::string answer;
  char buf[4096];
  for (;;) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    answer.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  const auto head_end = answer.find("\r\n\r\n");
  if (answer.rfind("HTTP/1.1 ", 0) != 0 || head_end == std::string::npos) return a;
  a.status = std::atoi(answer.c_str() + 9);
  const std::string head = answer.substr(0, head_end);
  if (const auto k = head.find("\r\nContent-Type: "); k != std::string::npos)
    a.content_type = head.substr(k + 16, head.find("\r\n", k + 2) - (k + 16));
  a.body = answer.substr(head_end + 4);
  return a;
}

std::string raw_get(const std::string& target) { return "GET " + target + " HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n"; }

std::string raw_post(const std::string& target, const std::string& body) {
  return "POST " + target + " HTTP/1.1\r\nHost: t\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: " +
         std::to_string(body.size()) + "\r\n\r\n" + body;
}

std::string nested(std::size_t depth, const std::string& leaf = "1") { return std::string(depth, '[') + leaf + std::string(depth, ']'); }

}  // namespace

// Paths, queries and bodies that once ended the process (an invalid UTF-8 byte echoed into a
// problem document made dump() throw inside the error handler; 100,000 nested arrays overflowed
// the stack): every one is a 4xx problem document that is itself valid JSON, and the server lives on.
TEST(Http, HostileRequestsGetProblemDocuments) {
  TestServer s(opts(false));
  json deep_study = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table3.json"));
  deep_study["sweep"]["/grid/dx"] = "__DEEP__";
  std::string deep_text = deep_study.dump();
  deep_text.replace(deep_text.find("\"__DEEP__\""), 10, nested(100000));
  json numeric_description = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table3.json"));
  numeric_description["description"] = 5;

  struct Case {
    std::string name, request;
    int status;
    std::string pointer;  // empty: none expected
  };
  const std::vector<Case> cases = {
      {"percent-FF path", raw_get("/%FF"), 400, ""},
      {"percent-FF job id", raw_get("/v1/jobs/%FF"), 400, ""},
      {"percent-FF job history", raw_get("/v1/jobs/%FF/history"), 400, ""},
      {"overlong dots", raw_get("/%c0%ae%c0%ae/x"), 400, ""},
      {"surrogate", raw_get("/%ed%a0%80"), 400, ""},
      {"raw FF byte", raw_get("/\xff"), 400, ""},
      {"raw FF in a job id", raw_get("/v1/jobs/j\xff"), 400, ""},
      {"NUL in the path", raw_get("/a%00b"), 400, ""},
      {"escape in the path", raw_get("/v1/jobs/%1b%5b2J"), 400, ""},
      {"DEL in the path", raw_get("/v1/%7f"), 400, ""},
      {"percent-FF query", raw_get("/v1/jobs?status=%FF"), 400, ""},
      {"percent-FF query name", raw_get("/v1/jobs?%FF=1"), 400, ""},
      {"truncated sequence in a query", raw_get("/v1/studies/s1/report?format=%e2%82"), 400, ""},
      {"invalid bytes in a POST path", raw_post("/v1/jobs/%FF/cancel", ""), 400, ""},
      {"invalid UTF-8 in a JSON string", raw_post("/v1/jobs", "{\"scene\": \"bar\xff\xfe\"}"), 400, ""},
      {"invalid UTF-8 in a JSON key", raw_post("/v1/studies", "{\"\xc0\xae\": 1}"), 400, ""},
      {"deep sweep value", raw_post("/v1/studies", deep_text), 422, "/sweep/~1grid~1dx/0/0"},
      {"deep job body", raw_post("/v1/jobs", nested(100000)), 422, "/0/0"},
      {"deep comparison body", raw_post("/v1/comparisons", "{\"tolerances\": " + nested(100000) + "}"), 422, "/tolerances/0"},
      {"numeric description", raw_post("/v1/studies", numeric_description.dump()), 422, "/description"},
  };
  for (const auto& c : cases) {
    const RawAnswer a = raw_exchange(s.port(), c.request);
    ASSERT_NE(a.status, 0) << c.name << ": no answer (the connection was dropped)";
    EXPECT_EQ(a.status, c.status) << c.name << ": " << a.body.substr(0, 300);
    EXPECT_EQ(a.content_type, "application/problem+json") << c.name;
    ASSERT_TRUE(json::accept(a.body)) << c.name << ": the body is not valid UTF-8 JSON: " << a.body.substr(0, 300);
    const json doc = json::parse(a.body);
    EXPECT_EQ(doc["status"], c.status) << c.name;
    if (!c.pointer.empty()) {
      ASSERT_TRUE(doc.contains("pointer")) << c.name << ": " << a.body.substr(0, 300);
      EXPECT_EQ(doc["pointer"].get<std::string>().rfind(c.pointer, 0), 0u) << c.name << ": " << doc["pointer"];
    }
  }
  // Where the problem lies is said in words.
  EXPECT_NE(raw_exchange(s.port(), raw_get("/%FF")).body.find("the request path is not valid UTF-8"), std::string::npos);
  EXPECT_NE(raw_exchange(s.port(), raw_get("/a%00b")).body.find("control character 0x00"), std::string::npos);
  EXPECT_NE(raw_exchange(s.port(), raw_get("/v1/jobs?status=%FF")).body.find("'status' is not valid UTF-8"), std::string::npos);
  // Valid UTF-8 beyond ASCII is routed as before.
  EXPECT_EQ(raw_exchange(s.port(), raw_get("/v1/jobs/%C3%A9")).status, 404);
  EXPECT_EQ(raw_exchange(s.port(), raw_get("/v1/jobs?status=%E2%9C%93")).status, 400);  // not a status, but UTF-8
  EXPECT_TRUE(s.store().jobs({}).empty());
  EXPECT_TRUE(s.store().studies().empty());
  auto c = s.client();
  auto health = c.Get("/v1/health");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
}

TEST(Http, StudyNameAndDescriptionAreBoundedStrings) {
  TestServer s(opts(false));
  auto c = s.client();
  const json table3 = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table3.json"));
  const std::vector<std::pair<json, std::string>> bad = {
      {{{"description", 5}}, "/description"},
      {{{"description", {{"text", "x"}}}}, "/description"},
      {{{"name", json::array({"a"})}}, "/name"},
      {{{"name", std::string(kMaxStudyName + 1, 'n')}}, "/name"},
      {{{"description", std::string(kMaxStudyDescription + 1, 'd')}}, "/description"},
  };
  for (const auto& [patch, pointer] : bad) {
    json study = table3;
    study.update(patch);
    auto r = c.Post("/v1/studies", study.dump(), "application/json");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 422) << patch.dump().substr(0, 100);
    EXPECT_EQ(body_of(r)["pointer"], pointer) << patch.dump().substr(0, 100);
  }
  json fine = table3;
  fine["name"] = std::string(kMaxStudyName, 'n');
  fine["description"] = std::string(kMaxStudyDescription, 'd');
  EXPECT_EQ(c.Post("/v1/studies", fine.dump(), "application/json")->status, 202);

  // A row stored before these checks, with a number for its description and name, is listed
  // with empty strings instead of breaking the listing for everyone.
  auto prepared = prepare_study(table3);
  ASSERT_TRUE(prepared.ok());
  json old = table3;
  old["name"] = 7;
  old["description"] = 5;
  s.store().submit_study(prepared->hash, old, prepared->mode, prepared->points, true);
  auto list = c.Get("/v1/studies");
  ASSERT_TRUE(list);
  ASSERT_EQ(list->status, 200) << list->body;
  const json studies = body_of(list)["studies"];
  ASSERT_EQ(studies.size(), 2u);
  EXPECT_EQ(studies[0]["description"], "");
  EXPECT_EQ(studies[0]["name"], "");
  EXPECT_EQ(studies[1]["description"], std::string(kMaxStudyDescription, 'd'));
  const std::string old_ref = studies[0]["id"];
  EXPECT_EQ(c.Get(("/v1/studies/" + old_ref).c_str())->status, 200);
  EXPECT_EQ(c.Get(("/v1/studies/" + old_ref + "/report").c_str())->status, 200);
}

TEST(ParseJsonText, LimitsTheNestingDepth) {
  for (std::size_t depth : {1u, 63u, 64u}) {
    auto ok = ccmpd::parse_json_text(nested(depth));
    ASSERT_TRUE(ok.ok()) << depth << ": " << ccmpd::format_errors(ok.errors());
    auto obj = ccmpd::parse_json_text([&] {
      std::string t;
      for (std::size_t k = 0; k < depth; ++k) t += "{\"a\": ";
      return t + "1" + std::string(depth, '}');
    }());
    EXPECT_TRUE(obj.ok()) << depth;
  }
  for (std::size_t depth : {65u, 100u, 100000u}) {
    auto refused = ccmpd::parse_json_text(nested(depth));
    ASSERT_FALSE(refused.ok()) << depth;
    const auto& e = refused.errors().front();
    EXPECT_EQ(e.kind, ccmpd::ErrorKind::invalid_spec);
    EXPECT_NE(e.reason.find("nested deeper than 64"), std::string::npos) << e.reason;
    // The pointer of the container at depth 64: 63 array indices below the top level.
    std::string expected;
    for (int k = 0; k < 63; ++k) expected += "/0";
    EXPECT_EQ(e.pointer, expected) << depth;
  }
  // The pointer follows keys and indices down to where the limit is crossed.
  auto keyed = ccmpd::parse_json_text("{\"x\": 1, \"k/~\": [0, true, " + nested(70) + "]}");
  ASSERT_FALSE(keyed.ok());
  std::string expected = "/k~1~0/2";
  for (int k = 0; k < 61; ++k) expected += "/0";
  EXPECT_EQ(keyed.errors().front().pointer, expected);
  // Brackets inside strings (with escaped quotes and backslashes) are not nesting.
  const std::string brackets = "\"" + std::string(200, '[') + "\\\"\\\\" + std::string(200, '{') + "\"";
  auto strings = ccmpd::parse_json_text("[" + brackets + ", {\"" + std::string(100, ']') + "\": " + nested(60) + "}]");
  ASSERT_TRUE(strings.ok()) << ccmpd::format_errors(strings.errors());
  EXPECT_EQ((*strings)[0].get<std::string>().size(), 402u);
  // Depth goes down again: many shallow siblings are fine.
  std::string siblings = "[";
  for (int k = 0; k < 1000; ++k) siblings += (k ? "," : "") + nested(50);
  EXPECT_TRUE(ccmpd::parse_json_text(siblings + "]").ok());
  // Other errors are reported as before.
  auto syntax = ccmpd::parse_json_text("{\"a\": [1, }");
  ASSERT_FALSE(syntax.ok());
  EXPECT_EQ(syntax.errors().front().reason.rfind("not valid JSON", 0), 0u);
}

// The field endpoints over a stored crack-run file (tests/service/result_fixture.hpp): the index,
// one field at a step, decimation that pairs coordinates with a step field, the binary form, the
// cells, and each error naming what it refuses.
namespace {

struct StoredCrackRun {
  std::string job;     // "j1"
  std::string queued;  // a second job that never ran
};

StoredCrackRun store_crack_run(TestServer& s) {
  auto& store = s.store();
  const auto id = store.submit_job(NewJob{"h1", {{"scene", "three_point_bending"}}, "three_point_bending"}, false).id;
  const auto queued = store.submit_job(NewJob{"h2", {{"scene", "three_point_bending"}, {"m", 4}}, "three_point_bending"}, false).id;
  auto claim = store.claim("test", 30);
  EXPECT_TRUE(claim && claim->job_id == id);
  std::filesystem::create_directories(s.dir() / "run");
  ccmpd::test::write_crack_result_file(s.dir() / "run/result.h5");
  Hdf5ResultWriter writer(s.dir() / "data/results");
  auto path = writer.adopt(AdoptRequest{s.dir() / "run/result.h5", id, claim->attempt, {}});
  EXPECT_TRUE(path.ok());
  ResultRecord record;
  record.result = {{"scene", "three_point_bending"}, {"e_r", {1.0, 0.5}},
                   {"history", {{{"step", 0}, {"broken_bonds", 0}, {"e_r", {{"scheme1", 0.01}, {"scheme2", 0.003}}}},
                                {{"step", 1}, {"broken_bonds", 2}, {"e_r", {{"scheme1", 0.02}, {"scheme2", 0.002}}}},
                                {{"step", 2}, {"broken_bonds", 5}, {"e_r", {{"scheme1", 0.03}, {"scheme2", 0.001}}}}}}};
  record.summary = {{"e_r", {1.0, 0.5}}};  // as stored before the summary had e_r_schemes and e_r_after_cracking
  record.h5_path = *path;
  EXPECT_TRUE(store.complete(*claim, record));
  return {job_ref(id), job_ref(queued)};
}

}  // namespace

TEST(Http, FieldIndexAndOneFieldOfAStoredRun) {
  TestServer s(opts(false, 0));
  const auto run = store_crack_run(s);
  auto c = s.client();
  const std::string base = "/v1/jobs/" + run.job + "/fields";
  auto index = c.Get(base.c_str());
  ASSERT_TRUE(index);
  ASSERT_EQ(index->status, 200) << index->body;
  const json i = body_of(index);
  EXPECT_EQ(i["format"], "ccmpd-result/2");
  EXPECT_EQ(i["dim"], 2);
  EXPECT_EQ(i["nodes"], 6);
  EXPECT_EQ(i["cells"], 2);
  ASSERT_EQ(i["steps"].size(), 2u);
  EXPECT_EQ(i["steps"][1]["step"], 2);
  EXPECT_EQ(i["steps"][1]["load"], 1.0);
  for (const char* f : {"displacement", "damage", "node_type", "node_type_scheme2", "D2"})
    EXPECT_NE(std::find(i["steps"][1]["fields"].begin(), i["steps"][1]["fields"].end(), f), i["steps"][1]["fields"].end()) << f;
  EXPECT_NE(std::find(i["node_fields"].begin(), i["node_fields"].end(), "coordinates"), i["node_fields"].end());
  EXPECT_NE(std::find(i["history_fields"].begin(), i["history_fields"].end(), "e_r.scheme1"), i["history_fields"].end());

  auto damage = c.Get((base + "/damage?step=2").c_str());
  ASSERT_EQ(damage->status, 200) << damage->body;
  const json d = body_of(damage);
  EXPECT_EQ(d["job"], run.job);
  EXPECT_EQ(d["name"], "damage");
  EXPECT_EQ(d["step"], 2);
  EXPECT_EQ(d["shape"], json::array({6, 1}));
  EXPECT_EQ(d["data"], json::array({0, 0.1, 0.2, 0.3, 0.4, 0.5}));
  EXPECT_FALSE(d.contains("nodes"));
  EXPECT_EQ(damage->get_header_value("X-Field-Shape"), "6,1");

  // At most 4 of 6 rows: rows floor(k * 6 / 4) = 0, 1, 3, 4, for coordinates and damage alike.
  auto coords = c.Get((base + "/coordinates?max_points=4").c_str());
  ASSERT_EQ(coords->status, 200) << coords->body;
  const json xy = body_of(coords);
  EXPECT_EQ(xy["shape"], json::array({4, 2}));
  EXPECT_EQ(xy["total_rows"], 6);
  EXPECT_EQ(xy["nodes"], json::array({0, 1, 3, 4}));
  EXPECT_EQ(xy["data"], json::array({0, 0, 1, 0, 0, 1, 1, 1}));
  EXPECT_EQ(coords->get_header_value("X-Field-Nodes"), "4");
  auto dd = c.Get((base + "/damage?step=2&max_points=4").c_str());
  EXPECT_EQ(body_of(dd)["nodes"], xy["nodes"]);
  EXPECT_EQ(body_of(dd)["data"], json::array({0, 0.1, 0.3, 0.4}));

  // Binary: rows * cols little-endian float64, row-major.
  auto bin = c.Get((base + "/displacement?step=2&format=binary").c_str());
  ASSERT_EQ(bin->status, 200) << bin->body;
  EXPECT_EQ(bin->get_header_value("Content-Type"), "application/octet-stream");
  EXPECT_EQ(bin->get_header_value("X-Field-Shape"), "6,3");
  ASSERT_EQ(bin->body.size(), 6u * 3u * 8u);
  std::vector<double> u(18);
  std::memcpy(u.data(), bin->body.data(), bin->body.size());
  EXPECT_EQ(u[3 * 5 + 0], 7.0);   // node 5 at step 2: (2 + 5, -5, 0)
  EXPECT_EQ(u[3 * 5 + 1], -5.0);
  EXPECT_EQ(u[3 * 5 + 2], 0.0);

  auto cells = c.Get((base + "/cells").c_str());
  ASSERT_EQ(cells->status, 200) << cells->body;
  EXPECT_EQ(body_of(cells)["shape"], json::array({2, 4}));
  EXPECT_EQ(body_of(cells)["data"], json::array({0, 1, 4, 3, 1, 2, 5, 4}));
  auto history = c.Get((base + "/history/e_r.scheme1").c_str());
  ASSERT_EQ(history->status, 200) << history->body;
  EXPECT_EQ(body_of(history)["data"], json::array({0.01, 0.02, 0.03}));

  // The job: its links name the fields; its summary keeps the per-component e_r and adds the e_r
  // of (89)/(91) per typing, from the history (a summary stored without it gets it when shown).
  const json job = body_of(c.Get(("/v1/jobs/" + run.job).c_str()));
  EXPECT_EQ(job["links"]["fields"], base);
  EXPECT_EQ(job["summary"]["e_r"], json::array({1.0, 0.5}));
  EXPECT_EQ(job["summary"]["e_r_schemes"]["scheme1"]["last"], 0.03);
  EXPECT_EQ(job["summary"]["e_r_schemes"]["scheme1"]["max_step"], 2);
  EXPECT_EQ(job["summary"]["e_r_schemes"]["scheme2"]["last"], 0.001);
  EXPECT_EQ(job["summary"]["e_r_schemes"]["scheme2"]["max"], 0.003);
  EXPECT_EQ(job["summary"]["e_r_schemes"]["scheme2"]["max_step"], 0);
  // ... and e_r after cracking: from the first broken bond (step 1) to the end.
  const json after = job["summary"]["e_r_after_cracking"];
  EXPECT_EQ(after["from_step"], 1);
  EXPECT_EQ(after["steps"], 2);
  EXPECT_DOUBLE_EQ(after["typings"]["scheme1"]["mean"].get<double>(), 0.025);
  EXPECT_EQ(after["typings"]["scheme1"]["max"], 0.03);
  EXPECT_EQ(after["typings"]["scheme1"]["max_step"], 2);
  EXPECT_DOUBLE_EQ(after["typings"]["scheme2"]["mean"].get<double>(), 0.0015);
  EXPECT_EQ(after["typings"]["scheme2"]["max"], 0.002);
}

TEST(Http, FieldErrorsNameWhatTheyRefuse) {
  TestServer s(opts(false, 0));
  const auto run = store_crack_run(s);
  auto c = s.client();
  const std::string base = "/v1/jobs/" + run.job + "/fields";
  const auto check = [&](const std::string& url, int status, const std::string& needle, const std::string& pointer = "") {
    auto r = c.Get(url.c_str());
    ASSERT_TRUE(r) << url;
    EXPECT_EQ(r->status, status) << url << " -> " << r->body;
    EXPECT_EQ(r->get_header_value("Content-Type"), "application/problem+json") << url;
    const json p = body_of(r);
    EXPECT_NE(p.value("detail", "").find(needle), std::string::npos) << url << " -> " << p.dump();
    if (!pointer.empty()) { EXPECT_EQ(p.value("pointer", ""), pointer) << url; }
  };
  check("/v1/jobs/j999/fields", 404, "no job j999");
  check("/v1/jobs/j999/fields/damage?step=0", 404, "no job j999");
  check("/v1/jobs/" + run.queued + "/fields", 409, "queued");
  check("/v1/jobs/" + run.queued + "/fields/damage?step=0", 409, "queued");
  check(base + "/nosuch", 404, "no field nosuch");
  check(base + "/damage?step=5", 404, "no step 5");
  check(base + "/history/nosuch", 404, "no history field nosuch");
  check(base + "/damage", 422, "step is required", "/step");
  check(base + "/damage?step=x", 422, "step", "/step");
  check(base + "/damage?step=-1", 422, "step", "/step");
  check(base + "/coordinates?step=2", 422, "snapshot fields only", "/step");
  check(base + "/damage?step=2&max_points=0", 422, "max_points", "/max_points");
  check(base + "/damage?step=2&max_points=1e3", 422, "max_points", "/max_points");
  check(base + "/cells?max_points=10", 422, "not decimated", "/max_points");
  check(base + "/damage?step=2&format=csv", 422, "json or binary", "/format");
}

TEST(Http, TheNodesEndpointReadsTheNewFile) {
  TestServer s(opts(false, 0));
  const auto run = store_crack_run(s);
  auto c = s.client();
  auto r = c.Get(("/v1/jobs/" + run.job + "/nodes").c_str());
  ASSERT_EQ(r->status, 200) << r->body;
  const json n = body_of(r);
  EXPECT_EQ(n["dim"], 2);
  ASSERT_EQ(n["coordinates"].size(), 12u);
  EXPECT_EQ(n["coordinates"][2 * 4], 1.0);  // node 4 = (1, 1)
  EXPECT_EQ(n["coordinates"][2 * 4 + 1], 1.0);
  EXPECT_EQ(n["reactions"][1], 1e-3);
}

// A data directory written before result.h5 holds "ccmpd-result/1" files: their node and history
// fields are served, with no steps and no cells.
TEST(Http, FieldsOfAnOldFormatFile) {
  TestServer s(opts(false, 0));
  auto& store = s.store();
  const auto id = store.submit_job(NewJob{"h1", {{"scene", "plate2d"}}, "plate2d"}, false).id;
  auto claim = store.claim("test", 30);
  ASSERT_TRUE(claim);
  const std::string path = s.dir() / "old.h5";
  std::filesystem::copy_file(ccmpd::test::source_path("tests/service/data/ccmpd-result-1.h5"), path);
  ResultRecord record;
  record.result = {{"scene", "plate2d"}};
  record.summary = {{"e_r", {5.78e-4, 1.25e-3}}};
  record.h5_path = path;
  ASSERT_TRUE(store.complete(*claim, record));
  auto c = s.client();
  const std::string base = "/v1/jobs/" + job_ref(id) + "/fields";
  auto index = c.Get(base.c_str());
  ASSERT_EQ(index->status, 200) << index->body;
  const json i = body_of(index);
  EXPECT_EQ(i["format"], "ccmpd-result/1");
  EXPECT_EQ(i["dim"], 2);
  EXPECT_EQ(i["nodes"], 3);
  EXPECT_EQ(i["cells"], 0);
  EXPECT_EQ(i["steps"], json::array());
  EXPECT_EQ(i["history_fields"], json::array({"e_r.fem", "e_r.pd", "load", "step"}));
  auto reactions = c.Get((base + "/reactions").c_str());
  ASSERT_EQ(reactions->status, 200) << reactions->body;
  EXPECT_EQ(body_of(reactions)["shape"], json::array({3, 2}));
  EXPECT_EQ(body_of(reactions)["data"], json::array({1e-4, 2e-4, 0, 0, -1e-4, -2e-4}));
  auto pd = c.Get((base + "/history/e_r.pd").c_str());
  ASSERT_EQ(pd->status, 200) << pd->body;
  EXPECT_EQ(body_of(pd)["data"], json::array({0.2, 0.4}));
  EXPECT_EQ(c.Get((base + "/cells").c_str())->status, 404);
  EXPECT_EQ(c.Get((base + "/damage?step=0").c_str())->status, 404);
}
