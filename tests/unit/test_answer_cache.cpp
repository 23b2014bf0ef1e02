// AnswerCache: answers kept for one store version, dropped when a newer version is kept, never
// replaced by an answer of an older version, and bounded in bytes.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "http/answer_cache.hpp"

using ccmpd::server::AnswerCache;
using ccmpd::server::KeptAnswer;

namespace {

KeptAnswer answer(const std::string& body) { return KeptAnswer{200, body, {{"Content-Type", "application/json"}}}; }

}  // namespace

TEST(AnswerCache, AnAnswerIsFoundOnlyAtItsVersionAndKey) {
  AnswerCache cache;
  EXPECT_EQ(cache.find("/v1/studies/s1?", 7), nullptr);
  cache.keep("/v1/studies/s1?", 7, answer("{\"a\":1}"));
  const auto hit = cache.find("/v1/studies/s1?", 7);
  ASSERT_NE(hit, nullptr);
  EXPECT_EQ(hit->body, "{\"a\":1}");
  ASSERT_EQ(hit->headers.size(), 1u);
  EXPECT_EQ(hit->headers[0].second, "application/json");
  EXPECT_EQ(cache.find("/v1/studies/s1?limit=20&", 7), nullptr);  // another query is another answer
  EXPECT_EQ(cache.find("/v1/studies/s1?", 8), nullptr);           // the store changed
  const auto c = cache.counts();
  EXPECT_EQ(c.hits, 1u);
  EXPECT_EQ(c.misses, 3u);
  EXPECT_EQ(c.answers, 1u);
  EXPECT_EQ(c.bytes, std::string("/v1/studies/s1?").size() + 7);
}

TEST(AnswerCache, KeepingANewerVersionDropsTheOlderAnswersAndAnOlderOneIsRefused) {
  AnswerCache cache;
  cache.keep("a", 3, answer("old a"));
  cache.keep("b", 3, answer("old b"));
  cache.keep("a", 4, answer("new a"));
  EXPECT_EQ(cache.find("b", 3), nullptr);
  EXPECT_EQ(cache.find("b", 4), nullptr);
  ASSERT_NE(cache.find("a", 4), nullptr);
  // A thread that read version 3 before the commit finishes its page after version 4 was kept.
  cache.keep("b", 3, answer("late b"));
  EXPECT_EQ(cache.find("b", 3), nullptr);
  EXPECT_EQ(cache.find("b", 4), nullptr);
  EXPECT_EQ(cache.find("a", 4)->body, "new a");
  EXPECT_EQ(cache.counts().answers, 1u);
}

TEST(AnswerCache, BytesStayWithinTheBoundAndLargeBodiesAreNotKept) {
  AnswerCache cache(1000);
  cache.keep("big", 1, answer(std::string(300, 'x')));  // over a quarter of the bound
  EXPECT_EQ(cache.find("big", 1), nullptr);
  for (int i = 0; i < 20; ++i) cache.keep("k" + std::to_string(i), 1, answer(std::string(200, 'y')));
  const auto c = cache.counts();
  EXPECT_LE(c.bytes, 1000u);
  EXPECT_GE(c.answers, 1u);
  EXPECT_NE(cache.find("k19", 1), nullptr);  // the newest is kept
  cache.keep("k19", 1, answer("short"));      // replacing an answer counts its bytes once
  EXPECT_EQ(cache.find("k19", 1)->body, "short");
  EXPECT_LE(cache.counts().bytes, 1000u);
}

// Many threads asking for the same stale answer at once: one builds it, the others wait for it.
TEST(AnswerCache, ConcurrentMissesBuildTheAnswerOnce) {
  AnswerCache cache;
  std::atomic<int> builds{0}, served{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < 16; ++i) {
    threads.emplace_back([&] {
      const auto kept = cache.find_or_build("/v1/studies/s1?", 5, [&]() -> std::optional<KeptAnswer> {
        ++builds;
        std::this_thread::sleep_for(std::chrono::milliseconds(200));  // long enough for all to arrive
        return answer("page");
      });
      if (!kept || kept->body == "page") ++served;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(builds.load(), 1);
  EXPECT_EQ(served.load(), 16);
  const auto c = cache.counts();
  EXPECT_EQ(c.misses, 1u);
  EXPECT_EQ(c.waits + c.hits, 15u);
  // A build that gives nothing (an error answer) is not shared: the next caller builds again,
  // and a build that throws still wakes whoever waits.
  int error_builds = 0;
  for (int i = 0; i < 2; ++i)
    EXPECT_EQ(cache.find_or_build("/v1/studies/s9?", 5, [&]() -> std::optional<KeptAnswer> { ++error_builds; return std::nullopt; }), nullptr);
  EXPECT_EQ(error_builds, 2);
  EXPECT_THROW(cache.find_or_build("/v1/jobs/j1?", 5, []() -> std::optional<KeptAnswer> { throw std::runtime_error("boom"); }),
               std::runtime_error);
  const auto after = cache.find_or_build("/v1/jobs/j1?", 5, [] { return std::optional<KeptAnswer>(answer("job")); });
  EXPECT_EQ(after, nullptr);  // built here, not stuck behind the failed flight
  EXPECT_EQ(cache.find("/v1/jobs/j1?", 5)->body, "job");
}
