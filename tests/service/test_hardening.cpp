// Service hardening: connection handling (slow-loris clients, keep-alive bounds), 405 with Allow,
// static files, a degraded store in /v1/health, paged study points, retries of failed points, the
// data-directory lock, `ccmpd serve` on a data directory it cannot write, and large studies (the
// base stored once, schema migration, a 10,000-point submit).
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <netinet/in.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <thread>

#include "service_fixture.hpp"
#include "spec/spec.hpp"
#include "store/clock.hpp"
#include "studies/service.hpp"
#include "studies/sweep.hpp"
#include "store/store.hpp"
#include "test_support.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;

namespace {

using Options = ccmpd::test::ServiceOptions;
using TestServer = ccmpd::test::InProcessService;
using Steady = std::chrono::steady_clock;

Options opts_no_workers() {
  Options o;
  o.start_workers = false;
  return o;
}

double seconds_since(Steady::time_point t0) { return std::chrono::duration<double>(Steady::now() - t0).count(); }

/// A connected TCP socket to 127.0.0.1:port (-1 on failure) with a receive time-out.
int connect_to(int port, double recv_timeout_s = 10.0) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    ::close(fd);
    return -1;
  }
  timeval tv{static_cast<time_t>(recv_timeout_s), static_cast<suseconds_t>((recv_timeout_s - static_cast<time_t>(recv_timeout_s)) * 1e6)};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  return fd;
}

void send_all(int fd, const std::string& bytes) {
  for (std::size_t off = 0; off < bytes.size();) {
    const ssize_t n = ::send(fd, bytes.data() + off, bytes.size() - off, MSG_NOSIGNAL);
    if (n <= 0) return;
    off += static_cast<std::size_t>(n);
  }
}

/// Reads one answer (head + Content-Length body) from a keep-alive connection; "" when closed.
std::string read_answer(int fd) {
  std::string in;
  char buf[4096];
  std::size_t need = std::string::npos;
  while (true) {
    const auto head_end = in.find("\r\n\r\n");
    if (head_end != std::string::npos && need == std::string::npos) {
      const auto k = in.find("Content-Length: ");
      need = head_end + 4 + (k != std::string::npos && k < head_end ? std::stoul(in.substr(k + 16)) : 0);
    }
    if (need != std::string::npos && in.size() >= need) return in;
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) return in;
    in.append(buf, static_cast<std::size_t>(n));
  }
}

/// Seconds until the server closes fd (recv returns 0), or -1 when it is still open after limit_s.
double seconds_until_closed(int fd, double limit_s) {
  const auto t0 = Steady::now();
  char buf[256];
  while (seconds_since(t0) < limit_s) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n == 0) return seconds_since(t0);
    if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) return seconds_since(t0);  // reset
  }
  return -1.0;
}

/// n connections that each send part of a request line and stop (pause_ms between them); fewer
/// when a connection fails.
std::vector<int> open_slow_loris(int port, int n, int pause_ms) {
  std::vector<int> fds;
  for (int i = 0; i < n; ++i) {
    const int fd = connect_to(port, 0.2);
    if (fd < 0) break;
    send_all(fd, "GET /v1/health HTT");
    fds.push_back(fd);
    if (pause_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(pause_ms));
  }
  return fds;
}

std::string header_of(const httplib::Result& r, const char* name) { return r ? r->get_header_value(name) : std::string(); }

json table3() { return ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table3.json")); }

/// POSTs table 3's study; its Location ("" and a test failure unless the answer is 202).
std::string submit_table3(httplib::Client& c) {
  auto r = c.Post("/v1/studies", table3().dump(), "application/json");
  if (!r || r->status != 202) {
    ADD_FAILURE() << "POST /v1/studies: " << (r ? std::to_string(r->status) + " " + r->body : std::string("no answer"));
    return "";
  }
  return r->get_header_value("Location");
}

}  // namespace

// Slow-loris: clients that open a connection, send part of a request line and never finish hold a
// connection thread each. With a pool sized for pollers (64 by default) health still answers at
// once, and each such connection is closed when it has sent nothing for the read time-out.
TEST(Http, SlowLorisConnectionsDoNotStarveHealth) {
  Options o;
  o.start_workers = false;
  o.read_timeout_s = 2.0;
  TestServer s(o);
  const std::vector<int> loris = open_slow_loris(s.port(), 24, 0);
  ASSERT_EQ(loris.size(), 24u);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // every one of them is being read
  httplib::Client c("127.0.0.1", s.port());
  c.set_connection_timeout(2, 0);
  c.set_read_timeout(2, 0);
  const auto t0 = Steady::now();
  auto health = c.Get("/v1/health");
  const double took = seconds_since(t0);
  ASSERT_TRUE(health) << "no answer within 2 s while 24 slow-loris connections are open";
  EXPECT_EQ(health->status, 200);
  EXPECT_LT(took, 2.0);
  // A connection that stopped sending is closed after the read time-out (2 s), not kept forever.
  const double closed_after = seconds_until_closed(loris.front(), 8.0);
  EXPECT_GE(closed_after, 0.0) << "a slow-loris connection was still open 8 s later";
  EXPECT_LT(closed_after, 6.0);
  for (int fd : loris) ::close(fd);
}

