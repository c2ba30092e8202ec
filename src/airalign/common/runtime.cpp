#include "airalign/common/runtime.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <dlfcn.h>
#include <sched.h>
#include <torch/cuda.h>
#include <torch/version.h>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <mutex>
#include <sstream>
#include <thread>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/parallel.h"

namespace airalign {

namespace {
int env_int(const char* name) {
  const char* v = std::getenv(name);
  if (!v || !*v) return 0;
  char* end = nullptr;
  errno = 0;
  long n = std::strtol(v, &end, 10);
  if (errno == 0 && end && *end == '\0' && n > 0 && n <= kMaxThreads) return static_cast<int>(n);
  // Said, not dropped without a word: a user who set it believes it is in force (called once per process).
  spdlog::warn("{}=\"{}\" is not a thread count from 1 to {}: ignored, the threads follow the free cores", name, v,
               kMaxThreads);
  return 0;
}
}  // namespace

namespace {
int usable_cores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  int n = 0;
  if (sched_getaffinity(0, sizeof(set), &set) == 0) n = CPU_COUNT(&set);
  if (n <= 0) n = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
  return n > 0 ? n : 1;
}

struct ThreadPolicy {
  bool automatic = false;
  bool evaluated = false;
  int cores = 1;
  CpuSample last;
};
ThreadPolicy& thread_policy() {
  static ThreadPolicy p;
  return p;
}
}  // namespace

CpuSample sample_cpu() {
  CpuSample s;
  s.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  cpu_set_t set;
  CPU_ZERO(&set);
  const bool have_set = sched_getaffinity(0, sizeof(set), &set) == 0;
  std::ifstream stat("/proc/stat");
  for (std::string line; std::getline(stat, line);) {
    if (line.compare(0, 3, "cpu") != 0) break;
    if (line.size() < 4 || !std::isdigit(static_cast<unsigned char>(line[3]))) continue;  // the all-CPU line
    std::istringstream in(line.substr(3));
    int cpu = -1;
    int64_t user = 0, nice = 0, system = 0, idle = 0, iowait = 0, irq = 0, softirq = 0, steal = 0;
    in >> cpu >> user >> nice >> system >> idle >> iowait >> irq >> softirq >> steal;
    if (cpu < 0 || (have_set && (cpu >= CPU_SETSIZE || !CPU_ISSET(cpu, &set)))) continue;
    // Time the scheduler gave to processes. Not steal (the hypervisor's, which takes from every thread of ours
    // alike and which fewer threads would not return), not interrupts (ours as well as the others').
    (void)irq, (void)softirq, (void)steal;
    s.busy_ticks += user + nice + system;
  }
  std::ifstream self("/proc/self/stat");
  std::string text((std::istreambuf_iterator<char>(self)), std::istreambuf_iterator<char>());
  const auto close = text.rfind(')');  // the command name may hold spaces; fields 3.. follow its ')'
  if (close != std::string::npos) {
    std::istringstream in(text.substr(close + 2));
    std::string field;
    int64_t utime = 0, stime = 0;
    for (int i = 3; i <= 15 && in >> field; ++i) {
      if (i == 14) utime = std::strtoll(field.c_str(), nullptr, 10);
      if (i == 15) stime = std::strtoll(field.c_str(), nullptr, 10);
    }
    s.self_ticks = utime + stime;
  }
  return s;
}

int threads_beside_others(int cores, const CpuSample& before, const CpuSample& after, double ticks_per_second) {
  const double wall = after.wall_seconds - before.wall_seconds;
  if (cores <= 1 || wall <= 0 || ticks_per_second <= 0) return std::max(cores, 1);
  const double others =
      static_cast<double>((after.busy_ticks - before.busy_ticks) - (after.self_ticks - before.self_ticks)) /
      (wall * ticks_per_second);
  // A core counts as taken from 0.75 of it on: a neighbour that comes and goes, or accounting noise of a tick or
  // two, costs no thread (a thread too few costs up to 1/cores of the speed; one too many beside a busy core, several
  // times that).
  const auto n = static_cast<long>(std::ceil(static_cast<double>(cores) - std::max(0.0, others) - 0.25));
  return static_cast<int>(std::clamp<long>(n, 1, cores));
}

int configure_threads() {
  auto& p = thread_policy();
  p.cores = usable_cores();
  int n = env_int("AIRALIGN_THREADS");
  if (n == 0) n = env_int("OMP_NUM_THREADS");
  const char* adapt = std::getenv("AIRALIGN_ADAPT_THREADS");
  p.automatic = n == 0 && !(adapt && std::string(adapt) == "0");
  if (n == 0) n = p.cores;
  p.last = sample_cpu();
  at::set_num_threads(n);
  return at::get_num_threads();
}

