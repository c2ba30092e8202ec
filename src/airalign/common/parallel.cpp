#include "airalign/common/parallel.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace airalign {

int pool_threads(int requested, size_t items) {
  int t = requested > 0 ? requested : std::clamp(static_cast<int>(std::thread::hardware_concurrency()), 1, 16);
  return static_cast<int>(std::min<size_t>(static_cast<size_t>(t), std::max<size_t>(items, 1)));
}

void parallel_for(size_t n, int threads, const std::function<void(size_t)>& work,
                  const std::function<void(size_t done)>& tick) {
  if (n == 0) {
    if (tick) tick(0);
    return;
  }
  std::atomic<size_t> next{0}, done{0};
  std::mutex mu;
  std::condition_variable cv;
  std::exception_ptr error;
  auto fail = [&](std::exception_ptr e) {
    std::lock_guard<std::mutex> lk(mu);
    if (!error) error = e;
    next.store(n);  // nothing more is handed out
  };
  auto worker = [&] {
    for (size_t i; (i = next.fetch_add(1)) < n;) {
      try {
        work(i);
      } catch (...) {
        fail(std::current_exception());
        return;
      }
      done.fetch_add(1);
      if (tick) {
        std::lock_guard<std::mutex> lk(mu);
        cv.notify_one();
      }
    }
  };
  threads = std::max(1, threads);
  std::vector<std::thread> pool;
  for (int t = tick ? 0 : 1; t < threads; ++t) pool.emplace_back(worker);
  if (!tick) {
    worker();
  } else {
    try {
      size_t shown = 0;
      std::unique_lock<std::mutex> lk(mu);
      for (;;) {
        cv.wait_for(lk, std::chrono::milliseconds(200), [&] { return done.load() != shown || error; });
        if (error) break;
        shown = done.load();
        lk.unlock();
        tick(shown);
        lk.lock();
        if (shown >= n) break;
      }
    } catch (...) {
      fail(std::current_exception());
    }
  }
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace airalign