// Two threads accept on the one socket, and both hand connections to one pool of --http-threads:
// with 2 threads held by slow-loris connections a third request waits until the read time-out
// frees one (each accepting loop with a pool of its own would have answered it at once).
TEST(Http, AcceptingThreadsShareOneConnectionPool) {
  Options o;
  o.start_workers = false;
  o.http_threads = 2;
  o.accept_threads = 2;
  o.read_timeout_s = 1.5;
  TestServer s(o);
  // Both loops are waiting in accept() before the first connection, and each connection is taken
  // before the next arrives, so the kernel hands them out in turn (with a pool per loop, the third
  // would find a free thread).
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const std::vector<int> loris = open_slow_loris(s.port(), 2, 100);
  ASSERT_EQ(loris.size(), 2u);
  httplib::Client c("127.0.0.1", s.port());
  c.set_read_timeout(5, 0);
  const auto t0 = Steady::now();
  auto health = c.Get("/v1/health");
  const double took = seconds_since(t0);
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  EXPECT_GE(took, 0.9) << "answered while both connection threads were held";
  EXPECT_LT(took, 4.0);
  for (int fd : loris) ::close(fd);
}

// Keep-alive is bounded: an idle keep-alive connection is closed after the idle time-out, and a
// connection serves at most keep_alive_max requests (the last answer says Connection: close).
TEST(Http, KeepAliveIsBoundedInTimeAndRequests) {
  Options o;
  o.start_workers = false;
  o.keep_alive_timeout_s = 1;
  o.keep_alive_max = 3;
  TestServer s(o);
  const std::string get = "GET /v1/health HTTP/1.1\r\nHost: t\r\n\r\n";
  {
    const int fd = connect_to(s.port(), 0.2);
    ASSERT_GE(fd, 0);
    send_all(fd, get);
    const std::string first = read_answer(fd);
    ASSERT_EQ(first.rfind("HTTP/1.1 200", 0), 0u) << first;
    EXPECT_EQ(first.find("Connection: close"), std::string::npos);
    const double closed_after = seconds_until_closed(fd, 6.0);
    EXPECT_GE(closed_after, 0.0) << "an idle keep-alive connection was still open 6 s later";
    EXPECT_LT(closed_after, 4.0);
    ::close(fd);
  }
  {
    const int fd = connect_to(s.port(), 5.0);
    ASSERT_GE(fd, 0);
    std::vector<std::string> answers;
    for (int i = 0; i < 3; ++i) {
      send_all(fd, get);
      answers.push_back(read_answer(fd));
      ASSERT_EQ(answers.back().rfind("HTTP/1.1 200", 0), 0u) << i << ": " << answers.back();
    }
    EXPECT_EQ(answers[1].find("Connection: close"), std::string::npos);
    EXPECT_NE(answers[2].find("Connection: close"), std::string::npos) << answers[2];
    send_all(fd, get);
    EXPECT_EQ(read_answer(fd), "");  // the server closed it after the third
    ::close(fd);
  }
}

// A documented path asked with a method it does not have: 405, Allow naming the methods the
// OpenAPI document gives it, a problem document; unknown paths stay 404.
TEST(Http, WrongMethodOnAKnownPathIs405WithAllow) {
  TestServer s(opts_no_workers());
  auto c = s.client();
  auto del = c.Delete("/v1/health");
  ASSERT_TRUE(del);
  EXPECT_EQ(del->status, 405);
  EXPECT_EQ(header_of(del, "Allow"), "GET, HEAD");
  EXPECT_EQ(header_of(del, "Content-Type"), "application/problem+json");
  const json problem = json::parse(del->body);
  EXPECT_EQ(problem["status"], 405);
  EXPECT_EQ(problem["type"], "https://ccmpd.invalid/problems/method-not-allowed");
  EXPECT_NE(problem["detail"].get<std::string>().find("DELETE"), std::string::npos);
  auto put = c.Put("/v1/jobs", "{}", "application/json");
  ASSERT_TRUE(put);
  EXPECT_EQ(put->status, 405);
  EXPECT_EQ(header_of(put, "Allow"), "GET, HEAD, POST");
  auto job = c.Delete("/v1/jobs/j1");
  EXPECT_EQ(job->status, 405);
  EXPECT_EQ(header_of(job, "Allow"), "GET, HEAD");
  auto cancel = c.Get("/v1/studies/s1/cancel");
  EXPECT_EQ(cancel->status, 405);
  EXPECT_EQ(header_of(cancel, "Allow"), "POST");
  EXPECT_EQ(header_of(c.Patch("/v1/baselines/main", "{}", "application/json"), "Allow"), "GET, HEAD, DELETE");
  auto unknown = c.Delete("/v1/nothing");
  EXPECT_EQ(unknown->status, 404);
  EXPECT_EQ(header_of(unknown, "Allow"), "");
  // Every documented path: a method it lacks gets 405 with exactly its methods.
  const json doc = json::parse(c.Get("/v1/openapi.json")->body);
  for (const auto& [path, item] : doc["paths"].items()) {
    std::string url = path;
    for (const char* from : {"{id}", "{name}"})
      if (auto k = url.find(from); k != std::string::npos) url.replace(k, std::string(from).size(), "x1");
    if (item.contains("put")) continue;
    auto r = c.Put(url.c_str(), "{}", "application/json");
    ASSERT_TRUE(r) << url;
    EXPECT_EQ(r->status, 405) << url;
    const std::string allow = header_of(r, "Allow");
    for (const char* m : {"get", "post", "delete"}) {
      std::string upper = m;
      for (char& ch : upper) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
      EXPECT_EQ(item.contains(m), allow.find(upper) != std::string::npos) << url << " Allow: " << allow;
    }
  }
}

