#include "test_util.h"

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"

#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>

namespace airalign::test {

std::string data_path(const std::string& rel) {
  return std::string(AIRALIGN_TEST_DATA) + "/" + rel;
}

c10::Device device() {
  static const c10::Device d = [] {
    const char* e = std::getenv("AIRALIGN_TEST_DEVICE");
    return parse_device(e && *e ? e : "cpu");  // fails clearly when the device is not there
  }();
  return d;
}

std::string device_flag() {
  return device().str();
}

double scaled_diff(const at::Tensor& a, const at::Tensor& ref) {
  auto r = ref.to(torch::kCPU, torch::kDouble);
  auto x = a.to(torch::kCPU, torch::kDouble);
  if (x.sizes() != r.sizes()) return INFINITY;
  if (r.numel() == 0) return 0.0;
  double denom = std::max(1.0, r.abs().max().item<double>());
  return (x - r).abs().max().item<double>() / denom;
}

TempDir::TempDir() {
  std::random_device rd;
  path_ = std::filesystem::temp_directory_path() /
          ("airalign-test-" + std::to_string(::getpid()) + "-" + std::to_string(rd()));
  std::filesystem::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  if (!std::getenv("AIRALIGN_KEEP_TEST_FILES")) std::filesystem::remove_all(path_, ec);
}

std::string slurp(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void write_file(const std::filesystem::path& path, const std::string& bytes) {
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error("cannot write " + path.string());
}

std::map<std::string, std::string> snapshot_files(const std::filesystem::path& dir) {
  std::map<std::string, std::string> m;
  std::error_code ec;
  if (!std::filesystem::exists(dir, ec)) return m;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir))
    if (e.is_regular_file()) m[std::filesystem::relative(e.path(), dir).string()] = read_file(e.path());
  return m;
}

std::vector<std::string> list_names(const std::filesystem::path& dir) {
  std::vector<std::string> v;
  for (const auto& e : std::filesystem::directory_iterator(dir)) v.push_back(e.path().filename().string());
  std::sort(v.begin(), v.end());
  return v;
}

size_t count_files(const std::filesystem::path& dir) {
  size_t n = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) n += e.is_regular_file();
  return n;
}

std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'')
      out += "'\\''";
    else
      out += c;
  }
  return out + "'";
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

void expect_error(const std::function<void()>& f, const std::string& starts_with,
                  const std::vector<std::string>& parts) {
  try {
    f();
    ADD_FAILURE() << "no error (expected one starting with \"" << starts_with << "\")";
  } catch (const Error& e) {
    const std::string msg = e.what();
    if (!starts_with.empty()) {
      EXPECT_EQ(msg.rfind(starts_with, 0), 0u) << msg;
    }
    for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "no \"" << p << "\" in: " << msg;
  }
}

RunResult run_cli(const std::string& args, const std::string& env) {
  TempDir tmp;
  std::string out_path = tmp.str("stdout"), err_path = tmp.str("stderr");
  std::string cmd =
      (env.empty() ? "" : env + " ") + std::string(AIRALIGN_CLI) + " " + args + " >" + out_path + " 2>" + err_path;
  int rc = std::system(cmd.c_str());
  RunResult r;
  r.exit_code = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  r.out = slurp(out_path);
  r.err = slurp(err_path);
  return r;
}

}  // namespace airalign::test
