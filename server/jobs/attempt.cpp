#include "jobs/attempt.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstring>
#include <sstream>

#include "studies/crack_figures.hpp"

namespace ccmpd::server {

json scheme_e_r(const json& history) {
  if (!history.is_array()) return nullptr;
  json out = json::object();
  for (const auto& h : history) {
    if (!h.is_object() || !h.contains("e_r") || !h["e_r"].is_object()) continue;
    const json step = h.contains("step") && h["step"].is_number() ? h["step"] : json();
    for (const auto& [typing, v] : h["e_r"].items()) {
      if (!v.is_number()) continue;
      const double e = v.get<double>();
      if (!std::isfinite(e)) continue;
      json& s = out[typing];
      s["last"] = e;
      s["last_step"] = step;
      if (!s.contains("max") || e > s["max"].get<double>()) {
        s["max"] = e;
        s["max_step"] = step;
      }
    }
  }
  return out.empty() ? json() : out;
}

json summarise_result(const json& r) {
  json s = json::object();
  for (const char* key : {"scene", "nodes", "pd_nodes", "horizon", "m", "dx", "sum_F", "sum_abs_F", "e_r",
                          "F_analytical", "gamma", "timings"}) {
    if (r.contains(key)) s[key] = r[key];
  }
  // Crack runs: the per-component e_r of the final reactions is degenerate (one pinned x dof gives
  // e_r_x = 1); the meaningful figure is the e_r of (89)/(91) per typing, from the history.
  if (r.contains("history")) {
    if (json schemes = scheme_e_r(r["history"]); !schemes.is_null()) s["e_r_schemes"] = std::move(schemes);
    // Once here rather than in every report: the trade-off figures need the whole history.
    if (json after = crack_figures(r); !after.is_null()) s["e_r_after_cracking"] = std::move(after);
  }
  return s;
}

namespace {

std::string last_lines(const std::string& text, std::size_t n) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '[') continue;  // progress lines
    lines.push_back(line);
  }
  std::string out;
  for (std::size_t i = lines.size() > n ? lines.size() - n : 0; i < lines.size(); ++i) out += (out.empty() ? "" : "\n") + lines[i];
  return out;
}

std::string signal_name(int sig) {
  const char* abbrev = ::sigabbrev_np(sig);  // glibc 2.32: "KILL"
  return abbrev ? std::string("SIG") + abbrev : std::string(strsignal(sig));
}

/// An allocation failed in the child: the engine's "out of memory" (ErrorKind::resource) exit, or
/// a std::bad_alloc that escaped (terminate, SIGABRT).
bool allocation_failed(const ChildResult& r) {
  if (r.err_tail.find("std::bad_alloc") != std::string::npos) return true;
  return r.signal == 0 && r.exit_code == exit_code(ErrorKind::resource) && r.err_tail.find("out of memory") != std::string::npos;
}

}  // namespace

bool transient_failure(const ChildResult& r) {
  if (!r.started || r.timed_out || r.output_overflow || r.stopped) return false;
  switch (r.signal) {
    case SIGKILL: case SIGTERM: case SIGINT: case SIGHUP: case SIGQUIT: return !allocation_failed(r);
    default: return false;
  }
}

bool transient_io_error(const std::string& reason) {
  for (int err : {ENOSPC, EIO, EDQUOT})
    if (reason.find(std::strerror(err)) != std::string::npos) return true;
  return false;
}

std::vector<std::string> job_environment(int threads_per_job, const char* server_tunables) {
  std::vector<std::string> env{"OMP_NUM_THREADS=" + std::to_string(std::max(1, threads_per_job))};
  if (server_tunables == nullptr) env.emplace_back("GLIBC_TUNABLES=glibc.malloc.hugetlb=1");
  return env;
}

std::string describe_failure(const ChildResult& r, const Limits& limits) {
  const std::string tail = last_lines(r.err_tail, 6);
  if (!r.started) return "could not start the engine: " + r.start_error;
  if (r.timed_out) return "wall-time limit of " + std::to_string(limits.wall_s) + " s exceeded; killed";
  if (r.output_overflow) return "the engine printed more than the output limit; killed";
  const std::string memory = allocation_failed(r) && limits.memory_bytes > 0
                                 ? "; an allocation failed under the memory limit (RLIMIT_AS) of " +
                                       std::to_string(limits.memory_bytes >> 20) + " MiB"
                                 : "";
  if (r.signal != 0) {
    std::string what = "killed by signal " + std::to_string(r.signal) + " (" + signal_name(r.signal) + ")";
    if (r.signal == SIGXCPU) what += ": CPU-time limit exceeded";
    return what + memory + (tail.empty() ? "" : ": " + tail);
  }
  // The engine's exit status says what kind of error ended it (exit_code(ErrorKind)).
  if (r.exit_code == exit_code(ErrorKind::invalid_spec)) return "invalid spec: " + tail;
  if (r.exit_code == exit_code(ErrorKind::resource)) return "refused (resources)" + memory + ": " + tail;
  return "run failed (exit " + std::to_string(r.exit_code) + ")" + memory + ": " + tail;
}

RunStats stats_of(const ChildResult& r) {
  RunStats s;
  s.wall_s = r.wall_s;
  s.cpu_s = r.cpu_s;
  s.max_rss_kb = r.max_rss_kb;
  s.exit_code = r.exit_code;
  s.signal = r.signal;
  return s;
}

AttemptResult run_engine_attempt(Launcher& launcher, ChildWatcher& watcher, ResultWriter& writer, const EngineAttempt& a) {
  AttemptResult out;
  out.child = launcher.run(a.launch, watcher);
  out.stats = stats_of(out.child);
  const ChildResult& child = out.child;
  if (child.stopped) {
    out.kind = AttemptResult::Kind::stopped;
    return out;
  }
  const bool exited_ok = child.started && child.signal == 0 && child.exit_code == 0 && !child.timed_out && !child.output_overflow;
  if (!exited_ok) {
    out.kind = AttemptResult::Kind::failed;
    out.error = describe_failure(child, a.launch.limits);
    // The engine writes its own result file, so a full disk shows as its I/O exit (1) with the
    // errno text in stderr: the disk's fault, retried like the server's own ENOSPC writes.
    out.transient = transient_failure(child) ||
                    (child.signal == 0 && child.exit_code == exit_code(ErrorKind::io) && transient_io_error(child.err_tail));
    return out;
  }
  out.result = json::parse(child.out, nullptr, false);
  if (out.result.is_discarded() || !out.result.is_object()) {
    out.kind = AttemptResult::Kind::failed;
    out.error = "the engine's output is not a JSON document";
    out.result = json();
    return out;
  }
  AdoptRequest request;
  request.source = a.out_dir + "/result.h5";
  request.job_id = a.job_id;
  request.attempt = a.attempt;
  request.stats = out.stats;
  auto adopted = writer.adopt(request);
  if (!adopted) {
    out.kind = AttemptResult::Kind::not_stored;
    out.error = "cannot store the result: " + format_errors(adopted.errors());
    out.transient = transient_io_error(out.error);
    return out;
  }
  out.kind = AttemptResult::Kind::stored;
  out.path = *adopted;
  return out;
}

}  // namespace ccmpd::server
