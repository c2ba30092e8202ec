// Start-up and parsing cost of the commands that only read files (`inspect`, `eval`), in the front binary
// (build/airalign, no libtorch) against the same command in build/airalign-torch. Inputs are made here: the small
// π³ preset's random weights (`make-weights`) and result.txt files of --rows rows. Reports calls/s, median wall and
// CPU seconds per call. These commands do no arithmetic worth counting, so no GEMM fraction applies: the figure of
// merit is time to answer. Not a test: no assertions on timings.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "airalign/common/fs.h"
#include "airalign/pi3/config.h"

namespace fs = std::filesystem;

namespace {

double children_cpu() {
  rusage u{};
  ::getrusage(RUSAGE_CHILDREN, &u);
  auto s = [](const timeval& t) { return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec); };
  return s(u.ru_utime) + s(u.ru_stime);
}

struct Timing {
  double wall_median = 0, cpu_mean = 0;
};

Timing time_command(const std::string& cmd, int reps) {
  std::vector<double> wall;
  double cpu = 0;
  for (int i = 0; i <= reps; ++i) {  // the first run warms the page cache and is not counted
    const double c0 = children_cpu();
    const auto t0 = std::chrono::steady_clock::now();
    const int rc = std::system((cmd + " >/dev/null 2>&1").c_str());
    const double w = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!WIFEXITED(rc) || WEXITSTATUS(rc) != 0) {
      std::fprintf(stderr, "bench_cli: command failed: %s\n", cmd.c_str());
      std::exit(1);
    }
    if (i == 0) continue;
    wall.push_back(w);
    cpu += children_cpu() - c0;
  }
  std::sort(wall.begin(), wall.end());
  return {wall[wall.size() / 2], cpu / reps};
}

std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_cli: start-up cost of inspect and eval, front binary vs torch binary"};
  std::string bin_dir = fs::canonical("/proc/self/exe").parent_path().parent_path().string();
  int reps = 10;
  int64_t rows = 20000;
  app.add_option("--bin-dir", bin_dir, "folder holding airalign and airalign-torch")->capture_default_str();
  app.add_option("--reps", reps, "timed runs per command")->capture_default_str();
  app.add_option("--rows", rows, "rows of the result.txt files eval compares")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  reps = std::max(reps, 1);

  const auto tmp = fs::temp_directory_path() / ("bench_cli." + std::to_string(::getpid()));
  fs::create_directories(tmp);
  const std::string front = (fs::path(bin_dir) / "airalign").string();
  const std::string torch = (fs::path(bin_dir) / "airalign-torch").string();
  const std::string cfg = (tmp / "small.json").string(), weights = (tmp / "small.safetensors").string();
  airalign::write_file_atomic(cfg, airalign::pi3::Pi3Config::small().to_json().dump());
  if (std::system((quote(torch) + " -q make-weights --config " + quote(cfg) + " --out " + quote(weights)).c_str()) !=
      0) {
    std::fprintf(stderr, "bench_cli: make-weights failed\n");
    return 1;
  }
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> h(-180, 180), r(-132, 132);
  std::string pred, truth;
  for (int64_t i = 0; i < rows; ++i) {
    pred += std::to_string(h(rng)) + " " + std::to_string(r(rng)) + "\n";
    truth += std::to_string(h(rng)) + " " + std::to_string(r(rng)) + "\n";
  }
  airalign::write_file_atomic((tmp / "pred.txt").string(), pred);
  airalign::write_file_atomic((tmp / "truth.txt").string(), truth);

  std::printf("bench_cli: %d timed runs per command (after one warm-up); inspect: %s (%ju bytes); eval: %jd rows\n",
              reps, weights.c_str(), static_cast<uintmax_t>(fs::file_size(weights)), static_cast<intmax_t>(rows));
  std::printf("%-8s %-15s %10s %12s %12s\n", "command", "binary", "calls/s", "wall s", "cpu s");
  const std::string inspect_args = " inspect --json " + quote(weights);
  const std::string eval_args =
      " eval --json --pred " + quote((tmp / "pred.txt").string()) + " --truth " + quote((tmp / "truth.txt").string());
  for (const auto& [name, args] : {std::pair{"inspect", inspect_args}, std::pair{"eval", eval_args}}) {
    for (const auto& [label, bin] : {std::pair{"airalign", front}, std::pair{"airalign-torch", torch}}) {
      auto t = time_command(quote(bin) + args, reps);
      std::printf("%-8s %-15s %10.1f %12.4f %12.4f\n", name, label, 1.0 / t.wall_median, t.wall_median, t.cpu_mean);
    }
  }
  std::error_code ec;
  fs::remove_all(tmp, ec);
  return 0;
}
