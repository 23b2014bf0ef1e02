// The memory bandwidth the cores share: a triad a[i] = b[i] + s c[i] over arrays far larger than
// the caches, run by 1, 2, ... processes at once (one per core, pinned), each reporting its rate over
// all its repeats. The ratio of the aggregate to one process's is the ceiling of strong scaling for a
// bandwidth-bound solve (sparse products, AMG smoothing) on this machine: docs/benchmarks.md,
// "strong scaling" of the PETSc backend.
// usage: ccmpd_bench_memory_bandwidth [--processes 1,2] [--mb 320] [--repeats 10]
#include <sched.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

namespace {

/// One process's triad rate in GB/s over all its repeats (3 arrays of `n` doubles: 2 read, 1
/// written per element): the whole run, not the best repeat, so that the processes overlap.
double triad_rate(std::size_t n, int repeats) {
  std::vector<double> a(n, 0.0), b(n, 1.0), c(n, 2.0);
  const auto t = std::chrono::steady_clock::now();
  for (int r = 0; r < repeats; ++r)
    for (std::size_t i = 0; i < n; ++i) a[i] = b[i] + 1.5 * c[i];
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
  if (a[n / 2] != 4.0) std::fprintf(stderr, "triad gave %g, not 4\n", a[n / 2]);  // keeps the loop
  return 3.0 * 8.0 * static_cast<double>(n) * repeats / s / 1e9;
}

/// `p` processes at once, released together; their rates.
std::vector<double> run_together(int p, std::size_t n, int repeats) {
  int ready[2], go[2], result[2];
  if (::pipe(ready) != 0 || ::pipe(go) != 0 || ::pipe(result) != 0) std::exit(1);
  std::vector<pid_t> kids;
  for (int k = 0; k < p; ++k) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      cpu_set_t set;
      CPU_ZERO(&set);
      CPU_SET(k % std::max(1L, ::sysconf(_SC_NPROCESSORS_ONLN)), &set);
      ::sched_setaffinity(0, sizeof set, &set);
      std::vector<double> warm(n, 1.0);  // pages touched before the start, like the arrays below
      char byte = 1;
      if (::write(ready[1], &byte, 1) != 1 || ::read(go[0], &byte, 1) != 1) ::_exit(1);
      const double rate = triad_rate(n, repeats);
      if (::write(result[1], &rate, sizeof rate) != sizeof rate) ::_exit(1);
      ::_exit(warm[0] == 1.0 ? 0 : 1);
    }
    kids.push_back(pid);
  }
  char byte = 0;
  for (int k = 0; k < p; ++k)
    if (::read(ready[0], &byte, 1) != 1) std::exit(1);
  for (int k = 0; k < p; ++k)
    if (::write(go[1], &byte, 1) != 1) std::exit(1);
  std::vector<double> rates(static_cast<std::size_t>(p));
  for (auto& r : rates)
    if (::read(result[0], &r, sizeof r) != sizeof r) std::exit(1);
  for (pid_t pid : kids) ::waitpid(pid, nullptr, 0);
  return rates;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<int> processes{1, 2};
  double mb = 320;
  int repeats = 10;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::printf("usage: ccmpd_bench_memory_bandwidth [--processes 1,2] [--mb 320 (each array)] [--repeats 10]\n");
      return 0;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "ccmpd_bench_memory_bandwidth: %s needs a value (see --help)\n", a.c_str());
      return 2;
    }
    const std::string v = argv[++i];
    if (a == "--processes") {
      processes.clear();
      std::stringstream in(v);
      for (std::string item; std::getline(in, item, ',');) processes.push_back(std::atoi(item.c_str()));
    } else if (a == "--mb") {
      mb = std::atof(v.c_str());
    } else if (a == "--repeats") {
      repeats = std::atoi(v.c_str());
    } else {
      std::fprintf(stderr, "ccmpd_bench_memory_bandwidth: unknown option %s (see --help)\n", a.c_str());
      return 2;
    }
  }
  if (processes.empty() || mb <= 0 || repeats < 1 || std::any_of(processes.begin(), processes.end(), [](int p) { return p < 1; })) {
    std::fprintf(stderr, "ccmpd_bench_memory_bandwidth: --processes takes counts >= 1, --mb > 0, --repeats >= 1\n");
    return 2;
  }
  const auto n = static_cast<std::size_t>(mb * 1e6 / 8.0);
  std::printf("triad over 3 arrays of %.0f MB, %d repeats, one process per core (%ld cores)\n", mb, repeats,
              ::sysconf(_SC_NPROCESSORS_ONLN));
  double one = 0.0;
  for (int p : processes) {
    const auto rates = run_together(p, n, repeats);
    double sum = 0.0;
    std::string each;
    for (double r : rates) {
      sum += r;
      char buf[32];
      std::snprintf(buf, sizeof buf, "%s%.1f", each.empty() ? "" : " ", r);
      each += buf;
    }
    if (p == 1) one = sum;
    std::printf("%d process(es): %.1f GB/s in all (each: %s)", p, sum, each.c_str());
    if (one > 0 && p > 1) std::printf(", %.2fx one process's", sum / one);
    std::printf("\n");
  }
  return 0;
}