// CCMPD_WEB_STATIC serves a directory; a NUL in the path (/app.js%00.html) is refused before any
// file handler sees it, so JavaScript is never served as text/html.
TEST(Http, StaticDirectoryRefusesNulInThePath) {
  TempDir web;
  std::ofstream(web / "app.js") << "console.log('ccmpd');\n";
  std::ofstream(web / "index.html") << "<!doctype html><title>ccmpd</title>\n";
  ::setenv("CCMPD_WEB_STATIC", web.path().c_str(), 1);
  {
    TestServer s(opts_no_workers());
    ::unsetenv("CCMPD_WEB_STATIC");
    auto c = s.client();
    auto js = c.Get("/app.js");
    ASSERT_TRUE(js);
    EXPECT_EQ(js->status, 200);
    EXPECT_NE(js->body.find("console.log"), std::string::npos);
    for (const char* target : {"/app.js%00.html", "/app.js%00", "/index.html%00.js"}) {
      auto r = c.Get(target);
      ASSERT_TRUE(r) << target;
      EXPECT_EQ(r->status, 400) << target;
      EXPECT_EQ(r->get_header_value("Content-Type"), "application/problem+json") << target;
      EXPECT_EQ(r->body.find("console.log"), std::string::npos) << target;
    }
  }
  ::unsetenv("CCMPD_WEB_STATIC");
}

// /v1/health writes to the store: when the write fails (here RLIMIT_FSIZE makes every write past
// 1 KiB fail with EFBIG, as a full disk would) it answers 503 "degraded", and "ok" again once the
// store takes writes.
TEST(Http, HealthReportsADegradedStore) {
  Options o;
  o.start_workers = false;
  o.health_probe_s = 0.0;
  TestServer s(o);
  auto c = s.client();
  auto ok = c.Get("/v1/health");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  EXPECT_EQ(json::parse(ok->body)["status"], "ok");
  rlimit saved{};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &saved), 0);
  const auto old_handler = ::signal(SIGXFSZ, SIG_IGN);
  rlimit tiny = saved;
  tiny.rlim_cur = 1024;
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &tiny), 0);
  auto degraded = c.Get("/v1/health");
  ::setrlimit(RLIMIT_FSIZE, &saved);
  ::signal(SIGXFSZ, old_handler);
  ASSERT_TRUE(degraded);
  EXPECT_EQ(degraded->status, 503);
  const json body = json::parse(degraded->body);
  EXPECT_EQ(body["status"], "degraded");
  EXPECT_EQ(body["store"], "read-only");
  EXPECT_FALSE(body["detail"].get<std::string>().empty());
  auto again = c.Get("/v1/health");
  ASSERT_TRUE(again);
  EXPECT_EQ(again->status, 200);
  EXPECT_EQ(json::parse(again->body)["status"], "ok");
}

// The report's format is checked before the report is built: a bad one is a 400 naming the choices
// (it is never kept, and each would otherwise build the whole report again).
TEST(Http, AReportInAnUnknownFormatIs400) {
  TestServer s(opts_no_workers());
  auto c = s.client();
  const std::string loc = submit_table3(c);
  ASSERT_FALSE(loc.empty());
  const std::string report = loc + "/report";
  auto bad = c.Get((report + "?format=xml").c_str());
  ASSERT_TRUE(bad);
  EXPECT_EQ(bad->status, 400);
  EXPECT_NE(bad->body.find("format must be json or csv"), std::string::npos) << bad->body;
  auto csv = c.Get((report + "?format=csv").c_str());
  ASSERT_TRUE(csv);
  EXPECT_EQ(csv->status, 200);
  EXPECT_EQ(csv->get_header_value("Content-Type").rfind("text/csv", 0), 0u);
  auto plain = c.Get(report.c_str());
  ASSERT_TRUE(plain);
  EXPECT_EQ(plain->status, 200);
  EXPECT_TRUE(json::parse(plain->body, nullptr, false).is_object()) << plain->body;
}

// GET /v1/studies/{id}?offset=&limit= pages the points; counts, done and total are the whole study's.
TEST(Http, StudyPointsArePagedCountsStayWhole) {
  TestServer s(opts_no_workers());
  auto c = s.client();
  const std::string loc = submit_table3(c);
  ASSERT_FALSE(loc.empty());
  const json whole = json::parse(c.Get(loc.c_str())->body);
  ASSERT_EQ(whole["points"].size(), 5u);
  EXPECT_FALSE(whole.contains("next_offset"));
  const json page = json::parse(c.Get((loc + "?offset=1&limit=2").c_str())->body);
  ASSERT_EQ(page["points"].size(), 2u);
  EXPECT_EQ(page["points"][0]["point"], 1);
  EXPECT_EQ(page["points"][1]["point"], 2);
  EXPECT_EQ(page["points"][0], whole["points"][1]);
  EXPECT_EQ(page["counts"]["queued"], 5);
  EXPECT_EQ(page["total_points"], 5);
  EXPECT_EQ(page["next_offset"], 3);
  const json last = json::parse(c.Get((loc + "?offset=4&limit=2").c_str())->body);
  ASSERT_EQ(last["points"].size(), 1u);
  EXPECT_TRUE(last["next_offset"].is_null());
  EXPECT_EQ(last["counts"], page["counts"]);
  for (const char* bad : {"?limit=0", "?limit=x", "?offset=-1", "?limit=10001"}) {
    auto b = c.Get((loc + bad).c_str());
    EXPECT_EQ(b->status, 400) << bad;
    EXPECT_EQ(b->get_header_value("Content-Type"), "application/problem+json") << bad;
  }
}

