#include "studies/service.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <set>

#include "store/text_file.hpp"
#include "studies/sweep.hpp"

namespace ccmpd::server {

std::string write_probe(const std::string& file) {
  const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return errno_text(errno);
  std::string why;
  const char block[4096] = {};
  std::size_t done = 0;
  while (done < sizeof block && why.empty()) {
    const ssize_t n = ::write(fd, block + done, sizeof block - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) why = errno_text(errno);
    else if (n == 0) why = errno_text(ENOSPC);
    else done += static_cast<std::size_t>(n);
  }
  if (why.empty() && ::fsync(fd) != 0) why = errno_text(errno);
  ::close(fd);
  ::unlink(file.c_str());
  return why;
}

Outcome<std::unique_ptr<DataDir>> DataDir::open(const std::string& path) {
  std::error_code ec;
  std::filesystem::create_directories(path, ec);
  if (ec) return Error{"", "cannot create data directory " + path + ": " + ec.message(), ErrorKind::io};
  for (const char* sub : {"/results", "/work"}) {
    std::filesystem::create_directories(path + sub, ec);
    if (ec) return Error{"", "cannot create " + path + sub + ": " + ec.message(), ErrorKind::io};
  }
  // The lock is an flock on the directory itself (an fd of DIR, held for the process's life and
  // released by the kernel however it ends, kill -9 included), not on a file in it: a lock file can
  // be deleted, and a second process would then lock a new file of the same name.
  const int fd = ::open(path.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return Error{"", "cannot open data directory " + path + ": " + errno_text(errno), ErrorKind::io};
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    ::close(fd);
    if (err == EWOULDBLOCK)
      return Error{"", "data directory " + path + " is in use by another ccmpd process (it holds the directory's lock)",
                   ErrorKind::resource};
    return Error{"", "cannot lock data directory " + path + ": " + errno_text(err), ErrorKind::io};
  }
  // Can DIR be written (and synced)? A full or read-only file system is refused here, in one line,
  // rather than by the first transaction or result file.
  if (auto probe = write_probe(path + "/.write-probe"); !probe.empty()) {
    ::close(fd);
    return Error{"", "data directory " + path + " is not writable: " + probe, ErrorKind::io};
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
    // "X.tmp" (older writers) and temporary_name's "X.tmp.PID.N" (the sidecar, a copied result file).
    if ((name.size() > 4 && name.compare(name.size() - 4, 4, ".tmp") == 0) || name.find(".tmp.") != std::string::npos)
      fs::remove(entry.path(), ec);
  }
}

int DataDir::remove_orphan_results(const std::vector<std::string>& stored) const {
  namespace fs = std::filesystem;
  std::set<std::string> keep;
  std::error_code ec;
  for (const auto& p : stored) keep.insert(fs::weakly_canonical(p, ec).string());
  int n = 0;
  for (const auto& entry : fs::directory_iterator(results_dir(), ec)) {
    // A result file, or the XDMF sidecar of one (j1.a1.xdmf beside j1.a1.h5).
    fs::path h5 = entry.path();
    if (h5.extension() == ".xdmf") h5.replace_extension(".h5");
    else if (h5.extension() != ".h5") continue;
    if (keep.count(fs::weakly_canonical(h5, ec).string()) == 0) n += fs::remove(entry.path(), ec) ? 1 : 0;
  }
  return n;
}

Outcome<SubmitOutcome> submit_job(Store& store, const json& spec, bool force, int max_attempts) {
  auto job = prepare_job(spec);
  if (!job) return job.errors();
  return store.submit_job(*job, force, max_attempts);
}

Outcome<SubmitOutcome> submit_study(Store& store, const json& study, bool force, int max_attempts) {
  auto prepared = prepare_study(study);
  if (!prepared) return prepared.errors();
  return store.submit_study(prepared->hash, study, prepared->mode, prepared->points, force, max_attempts);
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
