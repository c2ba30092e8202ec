// Process-wide runtime set-up and the device/dtype vocabulary shared by every command.
#pragma once

#include "airalign/types.h"

#include <c10/core/Device.h>
#include <c10/core/ScalarType.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>

namespace airalign {

// The largest thread count airalign takes from AIRALIGN_THREADS / OMP_NUM_THREADS or from a run's record.
inline constexpr int kMaxThreads = 4095;

// libtorch starts with one thread on these machines (its cpuinfo misreads the CPU). Without AIRALIGN_THREADS or
// OMP_NUM_THREADS the thread count is automatic: every core the process may run on to start with, then
// adapt_threads() fits it to the cores other processes leave free (docs/cpu.md §2). Returns the thread count in use.
int configure_threads();

// With an automatic thread count (and AIRALIGN_ADAPT_THREADS not 0): the usable cores minus the cores that other
// processes kept busy since the last evaluation (user + system time of /proc/stat, this process's own CPU time taken
// out; a core counts as taken from 0.75 of it on), at least 1. Evaluated at most every 2 s and after at least 0.1 s of
// measurement; the long loops call it (per scene in extraction, per epoch in training, per image batch in align). A
// change is logged. Main thread only. Returns the thread count in use.
int adapt_threads();

// Keeps the thread count in use from now on (adapt_threads() no longer changes it): for benchmarks, which run alone
// and set their figures against a reference measured on this many threads.
void fix_threads();

// One reading of the CPU time spent on the cores this process may use, for adapt_threads().
struct CpuSample {
  double wall_seconds = 0;  // steady clock
  int64_t busy_ticks = 0;   // user+nice+system of those cores (/proc/stat), in clock ticks
  int64_t self_ticks = 0;   // this process's utime+stime (/proc/self/stat)
};
CpuSample sample_cpu();
// The thread count adapt_threads() picks from two readings: `cores` minus the cores others kept busy in between.
int threads_beside_others(int cores, const CpuSample& before, const CpuSample& after, double ticks_per_second);

// Runs work(i) for every i in [0, n) on libtorch's intra-op threads (at::get_num_threads() of them, at most n, the
// calling thread one of them); each takes the next index not yet taken. Where libtorch runs its threads with OpenMP
// these are its OpenMP team (the runtime libtorch is linked to, found at run time), so that no thread of airalign's
// competes for the cores with OpenMP's idle workers, which spin for a while after each of libtorch's parallel
// regions (without end under OMP_WAIT_POLICY=active; with the default policy a kernel on threads of its own ran
// about 12 % slower: docs/cpu.md §3). Elsewhere airalign's pool (common/parallel.h) on as many threads. Called from
// inside an OpenMP region it runs on the calling thread alone. The first exception thrown by work stops the handing out
// of further indices and is rethrown here.
void intraop_parallel_for(size_t n, const std::function<void(size_t)>& work);
// Where intraop_parallel_for runs: "libtorch's OpenMP team (LIBRARY)" or "airalign's pool".
std::string intraop_backend();

// Parses "cpu", "cuda", "cuda:1"; fails clearly (exit 1) when this libtorch has no CUDA or no such GPU. For CUDA it
// also turns TF32 off, so that f32 computes in f32.
c10::Device parse_device(const std::string& name);
c10::Device parse_device(const Device& device);  // the same checks, for a device parsed already

// Parses f32 | f64 | bf16 | f16 (also float32, float64, bfloat16, float16).
c10::ScalarType parse_dtype(const std::string& name);
std::string dtype_name(c10::ScalarType t);  // f32, f64, bf16, f16, i64, ...

// Fails with a clear message when `dtype` cannot run matrix products on `device` (fp16 GEMM on CPU in 1.13).
void check_dtype_supported(c10::ScalarType dtype, c10::Device device);

// Peak resident set size of this process in bytes (from /proc/self/status VmHWM).
long long peak_rss_bytes();
// Resident set size of this process now, in bytes (VmRSS).
long long rss_bytes();
// MemAvailable of /proc/meminfo in bytes (0 when it cannot be read).
int64_t available_memory_bytes();

}  // namespace airalign