// Status pages, job pages and listings are answered from the AnswerCache while the store is
// unchanged, and never from it once anything committed (here: a worker's claim and heartbeat).
TEST(Http, GetAnswersAreKeptUntilTheStoreChanges) {
  TestServer s(opts_no_workers());
  auto c = s.client();
  const std::string loc = submit_table3(c);
  ASSERT_FALSE(loc.empty());
  const std::string page = loc + "?limit=2";
  auto cache_counts = [&] { return json::parse(c.Get("/v1/health")->body)["answer_cache"]; };
  const json before = cache_counts();
  const auto first = c.Get(page.c_str());
  const auto second = c.Get(page.c_str());
  ASSERT_EQ(first->status, 200);
  ASSERT_EQ(second->status, 200);
  EXPECT_EQ(second->body, first->body);
  EXPECT_EQ(second->get_header_value("Content-Type"), "application/json");
  const json after = cache_counts();
  EXPECT_EQ(after["hits"].get<int>() - before["hits"].get<int>(), 1);
  EXPECT_EQ(after["misses"].get<int>() - before["misses"].get<int>(), 1);
  EXPECT_EQ(json::parse(first->body)["counts"]["queued"], 5);

  // Another query of the same path is another answer.
  const json whole = json::parse(c.Get(loc.c_str())->body);
  EXPECT_EQ(whole["points"].size(), 5u);

  // A worker claims point 0's job: the next answer shows it running.
  const auto claim = s.store().claim("w-test", 60.0);
  ASSERT_TRUE(claim);
  const json running = json::parse(c.Get(page.c_str())->body);
  EXPECT_EQ(running["counts"]["running"], 1);
  EXPECT_EQ(running["counts"]["queued"], 4);
  const std::string job_path = "/v1/jobs/" + running["points"][0]["job"].get<std::string>();
  EXPECT_EQ(json::parse(c.Get(job_path.c_str())->body)["status"], "running");
  EXPECT_EQ(json::parse(c.Get(job_path.c_str())->body)["progress"], 0.0);
  ASSERT_TRUE(s.store().heartbeat(*claim, 60.0, 0.5, "solving"));
  EXPECT_EQ(json::parse(c.Get(job_path.c_str())->body)["progress"], 0.5);
  EXPECT_EQ(json::parse(c.Get(page.c_str())->body)["points"][0]["progress"], 0.5);
  // Errors are not kept: a missing study answers 404 each time.
  EXPECT_EQ(c.Get("/v1/studies/s99")->status, 404);
  EXPECT_EQ(c.Get("/v1/studies/s99")->status, 404);
}

// POST /v1/studies/{id}/retry gives only the failed points a new job; the others keep theirs.
TEST(Http, RetryRerunsOnlyTheFailedPoints) {
  TestServer s(opts_no_workers());
  auto c = s.client();
  auto r = c.Post("/v1/studies", table3().dump(), "application/json");
  const std::string loc = r->get_header_value("Location");
  const json before = json::parse(c.Get(loc.c_str())->body);
  // One point's job fails (the store as a worker would leave it).
  auto claim = s.store().claim("test/w0", 30);
  ASSERT_TRUE(claim);
  ASSERT_TRUE(s.store().fail(*claim, "run failed (exit 1): x", {}));
  const std::string failed_job = "j" + std::to_string(claim->job_id);
  auto retry = c.Post((loc + "/retry").c_str(), "", "application/json");
  ASSERT_TRUE(retry);
  ASSERT_EQ(retry->status, 200) << retry->body;
  EXPECT_EQ(json::parse(retry->body)["retried_points"], 1);
  const json after = json::parse(c.Get(loc.c_str())->body);
  int changed = 0;
  for (std::size_t i = 0; i < 5; ++i) {
    if (before["points"][i]["job"] == failed_job) {
      EXPECT_NE(after["points"][i]["job"], failed_job);
      EXPECT_EQ(after["points"][i]["status"], "queued");
      ++changed;
    } else {
      EXPECT_EQ(after["points"][i]["job"], before["points"][i]["job"]);
    }
  }
  EXPECT_EQ(changed, 1);
  EXPECT_EQ(json::parse(c.Get(("/v1/jobs/" + failed_job).c_str())->body)["status"], "failed");  // kept as it was
  EXPECT_EQ(json::parse(c.Post((loc + "/retry").c_str(), "", "application/json")->body)["retried_points"], 0);
  EXPECT_EQ(c.Post("/v1/studies/s99/retry", "", "application/json")->status, 404);
}

TEST(Http, RetryNeedsTheToken) {
  Options o;
  o.start_workers = false;
  o.token = "sesame";
  TestServer s(o);
  auto c = s.client();
  EXPECT_EQ(c.Post("/v1/studies/s1/retry", "", "application/json")->status, 401);
  httplib::Headers auth = {{"Authorization", "Bearer sesame"}};
  EXPECT_EQ(c.Post("/v1/studies/s1/retry", auth, "", "application/json")->status, 404);
}

