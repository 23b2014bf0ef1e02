#pragma once
// A whole service instance in the test process (store, HTTP on an ephemeral port, optional local
// workers that run the real engine binary): the fixture of test_http.cpp and test_web.cpp.
#include <httplib.h>

#include <cstddef>
#include <memory>
#include <string>
#include <thread>

#include "store/clock.hpp"
#include "store/h5_result.hpp"
#include "http/http.hpp"
#include "jobs/launcher.hpp"
#include "studies/service.hpp"
#include "store/store.hpp"
#include "test_support.hpp"
#include "jobs/worker.hpp"

namespace ccmpd::test {

struct ServiceOptions {
  bool start_workers = true;   // false: the pool exists (jobs stay queued) but never claims
  int worker_count = 2;        // 0: no pool at all
  std::string token;
  std::size_t max_body = 1u << 20;
  std::string owner = "test";  // worker lease owner prefix
  // Connection handling and health (server::HttpConfig's defaults unless a test shortens them).
  int http_threads = server::HttpConfig{}.threads;
  int accept_threads = server::HttpConfig{}.accept_threads;
  double read_timeout_s = server::HttpConfig{}.read_timeout_s;
  int keep_alive_timeout_s = server::HttpConfig{}.keep_alive_timeout_s;
  int keep_alive_max = server::HttpConfig{}.keep_alive_max;
  double health_probe_s = server::HttpConfig{}.health_probe_s;
};

/// Children run the real engine with a short lease and heartbeat and generous limits.
inline server::WorkerConfig test_worker_config(const server::DataDir& data) {
  server::WorkerConfig wc;
  wc.work_dir = data.work_dir();
  wc.engine = CCMPD_BINARY;
  wc.lease_s = 10;
  wc.heartbeat_s = 0.5;
  wc.limits.wall_s = 120;
#if defined(__SANITIZE_ADDRESS__)
  wc.limits.memory_bytes = 0;  // ASan reserves terabytes of address space
#else
  wc.limits.memory_bytes = std::size_t(2) << 30;
#endif
  return wc;
}

class InProcessService {
 public:
  explicit InProcessService(ServiceOptions o = {}) {
    using namespace ccmpd::server;
    data_ = std::move(*DataDir::open(dir_ / "data"));
    store_ = std::move(*Store::open(data_->db_path(), clock_));
    writer_ = std::make_unique<Hdf5ResultWriter>(data_->results_dir());
    if (o.worker_count > 0)
      pool_ = std::make_unique<WorkerPool>(data_->db_path(), launcher_, *writer_, clock_, test_worker_config(*data_), o.worker_count,
                                           o.owner);
    HttpConfig hc;
    hc.port = 0;
    hc.token = o.token;
    hc.max_body = o.max_body;
    hc.threads = o.http_threads;
    hc.accept_threads = o.accept_threads;
    hc.read_timeout_s = o.read_timeout_s;
    hc.keep_alive_timeout_s = o.keep_alive_timeout_s;
    hc.keep_alive_max = o.keep_alive_max;
    hc.health_probe_s = o.health_probe_s;
    http_ = std::make_unique<HttpService>(*store_, hc, [this] { if (pool_) pool_->notify(); }, o.worker_count);
    port_ = http_->bind();
    if (pool_ && o.start_workers) pool_->start();
    thread_ = std::thread([this] { http_->listen(); });
  }
  ~InProcessService() {
    http_->stop();
    thread_.join();
    if (pool_) pool_->stop();
  }
  InProcessService(const InProcessService&) = delete;
  InProcessService& operator=(const InProcessService&) = delete;

  int port() const { return port_; }
  httplib::Client client() const {
    httplib::Client c("127.0.0.1", port_);
    c.set_read_timeout(30, 0);
    return c;
  }
  server::Store& store() { return *store_; }
  const TempDir& dir() const { return dir_; }

 private:
  TempDir dir_;
  server::SystemClock clock_;
  std::unique_ptr<server::DataDir> data_;
  std::unique_ptr<server::Store> store_;
  server::PosixLauncher launcher_{50};
  std::unique_ptr<server::Hdf5ResultWriter> writer_;
  std::unique_ptr<server::WorkerPool> pool_;
  std::unique_ptr<server::HttpService> http_;
  std::thread thread_;
  int port_ = -1;
};

}  // namespace ccmpd::test
