// The process-wide progress hook (common/progress.h): every advance and finish reach it, quiet silences the bar, and
// a hook that throws stops the job it observes (the Python module's Ctrl-C).
#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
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
      [&](const ProgressEvent& e) { seen.push_back({e.label, e.unit, e.done, e.total, e.final}); }, true);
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

}  // namespace
}  // namespace airalign