void fix_threads() {
  thread_policy().automatic = false;
}

namespace {
// GNU OpenMP's entry point for a parallel region (what `#pragma omp parallel` compiles to; LLVM's and Intel's
// runtimes provide it too): every thread of a team of num_threads (0: the default) calls fn(data).
using GompParallel = void (*)(void (*fn)(void*), void* data, unsigned num_threads, unsigned flags);
struct OpenMpRuntime {
  GompParallel parallel = nullptr;
  int (*in_parallel)() = nullptr;
  std::string library;
};
// The OpenMP runtime libtorch runs its threads on, if it does: looked up from libtorch's own library, whose
// dependencies are searched (the PyTorch wheel carries a renamed copy of libgomp; Debian's libtorch links the
// system's), so that a second runtime loaded by something else is never picked.
const OpenMpRuntime& libtorch_openmp() {
  static const OpenMpRuntime rt = [] {
    OpenMpRuntime r;
    if (at::get_parallel_info().find("parallel backend: OpenMP") == std::string::npos) return r;
    Dl_info self{};
    if (dladdr(reinterpret_cast<void*>(&at::get_num_threads), &self) == 0 || self.dli_fname == nullptr) return r;
    void* torch = dlopen(self.dli_fname, RTLD_LAZY | RTLD_NOLOAD);  // already loaded: only a handle to search from
    if (torch == nullptr) return r;
    auto parallel = reinterpret_cast<GompParallel>(dlsym(torch, "GOMP_parallel"));
    auto in_parallel = reinterpret_cast<int (*)()>(dlsym(torch, "omp_in_parallel"));
    Dl_info lib{};
    if (parallel == nullptr || in_parallel == nullptr || dladdr(reinterpret_cast<void*>(parallel), &lib) == 0) return r;
    r.parallel = parallel;
    r.in_parallel = in_parallel;
    r.library = lib.dli_fname != nullptr ? lib.dli_fname : "?";
    return r;
  }();
  return rt;
}
struct IntraopJob {
  const std::function<void(size_t)>* work = nullptr;
  size_t n = 0;
  std::atomic<size_t> next{0};
  std::atomic<bool> stop{false};
  std::mutex mutex;
  std::exception_ptr error;
};
void run_intraop_job(void* data) {
  auto& job = *static_cast<IntraopJob*>(data);
  while (!job.stop.load(std::memory_order_relaxed)) {
    const size_t i = job.next.fetch_add(1, std::memory_order_relaxed);
    if (i >= job.n) break;
    try {
      (*job.work)(i);
    } catch (...) {  // nothing may leave an OpenMP region: kept for the caller
      std::lock_guard<std::mutex> lock(job.mutex);
      if (!job.error) job.error = std::current_exception();
      job.stop = true;
    }
  }
}
}  // namespace

void intraop_parallel_for(size_t n, const std::function<void(size_t)>& work) {
  if (n == 0) return;
  const auto threads = static_cast<size_t>(std::clamp<int64_t>(at::get_num_threads(), 1, static_cast<int64_t>(n)));
  const auto& omp = libtorch_openmp();
  if (omp.parallel == nullptr) return parallel_for(n, static_cast<int>(threads), work);
  IntraopJob job;
  job.work = &work;
  job.n = n;
  if (threads == 1 || omp.in_parallel() != 0)
    run_intraop_job(&job);
  else
    omp.parallel(run_intraop_job, &job, static_cast<unsigned>(threads), 0);
  if (job.error) std::rethrow_exception(job.error);
}

std::string intraop_backend() {
  const auto& omp = libtorch_openmp();
  return omp.parallel != nullptr ? "libtorch's OpenMP team (" + omp.library + ")" : "airalign's pool";
}

int adapt_threads() {
  auto& p = thread_policy();
  if (!p.automatic) return at::get_num_threads();
  // The clock first: the loops call this per batch, and /proc is read only when a decision is due.
  const double since =
      std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count() - p.last.wall_seconds;
  if (since < 2.0 && p.evaluated) return at::get_num_threads();
  // The first evaluation comes as soon as a long loop starts, after at least 0.1 s of measurement (since the
  // process configured its threads; with 100 clock ticks a second, 10 ticks per core: a busy core shows as one).
  if (since < 0.1) std::this_thread::sleep_for(std::chrono::duration<double>(0.1 - since));
  const CpuSample now = sample_cpu();
  const int n = threads_beside_others(p.cores, p.last, now, static_cast<double>(sysconf(_SC_CLK_TCK)));
  p.last = now;
  p.evaluated = true;
  if (n != at::get_num_threads()) {
    spdlog::info("threads: {} of {} cores (other processes kept about {} busy)", n, p.cores, p.cores - n);
    at::set_num_threads(n);
  }
  return at::get_num_threads();
}

