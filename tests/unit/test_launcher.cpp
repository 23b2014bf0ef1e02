// Child processes: exit codes, output capture, progress lines, limits, kill on request.
#include <gtest/gtest.h>

#include <sys/resource.h>

#include <chrono>
#include <string>

#include "jobs/launcher.hpp"

using namespace ccmpd::server;

namespace {

class Recorder final : public ChildWatcher {
 public:
  std::vector<std::string> lines;
  int polls = 0;
  int stop_after_polls = -1;
  void on_stderr_line(const std::string& line) override { lines.push_back(line); }
  bool keep_going() override { return stop_after_polls < 0 || ++polls < stop_after_polls; }
};

LaunchSpec sh(const std::string& script) {
  LaunchSpec s;
  s.argv = {"/bin/sh", "-c", script};
  return s;
}

}  // namespace

TEST(Launcher, ParsesProgressLines) {
  double f = 0;
  std::string stage;
  ASSERT_TRUE(parse_progress_line("[ 30%] reactions F = K u", f, stage));
  EXPECT_DOUBLE_EQ(f, 0.30);
  EXPECT_EQ(stage, "reactions F = K u");
  ASSERT_TRUE(parse_progress_line("[100%] done", f, stage));
  EXPECT_DOUBLE_EQ(f, 1.0);
  EXPECT_FALSE(parse_progress_line("ccmpd: warning: x", f, stage));
  EXPECT_FALSE(parse_progress_line("[abc%] x", f, stage));
}

TEST(Launcher, CapturesStdoutStderrAndExitCode) {
  PosixLauncher launcher(20);
  Recorder rec;
  auto r = launcher.run(sh("echo '{\"a\": 1}'; echo '[ 50%] half' >&2; echo 'oops' >&2; exit 3"), rec);
  ASSERT_TRUE(r.started);
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_EQ(r.signal, 0);
  EXPECT_EQ(r.out, "{\"a\": 1}\n");
  ASSERT_EQ(rec.lines.size(), 2u);
  EXPECT_EQ(rec.lines[0], "[ 50%] half");
  EXPECT_NE(r.err_tail.find("oops"), std::string::npos);
}

TEST(Launcher, ReportsExecFailure) {
  PosixLauncher launcher(20);
  Recorder rec;
  LaunchSpec s;
  s.argv = {"/nonexistent/ccmpd"};
  auto r = launcher.run(s, rec);
  EXPECT_FALSE(r.started);
  EXPECT_NE(r.start_error.find("No such file"), std::string::npos);
}

TEST(Launcher, PassesEnvironment) {
  PosixLauncher launcher(20);
  Recorder rec;
  auto s = sh("echo $OMP_NUM_THREADS");
  s.env = {"OMP_NUM_THREADS=3"};
  EXPECT_EQ(launcher.run(s, rec).out, "3\n");
}

// Field 19 of /proc/self/stat is the niceness: the child runs at spec.nice, the default leaves
// it at the parent's.
TEST(Launcher, RunsTheChildAtItsNiceness) {
  PosixLauncher launcher(20);
  Recorder rec;
  const std::string niceness = "cut -d' ' -f19 /proc/self/stat";
  auto s = sh(niceness);
  s.nice = 10;
  EXPECT_EQ(launcher.run(s, rec).out, "10\n");
  EXPECT_EQ(launcher.run(sh(niceness), rec).out, std::to_string(::getpriority(PRIO_PROCESS, 0)) + "\n");
}

TEST(Launcher, WallTimeLimitKillsTheWholeGroup) {
  PosixLauncher launcher(20);
  Recorder rec;
  auto s = sh("sleep 30 & sleep 30; echo never");
  s.limits.wall_s = 0.3;
  const auto t0 = std::chrono::steady_clock::now();
  auto r = launcher.run(s, rec);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_TRUE(r.timed_out);
  EXPECT_EQ(r.signal, SIGKILL);
  EXPECT_LT(took, 5.0);  // the background sleep (same group) did not keep the pipes open
  EXPECT_EQ(r.out, "");
}

TEST(Launcher, WatcherCanStopTheChild) {
  PosixLauncher launcher(20);
  Recorder rec;
  rec.stop_after_polls = 3;
  auto r = launcher.run(sh("sleep 30"), rec);
  EXPECT_TRUE(r.stopped);
  EXPECT_FALSE(r.timed_out);
  EXPECT_EQ(r.signal, SIGKILL);
}

TEST(Launcher, MemoryLimitStopsAGreedyChild) {
  PosixLauncher launcher(20);
  Recorder rec;
  // The shell holds ~200 MB in a variable; 64 MiB of address space cannot.
  auto s = sh("x=$(head -c 200000000 /dev/zero | tr '\\0' a); echo ${#x}");
  s.limits.memory_bytes = std::size_t(64) << 20;
  auto r = launcher.run(s, rec);
  EXPECT_TRUE(r.exit_code != 0 || r.signal != 0) << r.out;
  EXPECT_NE(r.out, "200000000\n");
}

TEST(Launcher, MeasuresCpuTime) {
  PosixLauncher launcher(20);
  Recorder rec;
  auto r = launcher.run(sh("i=0; while [ $i -lt 300000 ]; do i=$((i+1)); done; echo $i"), rec);
  EXPECT_EQ(r.out, "300000\n");
  EXPECT_GT(r.cpu_s, 0.01);
  EXPECT_GT(r.max_rss_kb, 0);
  EXPECT_GE(r.wall_s, r.cpu_s * 0.5);
}
