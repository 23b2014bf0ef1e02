#include "http/answer_cache.hpp"

namespace ccmpd::server {

std::shared_ptr<const KeptAnswer> AnswerCache::kept_locked(const std::string& key, std::uint64_t version) {
  if (any_version_ && version == version_) {
    if (auto it = answers_.find(key); it != answers_.end()) {
      ++hits_;
      return it->second;
    }
  }
  return nullptr;
}

std::shared_ptr<const KeptAnswer> AnswerCache::find(const std::string& key, std::uint64_t version) {
  std::lock_guard lock(mutex_);
  if (auto kept = kept_locked(key, version)) return kept;
  ++misses_;
  return nullptr;
}

void AnswerCache::keep(const std::string& key, std::uint64_t version, KeptAnswer answer) {
  keep_shared(key, version, std::make_shared<const KeptAnswer>(std::move(answer)));
}

void AnswerCache::keep_shared(const std::string& key, std::uint64_t version, std::shared_ptr<const KeptAnswer> answer) {
  const std::size_t size = answer->body.size() + key.size();
  if (size > max_bytes_ / 4) return;
  std::lock_guard lock(mutex_);
  if (!any_version_ || version != version_) {
    // Versions only grow while the store is open, but an answer built on an older version can
    // arrive after a newer one was kept: never let it replace the newer set.
    if (any_version_ && version < version_) return;
    answers_.clear();
    bytes_ = 0;
    version_ = version;
    any_version_ = true;
  }
  if (bytes_ + size > max_bytes_) {
    answers_.clear();
    bytes_ = 0;
  }
  auto [it, inserted] = answers_.try_emplace(key, nullptr);
  if (!inserted) bytes_ -= it->second->body.size() + key.size();
  it->second = std::move(answer);
  bytes_ += size;
}

std::shared_ptr<const KeptAnswer> AnswerCache::find_or_build(const std::string& key, std::uint64_t version,
                                                             const std::function<std::optional<KeptAnswer>()>& build) {
  std::shared_ptr<Flight> mine;
  {
    std::unique_lock lock(mutex_);
    if (auto kept = kept_locked(key, version)) return kept;
    if (auto it = flights_.find(key); it != flights_.end() && it->second->version == version) {
      const std::shared_ptr<Flight> theirs = it->second;
      ++waits_;
      done_.wait(lock, [&] { return theirs->finished; });
      if (theirs->answer) return theirs->answer;
      // Their build gave nothing to share (an error answer): build this one here.
    }
    ++misses_;
    mine = std::make_shared<Flight>();
    mine->version = version;
    flights_[key] = mine;  // a flight for an older version, if any, keeps running but is not joined
  }
  // Whatever happens in build() (an exception included), the waiters are woken.
  struct Land {
    AnswerCache& cache;
    const std::string& key;
    std::shared_ptr<Flight>& flight;
    ~Land() {
      {
        std::lock_guard lock(cache.mutex_);
        flight->finished = true;
        if (auto it = cache.flights_.find(key); it != cache.flights_.end() && it->second == flight) cache.flights_.erase(it);
      }
      cache.done_.notify_all();
    }
  } land{*this, key, mine};
  std::optional<KeptAnswer> built = build();
  if (!built) return nullptr;
  auto shared = std::make_shared<const KeptAnswer>(std::move(*built));
  {
    std::lock_guard lock(mutex_);
    mine->answer = shared;
  }
  keep_shared(key, version, shared);
  return nullptr;
}

AnswerCache::Counts AnswerCache::counts() const {
  std::lock_guard lock(mutex_);
  return {hits_, misses_, waits_, answers_.size(), bytes_};
}

}  // namespace ccmpd::server