namespace {

/// Starts `ccmpd serve --data DIR --port 0 --port-file F`; returns its pid.
pid_t start_server(const std::string& data, const std::string& port_file, const std::string& log) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    std::freopen(log.c_str(), "w", stderr);
    ::execl(CCMPD_BINARY, CCMPD_BINARY, "serve", "--data", data.c_str(), "--port", "0", "--port-file", port_file.c_str(),
            "--workers", "1", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return pid;
}

bool wait_for_file(const std::string& path, double seconds) {
  const auto t0 = Steady::now();
  while (seconds_since(t0) < seconds) {
    if (std::filesystem::exists(path) && std::filesystem::file_size(path) > 0) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

int exit_status_of(const std::string& command) {
  const int rc = std::system(command.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128 + WTERMSIG(rc);
}

}  // namespace

// The data-directory lock is an flock on DIR itself, held for the server's life: a second server is
// refused (exit 3) while the first runs, deleting files in DIR changes nothing, and after kill -9 of
// the first the kernel has released it.
TEST(Service, DataDirectoryLockIsHeldByTheOsForTheServersLife) {
  TempDir dir;
  const std::string data = dir / "data";
  const pid_t first = start_server(data, dir / "port", dir / "first.log");
  ASSERT_TRUE(wait_for_file(dir / "port", 60)) << ccmpd::test::read_file(dir / "first.log");
  // Whatever file a lock might live in is deleted first (older versions flocked DIR/lock: deleting
  // it let a second server create and lock a new one).
  std::error_code ec;
  std::filesystem::remove(data + "/lock", ec);
  auto refused = DataDir::open(data);
  ASSERT_FALSE(refused);
  EXPECT_EQ(refused.errors().front().kind, ccmpd::ErrorKind::resource);
  EXPECT_NE(refused.errors().front().reason.find("in use"), std::string::npos);
  const std::string second = std::string(CCMPD_BINARY) + " serve --data " + data + " --port 0 2>" + (dir / "second.log");
  EXPECT_EQ(exit_status_of(second), 3);
  EXPECT_NE(ccmpd::test::read_file(dir / "second.log").find("in use"), std::string::npos);
  ASSERT_EQ(::kill(first, SIGKILL), 0);
  int status = 0;
  ::waitpid(first, &status, 0);
  auto reopened = DataDir::open(data);
  EXPECT_TRUE(reopened) << (reopened ? "" : reopened.errors().front().reason);
}

// `ccmpd serve` on a data directory it cannot write (a file system that refuses every write past
// 1 KiB, as a full one would; a path under a regular file) exits non-zero with one clear line.
TEST(Service, ServeRefusesAnUnwritableDataDirectoryInOneLine) {
  TempDir dir;
  const std::string full = "bash -c 'ulimit -f 1; trap \"\" XFSZ; exec \"$0\" serve --data \"$1\" --port 0' " +
                           std::string(CCMPD_BINARY) + " " + (dir / "data") + " 2>" + (dir / "full.log");
  const int rc = exit_status_of(full);
  const std::string log = ccmpd::test::read_file(dir / "full.log");
  EXPECT_EQ(rc, 1) << log;
  EXPECT_EQ(std::count(log.begin(), log.end(), '\n'), 1) << log;
  EXPECT_NE(log.find("not writable"), std::string::npos) << log;
  EXPECT_NE(log.find("EFBIG"), std::string::npos) << log;
  std::ofstream(dir / "file") << "x";
  const int rc2 = exit_status_of(std::string(CCMPD_BINARY) + " serve --data " + (dir / "file") + "/data --port 0 2>" + (dir / "file.log"));
  const std::string log2 = ccmpd::test::read_file(dir / "file.log");
  EXPECT_NE(rc2, 0) << log2;
  EXPECT_LT(rc2, 128) << "ended by a signal: " << log2;
  EXPECT_EQ(std::count(log2.begin(), log2.end(), '\n'), 1) << log2;
  EXPECT_NE(log2.find("cannot create data directory"), std::string::npos) << log2;
}

namespace {

/// Pids of this process's children whose command line holds word (the workers' engine runs).
std::vector<pid_t> children_running(const std::string& word) {
  std::vector<pid_t> out;
  const std::string me = std::to_string(::getpid());
  for (const auto& entry : std::filesystem::directory_iterator("/proc")) {
    const std::string name = entry.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream status(entry.path() / "status");
    std::string line, ppid;
    while (std::getline(status, line))
      if (line.rfind("PPid:", 0) == 0) ppid = line.substr(line.find_first_not_of(" \t", 5));
    if (ppid != me) continue;
    std::string cmdline = ccmpd::test::read_file((entry.path() / "cmdline").string());
    std::replace(cmdline.begin(), cmdline.end(), '\0', ' ');
    if (cmdline.find(" " + word + " ") != std::string::npos) out.push_back(static_cast<pid_t>(std::stoi(name)));
  }
  return out;
}

}  // namespace

// kill -9 of a job's child from outside (an operator, the OOM killer): the attempt is recorded as
// "killed by signal 9 (SIGKILL)", no memory limit is blamed, and the job runs again.
TEST(Http, AChildKilledFromOutsideIsRetried) {
  Options o;
  o.worker_count = 1;
  TestServer s(o);
  auto c = s.client();
  json slow = json::parse(ccmpd::test::read_file(ccmpd::test::source_path("jobs/bar1d/case_e.json")));
  slow["grid"]["dx"] = 1e-4;  // about a minute of work
  auto r = c.Post("/v1/jobs", slow.dump(), "application/json");
  ASSERT_EQ(r->status, 202);
  const std::string loc = r->get_header_value("Location");
  std::vector<pid_t> pids;
  const auto t0 = Steady::now();
  while (pids.empty() && seconds_since(t0) < 30) {
    pids = children_running("run");
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_EQ(pids.size(), 1u);
  ASSERT_EQ(::kill(pids[0], SIGKILL), 0);
  json job;
  while (seconds_since(t0) < 60) {
    job = json::parse(c.Get(loc.c_str())->body);
    if (job["attempts"] == 2 && job["status"] == "running") break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(job["status"], "running") << job.dump();
  EXPECT_EQ(job["attempts"], 2) << job.dump();
  const json history = json::parse(c.Get((loc + "/history").c_str())->body);
  ASSERT_GE(history["attempts"].size(), 2u);
  EXPECT_EQ(history["attempts"][0]["outcome"], "retried");
  EXPECT_EQ(history["attempts"][0]["signal"], 9);
  const std::string detail = history["attempts"][0]["detail"];
  EXPECT_EQ(detail.rfind("killed by signal 9 (SIGKILL)", 0), 0u) << detail;
  EXPECT_EQ(detail.find("memory"), std::string::npos) << detail;
  EXPECT_EQ(c.Post((loc + "/cancel").c_str(), "", "application/json")->status, 200);
}

// The listening socket has SO_REUSEADDR, not cpp-httplib's SO_REUSEPORT: a second server on a port
// in use is refused instead of silently sharing its connections.
TEST(Http, ASecondServerOnTheSamePortIsRefused) {
  TestServer s(opts_no_workers());
  ASSERT_EQ(s.client().Get("/v1/health")->status, 200);  // listening (stop() before listen() would be lost)
  HttpConfig hc;
  hc.port = s.port();
  HttpService second(s.store(), hc, nullptr, 0);
  EXPECT_EQ(second.bind(), -1);
}

namespace {

// Three-point bending (coarse) with 19,000 snapshot steps listed: a base of about 100 KB.
json large_base() {
  json base = ccmpd::test::read_json(ccmpd::test::source_path("jobs/three_point_bending/coarse.json"));
  json steps = json::array();
  for (int i = 0; i < 19000; ++i) steps.push_back(i);
  base["snapshots"] = {{"steps", steps}};
  return base;
}

std::int64_t file_size_or_0(const std::string& path) {
  std::error_code ec;
  const auto n = std::filesystem::file_size(path, ec);
  return ec ? 0 : static_cast<std::int64_t>(n);
}

}  // namespace

// A study's base is stored once: 1,000 points of a 100 KB base add patches of tens of bytes each,
// not 1,000 copies; every job reads back (job(), a claim) as the resolved spec it was hashed from.
TEST(StudyStorage, ALargeBaseIsStoredOncePerStudy) {
  TempDir dir;
  FakeClock clock;
  auto opened = Store::open(dir / "db.sqlite", clock);
  ASSERT_TRUE(opened.ok());
  Store& store = **opened;
  const json base = large_base();
  const auto base_bytes = static_cast<std::int64_t>(base.dump().size());
  ASSERT_GT(base_bytes, 100000);
  // The points as prepare_study gives them (checked there per point; here the base is checked once
  // and each point changes one number that needs no resolving: 1,000 checks of a 100 KB spec would
  // take seconds): the resolved spec, the SHA-256 of its canonical text, the scene.
  auto resolved = prepare_job(base);
  ASSERT_TRUE(resolved.ok()) << resolved.errors().front().pointer << ": " << resolved.errors().front().reason;
  json values = json::array();
  std::vector<StudyPointInput> inputs;
  for (int i = 0; i < 1000; ++i) {
    values.push_back(0.05 + 0.0001 * i);
    json spec = resolved->spec;
    spec["fracture"]["break_tolerance"] = values.back();
    const std::string hash = ccmpd::sha256_hex(ccmpd::canonical_dump(spec));
    inputs.push_back({{{"/fracture/break_tolerance", values.back()}}, NewJob{hash, std::move(spec), resolved->scene}});
  }
  const json study = {{"name", "large-base"}, {"base", base}, {"mode", "zip"}, {"sweep", {{"/fracture/break_tolerance", values}}}};
  // The same as prepare_study's points (two of them checked the whole way).
  const json two = {{"base", base}, {"mode", "zip"}, {"sweep", {{"/fracture/break_tolerance", {values[0], values[999]}}}}};
  auto prepared = prepare_study(two);
  ASSERT_TRUE(prepared.ok()) << prepared.errors().front().pointer << ": " << prepared.errors().front().reason;
  EXPECT_EQ(prepared->points[0].job->spec_hash, inputs[0].job->spec_hash);
  EXPECT_EQ(prepared->points[1].job->spec, inputs[999].job->spec);
  const auto submitted = store.submit_study("large-base", study, "zip", inputs, false);
  EXPECT_EQ(submitted.points, 1000);

  const SpecStorage st = store.spec_storage();
  EXPECT_EQ(st.jobs, 1000);
  EXPECT_EQ(st.full_specs, 0);
  EXPECT_EQ(st.bases, 1);
  EXPECT_GE(st.base_bytes, base_bytes);  // the resolved base: the defaults filled in
  EXPECT_LT(st.base_bytes, 2 * base_bytes);
  // One replace of break_tolerance per job: under 200 bytes each, against 100 KB per copy.
  EXPECT_LT(st.job_spec_bytes, 1000 * 200);
  // The whole database (the study document, the base, 1,000 jobs and points) stays below 5 % of
  // what 1,000 copies of the base would take.
  const std::int64_t db_bytes = file_size_or_0(dir / "db.sqlite") + file_size_or_0(dir / "db.sqlite-wal");
  EXPECT_LT(db_bytes, 1000 * base_bytes / 20) << db_bytes;
  std::printf("1,000 points of a %lld-byte base: %lld bytes of patches, %lld of base, database %lld bytes\n",
              static_cast<long long>(base_bytes), static_cast<long long>(st.job_spec_bytes),
              static_cast<long long>(st.base_bytes), static_cast<long long>(db_bytes));

  const auto points = store.study_points(submitted.id);
  ASSERT_EQ(points.size(), 1000u);
  for (const int i : {0, 1, 517, 999}) {
    const auto job = store.job(points[i].job.id);
    ASSERT_TRUE(job.has_value());
    EXPECT_EQ(job->spec, inputs[i].job->spec) << "point " << i;
    EXPECT_EQ(job->spec["fracture"]["break_tolerance"], values[i]);
    EXPECT_EQ(job->spec["snapshots"]["steps"].size(), 19000u);
    EXPECT_EQ(ccmpd::sha256_hex(ccmpd::canonical_dump(job->spec)), job->spec_hash) << "point " << i;
  }
  // Workers get the resolved spec too (claims take the oldest job: point 0, then point 1).
  for (const int i : {0, 1}) {
    const auto claim = store.claim("w", 10);
    ASSERT_TRUE(claim.has_value());
    EXPECT_EQ(claim->job_id, points[i].job.id);
    EXPECT_EQ(claim->spec, inputs[i].job->spec);
    EXPECT_EQ(ccmpd::sha256_hex(ccmpd::canonical_dump(claim->spec)), claim->spec_hash);
  }
}

// Deduplication by the hash of the resolved spec is the same whether a job is stored in full (a
// single job) or as a patch (a study point): either one finds the other.
TEST(StudyStorage, AStudyPointAndAnEqualSingleJobAreOneJob) {
  TempDir dir;
  FakeClock clock;
  auto opened = Store::open(dir / "db.sqlite", clock);
  ASSERT_TRUE(opened.ok());
  Store& store = **opened;
  const json base = ccmpd::test::read_json(ccmpd::test::source_path("jobs/bar1d/case_e.json"));
  const json study = {{"base", base}, {"mode", "zip"}, {"sweep", {{"/material/E", {1, 2, 3, 4}}}}};
  const auto s = submit_study(store, study, false);
  ASSERT_TRUE(s.ok());
  const auto points = store.study_points(s->id);
  ASSERT_EQ(points.size(), 4u);
  EXPECT_EQ(store.spec_storage().full_specs, 0);

  // The single job E = 3 is the study's point 2 (written as an unresolved spec, 3.0 for 3).
  json single = base;
  single["material"]["E"] = 3.0;
  const auto j = submit_job(store, single, false);
  ASSERT_TRUE(j.ok());
  EXPECT_TRUE(j->existing);
  EXPECT_EQ(j->id, points[2].job.id);

  // A single job first (stored in full), then a study with that spec among its points.
  json first = base;
  first["material"]["E"] = 7;
  const auto k = submit_job(store, first, false);
  ASSERT_TRUE(k.ok());
  EXPECT_FALSE(k->existing);
  const json study2 = {{"base", base}, {"mode", "zip"}, {"sweep", {{"/material/E", {5, 7}}}}};
  const auto s2 = submit_study(store, study2, false);
  ASSERT_TRUE(s2.ok());
  const auto points2 = store.study_points(s2->id);
  ASSERT_EQ(points2.size(), 2u);
  EXPECT_EQ(points2[1].job.id, k->id);
  EXPECT_NE(points2[0].job.id, k->id);
  const SpecStorage st = store.spec_storage();
  EXPECT_EQ(st.jobs, 6);        // 4 + the single E = 7 + study 2's E = 5
  EXPECT_EQ(st.full_specs, 1);  // the single job
  EXPECT_EQ(st.bases, 2);       // each study's first point: E = 1, E = 5
  EXPECT_EQ(store.job(points2[0].job.id)->spec["material"]["E"], 5);
  EXPECT_EQ(store.job(k->id)->spec["material"]["E"], 7);
  // A failed point's retry copies its patch: the new job reads back the same spec.
  const auto claim = store.claim("w", 10);  // point 0 of the first study (E = 1)
  ASSERT_TRUE(claim.has_value());
  ASSERT_TRUE(store.fail(*claim, "boom", RunStats{}));
  EXPECT_EQ(store.retry_failed_points(s->id), 1);
  const auto retried = store.study_points(s->id)[0].job;
  EXPECT_NE(retried.id, claim->job_id);
  EXPECT_EQ(store.job(retried.id)->spec, claim->spec);
  EXPECT_EQ(store.job(retried.id)->spec_hash, claim->spec_hash);
}

// A schema 2 database (every job's spec in full, no spec_bases) opens as schema 3: its jobs read
// back unchanged, and new studies store their base once beside them.
TEST(StudyStorage, ASchema2DatabaseIsMigrated) {
  TempDir dir;
  const std::string path = dir / "db.sqlite";
  const json old_spec = {{"scene", "bar1d"}, {"tag", "old"}, {"list", {1, 2.5, "x"}}};
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    const std::string sql =
        "CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);"
        "INSERT INTO meta VALUES('schema_version', '2');"
        "CREATE TABLE jobs(id INTEGER PRIMARY KEY AUTOINCREMENT, spec_hash TEXT NOT NULL, spec TEXT NOT NULL,"
        " scene TEXT NOT NULL, status TEXT NOT NULL CHECK (status IN ('queued','running','succeeded','failed','cancelled')),"
        " attempts INTEGER NOT NULL DEFAULT 0, max_attempts INTEGER NOT NULL DEFAULT 3, progress REAL NOT NULL DEFAULT 0,"
        " stage TEXT NOT NULL DEFAULT '', error TEXT NOT NULL DEFAULT '', lease_owner TEXT NOT NULL DEFAULT '',"
        " lease_expires REAL NOT NULL DEFAULT 0, created_at REAL NOT NULL, started_at REAL NOT NULL DEFAULT 0,"
        " finished_at REAL NOT NULL DEFAULT 0, not_before REAL NOT NULL DEFAULT 0);"
        "INSERT INTO jobs(spec_hash, spec, scene, status, created_at) VALUES('old-hash', '" + old_spec.dump() +
        "', 'bar1d', 'queued', 1);";
    ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, nullptr), SQLITE_OK) << sqlite3_errmsg(db);
    sqlite3_close(db);
  }
  FakeClock clock;
  auto opened = Store::open(path, clock);
  ASSERT_TRUE(opened.ok()) << opened.errors().front().reason;
  Store& store = **opened;
  const auto old = store.job(1);
  ASSERT_TRUE(old.has_value());
  EXPECT_EQ(old->spec, old_spec);
  EXPECT_EQ(old->spec_hash, "old-hash");
  EXPECT_EQ(store.submit_job(NewJob{"old-hash", old_spec, "bar1d"}, false).id, 1);  // still deduplicated
  const json base = ccmpd::test::read_json(ccmpd::test::source_path("jobs/bar1d/case_e.json"));
  const auto s = submit_study(store, {{"base", base}, {"mode", "zip"}, {"sweep", {{"/material/E", {1, 2}}}}}, false);
  ASSERT_TRUE(s.ok());
  const SpecStorage st = store.spec_storage();
  EXPECT_EQ(st.jobs, 3);
  EXPECT_EQ(st.full_specs, 1);
  EXPECT_EQ(st.bases, 1);
  const auto claim = store.claim("w", 10);  // the old job is the oldest
  ASSERT_TRUE(claim.has_value());
  EXPECT_EQ(claim->job_id, 1);
  EXPECT_EQ(claim->spec, old_spec);
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    sqlite3_stmt* q = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db, "SELECT value FROM meta WHERE key = 'schema_version'", -1, &q, nullptr), SQLITE_OK);
    ASSERT_EQ(sqlite3_step(q), SQLITE_ROW);
    EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(q, 0)), "3");
    sqlite3_finalize(q);
    sqlite3_close(db);
  }
}

