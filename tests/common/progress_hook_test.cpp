// The progress hook (common/progress.h): every advance and finish of a bar made under it reach it, quiet silences the
// bar, a hook that throws stops the job it observes (the Python module's Ctrl-C), and each thread has its own.
#include <gtest/gtest.h>

#include <atomic>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "airalign/common/progress.h"

namespace airalign {
namespace {

struct Seen {
  std::string label, unit;
  int64_t done, total;
  bool final;
};

TEST(ProgressHook, SeesEveryAdvanceAndTheFinish) {
  std::vector<Seen> seen;
  auto old = set_progress_hook(
      [&](const ProgressEvent& e) {
        seen.push_back({e.label, e.unit, e.done, e.total, e.final});
      },
      true);
  {
    Progress p("job", 10, "pairs", 2);
    p.advance(3);
    p.advance();
    p.finish();
    p.finish();  // once only
  }
  set_progress_hook(std::move(old), false);
  ASSERT_EQ(seen.size(), 3u);
  EXPECT_EQ(seen[0].label, "job");
  EXPECT_EQ(seen[0].unit, "pairs");
  EXPECT_EQ(seen[0].done, 5);  // resumed work counts as done
  EXPECT_EQ(seen[1].done, 6);
  EXPECT_EQ(seen[2].total, 10);
  EXPECT_FALSE(seen[1].final);
  EXPECT_TRUE(seen[2].final);
  // Removed again: nothing more arrives.
  Progress q("other", 1, "x");
  q.advance();
  EXPECT_EQ(seen.size(), 3u);
}

TEST(ProgressHook, AThrowingHookStopsTheWork) {
  auto old = set_progress_hook(
      [](const ProgressEvent& e) {
        if (e.done >= 3) throw std::runtime_error("stop at " + std::to_string(e.done));
      },
      true);
  int steps = 0;
  try {
    Progress p("loop", 100, "steps");
    for (int i = 0; i < 100; ++i) {
      ++steps;
      p.advance();
    }
    ADD_FAILURE() << "the loop ran to its end";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "stop at 3");
  }
  set_progress_hook(std::move(old), false);
  EXPECT_EQ(steps, 3);
}

// Two jobs started from two threads, each with its hook (two Python threads calling extract and train): each bar
// reports to its own thread's hook, also when advanced on a worker, and one thread removing its hook while the other
// job runs leaves that job's reporting alone. The hook was one global: the second install replaced the first job's
// (a data race on the std::function), the first job's end removed the second's, and the second's end put back a
// hook whose owner was gone.
TEST(ProgressHook, EachThreadHasItsOwnHook) {
  std::atomic<int> a_seen{0}, b_seen{0}, wrong{0};
  std::atomic<bool> b_running{false}, a_removed{false};
  std::thread b([&] {
    auto old = set_progress_hook([&](const ProgressEvent& e) { (e.label == "b" ? b_seen : wrong)++; }, true);
    Progress p("b", 2000, "steps");
    p.advance();
    b_running = true;
    while (!a_removed) p.advance();            // runs across the other thread's install and removal
    std::thread worker([&] { p.advance(); });  // a worker advancing this thread's bar reaches this thread's hook
    worker.join();
    p.finish();
    set_progress_hook(std::move(old), false);
  });
  while (!b_running) std::this_thread::yield();
  {
    auto old = set_progress_hook([&](const ProgressEvent& e) { (e.label == "a" ? a_seen : wrong)++; }, true);
    Progress p("a", 100, "steps");
    for (int i = 0; i < 100; ++i) p.advance();
    p.finish();
    set_progress_hook(std::move(old), false);
  }
  const int b_before = b_seen;
  a_removed = true;
  b.join();
  EXPECT_EQ(wrong, 0);
  EXPECT_EQ(a_seen, 101);
  EXPECT_GE(b_seen, b_before + 2) << "b's job lost its hook when a's ended";
  // This thread's bars made now have no hook.
  Progress q("after", 1, "x");
  q.advance();
  EXPECT_EQ(a_seen, 101);
}

}  // namespace
}  // namespace airalign
