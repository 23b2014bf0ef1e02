#include "studies/service.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <set>

#include "studies/sweep.hpp"

namespace ccmpd::server {

Outcome<std::unique_ptr<DataDir>> DataDir::open(const std::string& path) {
  std::error_code ec;
  std::filesystem::create_directories(path, ec);
  if (ec) return Error{"", "cannot create data directory " + path + ": " + ec.message(), ErrorKind::io};
  for (const char* sub : {"/results", "/work"}) {
    std::filesystem::create_directories(path + sub, ec);
    if (ec) return Error{"", "cannot create " + path + sub + ": " + ec.message(), ErrorKind::io};
  }
  const std::string lock = path + "/lock";
  const int fd = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) return Error{"", "cannot open " + lock + ": " + std::strerror(errno), ErrorKind::io};
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    ::close(fd);
    return Error{"", "data directory " + path + " is in use by another ccmpd process (" + lock + " is locked)",
                 ErrorKind::resource};
  }
  const std::string pid = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd, 0) == 0) {
    ssize_t ignored = ::write(fd, pid.data(), pid.size());
    (void)ignored;
  }
  return std::unique_ptr<DataDir>(new DataDir(std::filesystem::absolute(path).lexically_normal().string(), fd));
}

DataDir::~DataDir() {
  if (lock_fd_ >= 0) ::close(lock_fd_);
}

void DataDir::clean_scratch() const {
  namespace fs = std::filesystem;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(work_dir(), ec)) fs::remove_all(entry.path(), ec);
  for (const auto& entry : fs::directory_iterator(results_dir(), ec)) {
    const auto name = entry.path().filename().string();
    if (name.size() > 4 && name.compare(name.size() - 4, 4, ".tmp") == 0) fs::remove(entry.path(), ec);
  }
}

int DataDir::remove_orphan_results(const std::vector<std::string>& stored) const {
  namespace fs = std::filesystem;
  std::set<std::string> keep;
  std::error_code ec;
  for (const auto& p : stored) keep.insert(fs::weakly_canonical(p, ec).string());
  int n = 0;
  for (const auto& entry : fs::directory_iterator(results_dir(), ec)) {
    if (entry.path().extension() != ".h5") continue;
    if (keep.count(fs::weakly_canonical(entry.path(), ec).string()) == 0) n += fs::remove(entry.path(), ec) ? 1 : 0;
  }
  return n;
}

Outcome<SubmitOutcome> submit_job(Store& store, const json& spec, bool force) {
  auto job = prepare_job(spec);
  if (!job) return job.errors();
  return store.submit_job(*job, force);
}

Outcome<SubmitOutcome> submit_study(Store& store, const json& study, bool force) {
  auto prepared = prepare_study(study);
  if (!prepared) return prepared.errors();
  return store.submit_study(prepared->hash, study, prepared->mode, prepared->points, force);
}

std::int64_t parse_ref(const std::string& text, char prefix) {
  std::string digits = text;
  if (!digits.empty() && digits[0] == prefix) digits.erase(0, 1);
  if (digits.empty() || digits.size() > 18) return 0;
  for (char c : digits)
    if (c < '0' || c > '9') return 0;
  return std::stoll(digits);
}

}  // namespace ccmpd::server