// The documented limit, 10,000 points, is answered within the 5 s every request gets (the hostile
// requests' bound), for equal values (one spec checked) and for distinct ones (each checked, the
// shared displacement expressions compiled once: ExpressionCheckMemo; 0.6-0.7 s on 2 cores, where
// compiling them per point took 1.5-4.7 s).
TEST(Http, ATenThousandPointStudyIsAnsweredInTime) {
  TestServer s(opts_no_workers());
  auto c = s.client();
  c.set_read_timeout(60, 0);
  const json base = ccmpd::test::read_json(ccmpd::test::source_path("jobs/bar1d/case_e.json"));
  for (const bool distinct : {false, true}) {
    json values = json::array();
    for (int i = 0; i < 10000; ++i) values.push_back(distinct ? 1.0 + i * 1e-4 : 1.0);
    const json study = {{"name", distinct ? "distinct" : "equal"}, {"base", base}, {"mode", "zip"}, {"sweep", {{"/material/E", values}}}};
    const auto t0 = Steady::now();
    auto r = c.Post("/v1/studies", study.dump(), "application/json");
    const double took = seconds_since(t0);
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 202) << r->body;
    EXPECT_EQ(json::parse(r->body)["points"], 10000);
    EXPECT_LT(took, 5.0) << (distinct ? "distinct" : "equal");
    const json page = json::parse(c.Get((r->get_header_value("Location") + "?limit=100").c_str())->body);
    EXPECT_EQ(page["total_points"], 10000);
    EXPECT_EQ(page["counts"]["queued"], 10000);
    std::printf("10,000 %s points: POST answered in %.2f s\n", distinct ? "distinct" : "equal", took);
  }
  // One job for the equal values; the distinct ones' first point (E = 1.0) is that job again.
  EXPECT_EQ(s.store().spec_storage().jobs, 10000);
}

