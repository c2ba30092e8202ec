// The one worker pool (common/parallel.h): every item once, the first error stops the job and reaches the caller,
// the tick runs on the caller's thread and sees the end, and the default thread count's rules. And
// intraop_parallel_for (common/runtime.h): the same guarantees on libtorch's own threads.
#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

#include "airalign/common/parallel.h"
#include "airalign/common/runtime.h"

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
      if (with_tick) {
        EXPECT_EQ(last_tick, hits.size());
      }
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

// On libtorch's threads: every index once, for fewer indices than threads too; as many distinct threads as
// libtorch's count at most, the caller among them; where libtorch uses OpenMP, the same threads on every call (its
// team, kept between regions, not threads made per call); the first error reaches the caller; nested, it runs on
// the calling thread.
TEST(IntraopParallelFor, RunsEveryIndexOnceOnLibtorchsThreads) {
  const int before = at::get_num_threads();
  at::set_num_threads(2);
  const bool openmp = at::get_parallel_info().find("parallel backend: OpenMP") != std::string::npos;
  EXPECT_EQ(intraop_backend().rfind("libtorch's OpenMP team (", 0) == 0, openmp) << intraop_backend();
  std::set<std::thread::id> first;
  for (int call = 0; call < 3; ++call) {
    for (size_t n : {size_t{0}, size_t{1}, size_t{2}, size_t{1000}}) {
      std::vector<std::atomic<int>> hits(n);
      std::mutex m;
      std::set<std::thread::id> ids;
      intraop_parallel_for(n, [&](size_t i) {
        hits[i]++;
        std::this_thread::sleep_for(std::chrono::microseconds(50));
        std::lock_guard<std::mutex> lock(m);
        ids.insert(std::this_thread::get_id());
      });
      for (size_t i = 0; i < n; ++i) ASSERT_EQ(hits[i].load(), 1) << "index " << i << " of " << n;
      EXPECT_LE(ids.size(), std::min<size_t>(n, 2));
      if (n == 1000) {
        EXPECT_EQ(ids.size(), 2u) << "two threads asked for";
        EXPECT_TRUE(ids.count(std::this_thread::get_id())) << "the caller is one of them";
        if (call == 0) first = ids;
        if (openmp) {
          EXPECT_EQ(ids, first) << "the OpenMP team's threads are kept between calls";
        }
      }
    }
  }
  std::atomic<size_t> ran{0};
  try {
    intraop_parallel_for(100000, [&](size_t i) {
      ran.fetch_add(1);
      if (i == 10) throw std::invalid_argument("item 10");
    });
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "item 10");
  }
  EXPECT_LT(ran.load(), 100000u) << "nothing more is handed out after the failure";
  // nested: every inner index still runs once
  std::vector<std::atomic<int>> inner(4 * 50);
  intraop_parallel_for(4, [&](size_t i) { intraop_parallel_for(50, [&](size_t j) { inner[i * 50 + j]++; }); });
  for (auto& h : inner) EXPECT_EQ(h.load(), 1);
  at::set_num_threads(before);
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
