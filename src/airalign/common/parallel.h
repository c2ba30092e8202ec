// airalign's one worker pool, for the jobs that fan out over independent items (scanning scenes, checking images,
// rendering synthetic frames, decoding a scene's images): libtorch's own threads do the tensor work.
#pragma once

#include <cstddef>
#include <functional>

namespace airalign {

// The thread count of such a job: `requested` when above 0, else this machine's cores (at most 16); never more
// than `items`, and at least 1.
int pool_threads(int requested, size_t items);

// Runs work(i) for every i in [0, n) on `threads` threads; each takes the next index not yet taken, so the
// order in which items finish is not fixed (work(i) writes to slot i of its own output). Returns when all are
// done. The first exception thrown by work stops the handing out of further items; the threads finish what they
// hold and it is rethrown here.
// With `tick`, the calling thread only watches: it calls tick(items done) at least every 200 ms and once at the
// end (a progress bar; it runs on the caller's thread, so a progress hook that checks for Ctrl-C works there). A
// tick that throws stops the job the same way. Without it the calling thread is one of the workers.
void parallel_for(size_t n, int threads, const std::function<void(size_t)>& work,
                  const std::function<void(size_t done)>& tick = {});

}  // namespace airalign