c10::Device parse_device(const std::string& name) {
  c10::Device d(c10::kCPU);
  try {
    d = c10::Device(name);
  } catch (const std::exception&) {
    usage_fail("unknown device '{}': use cpu or cuda (cuda:N)", name);
  }
  if (d.is_cuda()) {
    // A valid flag the machine cannot serve: exit 1 (like a missing file), checked before any output is made.
    if (!torch::cuda::is_available()) {
      if (!torch_build_info().cuda)
        fail(
            "--device {}: this airalign is built against libtorch {} without CUDA; build it with "
            "scripts/build-cuda.sh (PyTorch's CUDA libtorch) or use --device cpu",
            name, TORCH_VERSION);
      fail(
          "--device {}: no CUDA GPU is visible to libtorch {} (built with CUDA; the driver reports 0 devices); "
          "use --device cpu, or run where a GPU and its driver are present",
          name, TORCH_VERSION);
    }
    const auto n = static_cast<int>(torch::cuda::device_count());
    if (d.has_index() && d.index() >= n)
      fail("--device {}: only {} CUDA device(s) visible (cuda:0..cuda:{})", name, n, n - 1);
    // f32 means f32: libtorch lets cuDNN convolutions (the patch embedding) run in TF32 by default, 10 mantissa
    // bits; matmuls already default to full precision.
    at::globalContext().setAllowTF32CuDNN(false);
    at::globalContext().setFloat32MatmulPrecision("highest");
  } else if (!d.is_cpu()) {
    usage_fail("unsupported device '{}': use cpu or cuda", name);
  }
  return d;
}

c10::Device parse_device(const Device& device) {
  return parse_device(device.str());
}

c10::ScalarType parse_dtype(const std::string& name) {
  if (name == "f32" || name == "float32" || name == "fp32") return c10::kFloat;
  if (name == "f64" || name == "float64" || name == "fp64") return c10::kDouble;
  if (name == "bf16" || name == "bfloat16") return c10::kBFloat16;
  if (name == "f16" || name == "float16" || name == "fp16" || name == "half") return c10::kHalf;
  usage_fail("unknown dtype '{}': use f32, f64, bf16 or f16", name);
}

std::string dtype_name(c10::ScalarType t) {
  switch (t) {
    case c10::kFloat:
      return "f32";
    case c10::kDouble:
      return "f64";
    case c10::kBFloat16:
      return "bf16";
    case c10::kHalf:
      return "f16";
    case c10::kLong:
      return "i64";
    case c10::kInt:
      return "i32";
    case c10::kShort:
      return "i16";
    case c10::kChar:
      return "i8";
    case c10::kByte:
      return "u8";
    case c10::kBool:
      return "bool";
    default:
      return c10::toString(t);
  }
}

void check_dtype_supported(c10::ScalarType dtype, c10::Device device) {
  if (!device.is_cpu()) return;
  try {
    at::NoGradGuard ng;
    auto a = at::ones({2, 2}, at::TensorOptions().dtype(dtype).device(device));
    (void)at::mm(a, a);
  } catch (const std::exception&) {
    usage_fail(
        "dtype {} cannot run matrix products on the CPU with this libtorch ({}); use bf16 for reduced "
        "precision on CPU, or --device cuda",
        dtype_name(dtype), TORCH_VERSION);
  }
}

namespace {
// The number after `key` in a /proc file of "Key: value kB" lines, times 1024; 0 when absent.
int64_t proc_kib_field(const char* file, const char* key) {
  std::ifstream in(file);
  std::string k;
  while (in >> k) {
    if (k == key) {
      long long kb = 0;
      in >> kb;
      return static_cast<int64_t>(kb) * 1024;
    }
    std::string rest;
    std::getline(in, rest);
  }
  return 0;
}
}  // namespace

int64_t available_memory_bytes() {
  return proc_kib_field("/proc/meminfo", "MemAvailable:");
}

long long peak_rss_bytes() {
  return proc_kib_field("/proc/self/status", "VmHWM:");
}

long long rss_bytes() {
  return proc_kib_field("/proc/self/status", "VmRSS:");
}

}  // namespace airalign
