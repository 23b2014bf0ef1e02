#pragma once
// Child processes: the workers run every spec in a child (fork/exec of the ccmpd binary itself), so a
// crashing or runaway solve cannot take the service down. Limits: wall time (the parent kills),
// CPU time and address space (setrlimit in the child). The child dies with its parent
// (PR_SET_PDEATHSIG) and runs in its own process group, which a kill takes down whole.
#include <cstddef>
#include <string>
#include <vector>

namespace ccmpd::server {

struct Limits {
  double wall_s = 0.0;              // 0: none; the parent kills the child after this long
  double cpu_s = 0.0;               // 0: none; RLIMIT_CPU
  std::size_t memory_bytes = 0;     // 0: none; RLIMIT_AS
};

struct LaunchSpec {
  std::vector<std::string> argv;    // argv[0] is the executable path
  std::vector<std::string> env;     // extra NAME=VALUE entries on top of the parent's environment
  Limits limits;
  int nice = 0;                     // > 0: the child's niceness (setpriority), so batch work yields to the server
  std::size_t max_stdout_bytes = 64u << 20;
};

struct ChildResult {
  bool started = false;
  std::string start_error;
  int exit_code = -1;               // when it exited
  int signal = 0;                   // when a signal ended it
  bool timed_out = false;           // killed for the wall-time limit
  bool stopped = false;             // killed because the watcher asked
  bool output_overflow = false;     // killed for writing more than max_stdout_bytes
  std::string out;                  // all of stdout
  std::string err_tail;             // the last few KiB of stderr
  double wall_s = 0.0;
  double cpu_s = 0.0;               // user + system of the child (wait4 rusage)
  long max_rss_kb = 0;              // peak resident set of the child
};

/// Callbacks while a child runs (on the launching thread).
class ChildWatcher {
 public:
  virtual ~ChildWatcher() = default;
  virtual void on_stderr_line(const std::string& line) = 0;
  /// Polled a few times a second; false kills the child.
  virtual bool keep_going() = 0;
};

class Launcher {
 public:
  virtual ~Launcher() = default;
  /// Runs the child to its end; never throws.
  virtual ChildResult run(const LaunchSpec& spec, ChildWatcher& watcher) = 0;
};

class PosixLauncher final : public Launcher {
 public:
  explicit PosixLauncher(int poll_ms = 100) : poll_ms_(poll_ms) {}
  ChildResult run(const LaunchSpec& spec, ChildWatcher& watcher) override;

 private:
  int poll_ms_;
};

/// "[ 30%] stage" -> fraction 0.30 and "stage"; false for other lines.
bool parse_progress_line(const std::string& line, double& fraction, std::string& stage);

/// `name` found on PATH (unchanged when it holds a '/' or is not found).
std::string find_executable(const std::string& name);

/// Path of the running executable (/proc/self/exe).
std::string self_executable();

}  // namespace ccmpd::server
