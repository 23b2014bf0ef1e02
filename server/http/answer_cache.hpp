#pragma once
// GET answers kept while the store is unchanged. Fifty dashboards polling one running study ask for
// the same page ten times a second each; between two commits to the store every one of those
// answers is the same bytes, so the page is built once per change of the store (a worker's
// heartbeat, a job's start or end) instead of once per request. Nothing here knows about HTTP.
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

namespace ccmpd::server {

/// One kept answer: the status, the body and the headers its handler set (Content-Type among them).
struct KeptAnswer {
  int status = 200;
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;
};

/// Answers by key (a request's path and query), all for one store version: keeping an answer for
/// a newer version drops every older one. Bounded: at most max_bytes of bodies; a body over a
/// quarter of that is not kept. Safe to share between the connection threads.
class AnswerCache {
 public:
  explicit AnswerCache(std::size_t max_bytes = std::size_t{32} << 20) : max_bytes_(max_bytes) {}

  /// The answer kept for key at this version, or null.
  std::shared_ptr<const KeptAnswer> find(const std::string& key, std::uint64_t version);

  /// The answer for key at version: the kept one; or the one another thread is building for the
  /// same key and version, waited for; or build() run here (its answer, when it gives one, is
  /// kept). Why wait: each commit (a heartbeat, a job's start or end) makes every answer stale at
  /// once, and fifty pollers building the same page side by side made the slowest wait for all
  /// the others. Null when build() ran here or gave nothing (an error answer, never shared).
  std::shared_ptr<const KeptAnswer> find_or_build(const std::string& key, std::uint64_t version,
                                                  const std::function<std::optional<KeptAnswer>()>& build);

  /// Keeps answer for key at version (read before the answer was built, so that a commit while it
  /// was built makes it stale, never a newer state under an older number).
  void keep(const std::string& key, std::uint64_t version, KeptAnswer answer);

  struct Counts {
    std::uint64_t hits = 0, misses = 0, waits = 0;  // waits: answers another thread was building
    std::size_t answers = 0, bytes = 0;
  };
  Counts counts() const;

 private:
  void keep_shared(const std::string& key, std::uint64_t version, std::shared_ptr<const KeptAnswer> answer);
  /// The kept answer for key at version (counted as a hit), or null; mutex_ held by the caller.
  std::shared_ptr<const KeptAnswer> kept_locked(const std::string& key, std::uint64_t version);

  mutable std::mutex mutex_;
  std::size_t max_bytes_;
  std::uint64_t version_ = 0;
  bool any_version_ = false;
  std::unordered_map<std::string, std::shared_ptr<const KeptAnswer>> answers_;
  std::size_t bytes_ = 0;
  std::uint64_t hits_ = 0, misses_ = 0, waits_ = 0;

  /// An answer being built: waiters sleep on done_ until answer is set or the build gave nothing.
  struct Flight {
    std::uint64_t version = 0;
    bool finished = false;
    std::shared_ptr<const KeptAnswer> answer;
  };
  std::unordered_map<std::string, std::shared_ptr<Flight>> flights_;
  std::condition_variable done_;
};

}  // namespace ccmpd::server
