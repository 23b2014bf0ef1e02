#include "jobs/launcher.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <sstream>

extern char** environ;

namespace ccmpd::server {

bool parse_progress_line(const std::string& line, double& fraction, std::string& stage) {
  // "[ 30%] stage"
  if (line.size() < 6 || line[0] != '[') return false;
  const auto close = line.find("%]");
  if (close == std::string::npos) return false;
  char* end = nullptr;
  const std::string number = line.substr(1, close - 1);
  const double pct = std::strtod(number.c_str(), &end);
  if (end == number.c_str() || !std::isfinite(pct)) return false;
  fraction = std::min(1.0, std::max(0.0, pct / 100.0));
  stage = close + 2 < line.size() ? line.substr(close + 2) : std::string();
  while (!stage.empty() && stage.front() == ' ') stage.erase(stage.begin());
  return true;
}

std::string self_executable() {
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) return {};
  return std::string(buf, static_cast<std::size_t>(n));
}

namespace {

/// What the child needs between vfork and execve, prepared by the parent.
struct ChildSetup {
  char** argv = nullptr;
  char** envp = nullptr;
  int out_fd = -1, err_fd = -1, exec_fd = -1;  // write ends: stdout, stderr, and execve's errno
  pid_t parent = 0;
  rlimit cpu_limit{}, memory_limit{};  // rlim_cur 0: no limit
  int nice = 0;
};

/// The child between vfork and execve: it runs on the parent's memory (the parent waits), so it
/// only makes system calls on the prepared values and never returns. On exec failure it writes
/// errno to exec_fd.
[[noreturn, gnu::noinline]] void child_after_vfork(const ChildSetup& s) {
  ::setpgid(0, 0);
  sigset_t none;
  sigemptyset(&none);
  ::sigprocmask(SIG_SETMASK, &none, nullptr);  // the service blocks SIGINT/SIGTERM in its threads
  ::signal(SIGPIPE, SIG_DFL);
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);
  if (::getppid() != s.parent) ::_exit(127);
  ::dup2(s.out_fd, 1);
  ::dup2(s.err_fd, 2);
  const int devnull = ::open("/dev/null", O_RDONLY);
  if (devnull >= 0) ::dup2(devnull, 0);
  if (s.cpu_limit.rlim_cur > 0) ::setrlimit(RLIMIT_CPU, &s.cpu_limit);
  if (s.memory_limit.rlim_cur > 0) ::setrlimit(RLIMIT_AS, &s.memory_limit);
  if (s.nice > 0) ::setpriority(PRIO_PROCESS, 0, s.nice);
  ::execve(s.argv[0], s.argv, s.envp);
  const int err = errno;
  ssize_t ignored = ::write(s.exec_fd, &err, sizeof err);
  (void)ignored;
  ::_exit(127);
}

/// Starts the child: vfork, not fork. The child borrows the server's memory until execve instead of
/// copying its page tables: fork held the server's memory map locked for 4-48 ms per job (measured
/// under 50 pollers on the 2-vCPU VM), every HTTP thread that touched a fresh page waited, and the
/// copy-on-write faults after it cost the pollers too. Kept to this small function so that no
/// local of the caller lives across the vfork (the child shares the stack frame until it execs);
/// no signal handler is installed in the service (SIGPIPE is ignored), so nothing but the child's
/// own code runs before execve.
[[gnu::noinline]] pid_t vfork_exec(const ChildSetup& s) {
  const pid_t pid = ::vfork();
  if (pid == 0) child_after_vfork(s);
  return pid;
}

void close_fd(int& fd) {
  if (fd >= 0) ::close(fd);
  fd = -1;
}

}  // namespace

