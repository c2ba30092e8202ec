// Shared test helpers: fixture paths, tensor comparison with tests/data/pi3_tiny/README.md's scaled tolerance, running
// the CLI, temp folders, reading, writing and listing files.
#pragma once

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>
#include <gtest/gtest.h>
#include <torch/version.h>

#include <cstddef>
#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "test_paths.h"

namespace airalign::test {

inline constexpr double kPi = 3.14159265358979323846;

// The pi3 fixture tolerances (scaled diff against the float64 reference; tests/pi3/pi3_fixture_test.cpp says why
// float64 differs by stack): float64 runs, float64 runs given the reference's resized pos-embed, float32 runs.
inline constexpr double kFixtureF64Tol = TORCH_VERSION_MAJOR >= 2 ? 1e-7 : 1e-10;
inline constexpr double kFixtureF64GivenTheIsland = 1e-10;
inline constexpr double kFixtureF32Tol = 2e-5;

std::string data_path(const std::string& rel);  // tests/data/<rel>

// The device the device-taking tests run on: $AIRALIGN_TEST_DEVICE (cpu, cuda, cuda:N), default cpu. A device this
// machine cannot serve fails the test run (never a silent fall-back to the CPU).
c10::Device device();
// The device as the CLI spells it ("cpu", "cuda:0"), for tests that run commands with --device.
std::string device_flag();

// max |a - b| / max(1, max |ref|): tests/data/pi3_tiny/README.md's comparison.
double scaled_diff(const at::Tensor& a, const at::Tensor& ref);

// A fresh folder under the system temp dir, removed at destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::filesystem::path& path() const { return path_; }
  std::string str(const std::string& rel = "") const { return (path_ / rel).string(); }

 private:
  std::filesystem::path path_;
};

// The whole content of `path`; "" when it cannot be read (an output that was never written reads as empty).
std::string slurp(const std::filesystem::path& path);

// Writes `bytes` to `path` (not atomically: tests write their inputs), creating its folders; throws
// std::runtime_error when it cannot.
void write_file(const std::filesystem::path& path, const std::string& bytes);

// Every regular file under `dir`, recursively: relative path -> content; empty when `dir` does not exist.
std::map<std::string, std::string> snapshot_files(const std::filesystem::path& dir);

// The names of the entries of `dir` (files and folders), sorted.
std::vector<std::string> list_names(const std::filesystem::path& dir);

// How many regular files `dir` holds directly (a test that no temp file is left beside an output).
size_t count_files(const std::filesystem::path& dir);

struct RunResult {
  int exit_code;
  std::string out;  // stdout
  std::string err;  // stderr
};
// Runs `airalign <args>` (args already shell-quoted as needed); `env`: assignments put before it ("A=1 B=2").
RunResult run_cli(const std::string& args, const std::string& env = "");

std::string shell_quote(const std::string& s);

// The message of the airalign::Error `f` throws, or "(no error)".
std::string error_of(const std::function<void()>& f);

// `f` must throw airalign::Error whose message starts with `starts_with` (unless empty) and contains each of
// `parts`; otherwise the test fails with the message it got.
void expect_error(const std::function<void()>& f, const std::string& starts_with,
                  const std::vector<std::string>& parts = {});

}  // namespace airalign::test