// A job is stored as a patch only where the patch gives back the exact text that was hashed: a
// point whose 1.0 the base holds as 1 (equal to json's ==, not in print) keeps its full spec.
TEST(StudyStorage, APatchThatWouldChangeTheTextIsNotUsed) {
  TempDir dir;
  FakeClock clock;
  auto opened = Store::open(dir / "db.sqlite", clock);
  ASSERT_TRUE(opened.ok());
  Store& store = **opened;
  const json a = {{"scene", "bar1d"}, {"x", 1}, {"y", 0.0}, {"k~/", {{"a/b", 1}}}};
  json b = a;
  b["x"] = 1.0;
  json c = a;
  c["y"] = -0.0;
  json d = a;
  d["k~/"]["a/b"] = 2;
  std::vector<StudyPointInput> points;
  for (const json* spec : {&a, static_cast<const json*>(&b), static_cast<const json*>(&c), static_cast<const json*>(&d)})
    points.push_back({{{"/i", points.size()}}, NewJob{ccmpd::sha256_hex(spec->dump()), *spec, "bar1d"}});
  const auto s = store.submit_study("texts", json::object(), "zip", points, false);
  const SpecStorage st = store.spec_storage();
  EXPECT_EQ(st.jobs, 4);
  EXPECT_EQ(st.full_specs, 2);  // b and c; a and d (a key with '~' and '/') are patches
  const auto rows = store.study_points(s.id);
  ASSERT_EQ(rows.size(), 4u);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const auto job = store.job(rows[i].job.id);
    EXPECT_EQ(job->spec.dump(), points[i].job->spec.dump()) << i;
    EXPECT_EQ(ccmpd::sha256_hex(job->spec.dump()), job->spec_hash) << i;
  }
}