ChildResult PosixLauncher::run(const LaunchSpec& spec, ChildWatcher& watcher) {
  ChildResult r;
  if (spec.argv.empty()) { r.start_error = "empty argv"; return r; }

  // Everything the child needs is prepared before vfork (ChildSetup): between vfork and exec the
  // child only makes async-signal-safe system calls on it.
  std::vector<char*> argv;
  for (const auto& a : spec.argv) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  std::map<std::string, std::string> env_map;
  for (char** e = environ; e && *e; ++e) {
    std::string kv(*e);
    env_map[kv.substr(0, kv.find('='))] = kv;
  }
  for (const auto& kv : spec.env) env_map[kv.substr(0, kv.find('='))] = kv;
  std::vector<std::string> env_store;
  for (auto& [k, kv] : env_map) env_store.push_back(kv);
  std::vector<char*> envp;
  for (auto& kv : env_store) envp.push_back(kv.data());
  envp.push_back(nullptr);

  int out_pipe[2] = {-1, -1}, err_pipe[2] = {-1, -1}, exec_pipe[2] = {-1, -1};
  if (::pipe2(out_pipe, O_CLOEXEC) != 0 || ::pipe2(err_pipe, O_CLOEXEC) != 0 || ::pipe2(exec_pipe, O_CLOEXEC) != 0) {
    r.start_error = std::string("pipe: ") + std::strerror(errno);
    return r;
  }
  ChildSetup setup;
  setup.argv = argv.data();
  setup.envp = envp.data();
  setup.out_fd = out_pipe[1];
  setup.err_fd = err_pipe[1];
  setup.exec_fd = exec_pipe[1];
  setup.parent = ::getpid();
  if (spec.limits.cpu_s > 0) {
    setup.cpu_limit.rlim_cur = static_cast<rlim_t>(std::ceil(spec.limits.cpu_s));
    setup.cpu_limit.rlim_max = setup.cpu_limit.rlim_cur + 1;
  }
  if (spec.limits.memory_bytes > 0)
    setup.memory_limit.rlim_cur = setup.memory_limit.rlim_max = static_cast<rlim_t>(spec.limits.memory_bytes);
  setup.nice = spec.nice;
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = vfork_exec(setup);
  if (pid < 0) {
    r.start_error = std::string("vfork: ") + std::strerror(errno);
    for (int fd : {out_pipe[0], out_pipe[1], err_pipe[0], err_pipe[1], exec_pipe[0], exec_pipe[1]}) ::close(fd);
    return r;
  }
  // Parent.
  ::setpgid(pid, pid);  // also from here, so that the group exists before any kill
  ::close(out_pipe[1]);
  ::close(err_pipe[1]);
  ::close(exec_pipe[1]);
  int exec_errno = 0;
  if (::read(exec_pipe[0], &exec_errno, sizeof exec_errno) == static_cast<ssize_t>(sizeof exec_errno)) {
    r.start_error = std::string("exec ") + spec.argv[0] + ": " + std::strerror(exec_errno);
  } else {
    r.started = true;
  }
  ::close(exec_pipe[0]);

  int out_fd = out_pipe[0], err_fd = err_pipe[0];
  std::string err_line;
  bool killed = false;
  auto kill_child = [&]() {
    if (!killed) { ::kill(-pid, SIGKILL); ::kill(pid, SIGKILL); killed = true; }
  };
  char buf[65536];
  while (out_fd >= 0 || err_fd >= 0) {
    pollfd fds[2];
    int n = 0;
    if (out_fd >= 0) fds[n++] = {out_fd, POLLIN, 0};
    if (err_fd >= 0) fds[n++] = {err_fd, POLLIN, 0};
    const int rc = ::poll(fds, static_cast<nfds_t>(n), poll_ms_);
    if (rc < 0 && errno != EINTR) break;
    for (int i = 0; i < n && rc > 0; ++i) {
      if (!(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      const ssize_t got = ::read(fds[i].fd, buf, sizeof buf);
      if (got <= 0) {
        if (fds[i].fd == out_fd) close_fd(out_fd); else close_fd(err_fd);
        continue;
      }
      if (fds[i].fd == out_fd) {
        r.out.append(buf, static_cast<std::size_t>(got));
        if (r.out.size() > spec.max_stdout_bytes) { r.output_overflow = true; kill_child(); close_fd(out_fd); }
      } else {
        r.err_tail.append(buf, static_cast<std::size_t>(got));
        for (char ch : std::string_view(buf, static_cast<std::size_t>(got))) {
          if (ch == '\n' || ch == '\r') {
            if (!err_line.empty()) watcher.on_stderr_line(err_line);
            err_line.clear();
          } else if (err_line.size() < 4096) {
            err_line += ch;
          }
        }
        if (r.err_tail.size() > 16384) r.err_tail.erase(0, r.err_tail.size() - 8192);
      }
    }
    if (!killed) {
      const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (spec.limits.wall_s > 0 && elapsed > spec.limits.wall_s) { r.timed_out = true; kill_child(); }
      else if (!watcher.keep_going()) { r.stopped = true; kill_child(); }
    }
  }
  close_fd(out_fd);
  close_fd(err_fd);
  if (!err_line.empty()) watcher.on_stderr_line(err_line);

  int status = 0;
  rusage usage{};
  while (::wait4(pid, &status, 0, &usage) < 0 && errno == EINTR) {}
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.cpu_s = static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
            1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
  r.max_rss_kb = usage.ru_maxrss;
  if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  if (WIFSIGNALED(status)) r.signal = WTERMSIG(status);
  if (!killed) ::kill(-pid, SIGKILL);  // any grandchildren left in the group
  return r;
}

std::string find_executable(const std::string& name) {
  if (name.find('/') != std::string::npos) return name;
  const char* path = std::getenv("PATH");
  std::stringstream in(path ? path : "/usr/local/bin:/usr/bin:/bin");
  std::string dir;
  while (std::getline(in, dir, ':')) {
    const std::string p = (dir.empty() ? "." : dir) + "/" + name;
    if (::access(p.c_str(), X_OK) == 0) return p;
  }
  return name;
}

}  // namespace ccmpd::server
