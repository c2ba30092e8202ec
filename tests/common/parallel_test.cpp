// The one worker pool (common/parallel.h): every item once, the first error stops the job and reaches the caller,
// the tick runs on the caller's thread and sees the end, and the default thread count's rules.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

#include "airalign/common/parallel.h"

namespace airalign {
namespace {

TEST(ParallelFor, RunsEveryItemExactlyOnce) {
  for (int threads : {1, 2, 5}) {
    for (bool with_tick : {false, true}) {
      std::vector<std::atomic<int>> hits(1000);
      size_t last_tick = 0;
      std::function<void(size_t)> tick;
      if (with_tick) tick = [&](size_t done) { last_tick = done; };
      parallel_for(
          hits.size(), threads, [&](size_t i) { hits[i].fetch_add(1); }, tick);
      for (size_t i = 0; i < hits.size(); ++i) ASSERT_EQ(hits[i].load(), 1) << i << " threads " << threads;
      if (with_tick) EXPECT_EQ(last_tick, hits.size());
    }
  }
}

TEST(ParallelFor, TheFirstErrorStopsTheJobAndIsRethrown) {
  std::atomic<size_t> ran{0};
  EXPECT_THROW(parallel_for(100000, 2,
                            [&](size_t i) {
                              ran.fetch_add(1);
                              if (i == 10) throw std::runtime_error("item 10");
                            }),
               std::runtime_error);
  // Nothing more is handed out after the failure: far fewer than all items ran.
  EXPECT_LT(ran.load(), 100000u);
  try {
    parallel_for(50, 3, [](size_t i) {
      if (i == 7) throw std::invalid_argument("seven");
    });
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "seven");
  }
}

TEST(ParallelFor, TheTickRunsOnTheCallersThreadAndMayStopTheJob) {
  const auto me = std::this_thread::get_id();
  bool other_thread = false;
  std::atomic<size_t> ran{0};
  EXPECT_THROW(parallel_for(
                   100000, 2,
                   [&](size_t) {
                     ran.fetch_add(1);
                     std::this_thread::sleep_for(std::chrono::microseconds(100));
                   },
                   [&](size_t) {
                     other_thread = other_thread || std::this_thread::get_id() != me;
                     throw std::runtime_error("stop");  // a progress hook's Ctrl-C
                   }),
               std::runtime_error);
  EXPECT_FALSE(other_thread);
  EXPECT_LT(ran.load(), 100000u);
  size_t ticks = 0, seen = 99;
  parallel_for(
      0, 4, [](size_t) { FAIL(); }, [&](size_t done) { ++ticks, seen = done; });
  EXPECT_EQ(ticks, 1u);
  EXPECT_EQ(seen, 0u);
}

TEST(ParallelFor, PoolThreads) {
  EXPECT_EQ(pool_threads(3, 100), 3);
  EXPECT_EQ(pool_threads(8, 2), 2);  // never more than the items
  EXPECT_EQ(pool_threads(8, 0), 1);
  const int cores = static_cast<int>(std::thread::hardware_concurrency());
  EXPECT_EQ(pool_threads(0, 1000), std::clamp(cores, 1, 16));
}

}  // namespace
}  // namespace airalign
