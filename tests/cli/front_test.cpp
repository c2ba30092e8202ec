// The CLI is two binaries (src/airalign/cli/app.h): build/airalign links no libtorch and serves inspect and eval
// itself; every other command line goes unchanged to build/airalign-torch. These tests pin both halves down.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "airalign/common/fs.h"
#include "test_util.h"

namespace airalign {
namespace {

namespace fs = std::filesystem;
using test::shell_quote;

// Every shared library the dynamic loader maps for `binary`, direct or indirect (ldd's list).
std::string loaded_libraries(const std::string& binary) {
  test::TempDir tmp;
  const std::string out = tmp.str("ldd.txt");
  const int rc = std::system(("ldd " + shell_quote(binary) + " >" + shell_quote(out) + " 2>&1").c_str());
  EXPECT_EQ(rc, 0) << "ldd " << binary;
  return test::slurp(out);
}

std::string torch_binary() {
  return (fs::path(AIRALIGN_CLI).parent_path() / "airalign-torch").string();
}

TEST(FrontBinary, LinksNoLibtorch) {
  const auto front = loaded_libraries(AIRALIGN_CLI);
  EXPECT_NE(front.find("libstdc++"), std::string::npos) << front;  // the list is real
  for (const char* lib : {"libtorch", "libc10", "libopencv"})
    EXPECT_EQ(front.find(lib), std::string::npos) << AIRALIGN_CLI << " loads " << lib << ":\n" << front;
  // the same check on the torch half finds it: the test can fail
  EXPECT_NE(loaded_libraries(torch_binary()).find("libtorch"), std::string::npos);
}

// With the torch binary out of reach, inspect and eval still work: they run in the front binary.
TEST(FrontBinary, InspectAndEvalNeedNoTorchBinary) {
  const std::string gone = "AIRALIGN_TORCH_BINARY=/nonexistent/airalign-torch";
  auto r = test::run_cli("inspect --json " + shell_quote(test::data_path("pi3_tiny/weights.safetensors")), gone);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["valid"], true);
  // The tiny fixture is no published pi3 and carries no config: the report says so (and what would be needed).
  EXPECT_EQ(j["pi3"]["loadable"], false) << j["pi3"].dump();
  EXPECT_EQ(j["pi3"]["runnable_without_config"], false);
  EXPECT_EQ(j["pi3"]["full_pi3_layout"], false);
  r = test::run_cli("inspect --json --config " + shell_quote(test::data_path("pi3_tiny/config.json")) + " " +
                        shell_quote(test::data_path("pi3_tiny/weights.safetensors")),
                    gone);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["pi3"]["loadable"], true) << r.out;

  test::TempDir tmp;
  write_file_atomic(tmp.str("pred.txt"), "100 50\n-10 -20\n");
  write_file_atomic(tmp.str("truth.txt"), "90 40\n20 -25\n");
  r = test::run_cli(
      "eval --json --pred " + shell_quote(tmp.str("pred.txt")) + " --truth " + shell_quote(tmp.str("truth.txt")), gone);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["rows"], 2);

  // a bad file is refused by the front itself: its message, not a failed hand-over
  write_file_atomic(tmp.str("bad.safetensors"), "not a checkpoint");
  r = test::run_cli("-v inspect " + shell_quote(tmp.str("bad.safetensors")), gone);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("bad.safetensors"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("nonexistent"), std::string::npos) << r.err;
}

TEST(FrontBinary, OtherCommandsAreHandedOverUnchanged) {
  // A stand-in for the torch binary that echoes its argv and exits 7.
  test::TempDir tmp;
  const std::string fake = tmp.str("fake-torch");
  write_file_atomic(fake, "#!/bin/sh\nprintf '%s|' \"$@\"\nexit 7\n");
  ASSERT_EQ(::chmod(fake.c_str(), 0755), 0);
  auto r = test::run_cli("-q train --config 'a b.json' --set x=1", "AIRALIGN_TORCH_BINARY=" + shell_quote(fake));
  EXPECT_EQ(r.exit_code, 7) << r.err;
  // every argument arrives as given (a script sees its own path as $0, so argv[0] is not checked here)
  EXPECT_EQ(r.out, "-q|train|--config|a b.json|--set|x=1|") << r.err;
  // no command, --help and --version go to the torch binary too (it knows every command)
  for (const std::string args : {"", "--help", "--version"}) {
    r = test::run_cli(args, "AIRALIGN_TORCH_BINARY=" + shell_quote(fake));
    EXPECT_EQ(r.exit_code, 7) << args;
    EXPECT_EQ(r.out, args + "|") << args;  // printf uses its format once even without arguments
  }
}

TEST(FrontBinary, MissingTorchBinaryIsAClearError) {
  auto r = test::run_cli("synth --help", "AIRALIGN_TORCH_BINARY=/nonexistent/airalign-torch");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("/nonexistent/airalign-torch"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("AIRALIGN_TORCH_BINARY"), std::string::npos) << r.err;
  // and the real hand-over works: --version answers through the torch binary
  r = test::run_cli("--version");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out.rfind("airalign ", 0), 0u) << r.out;
}

// A front binary standing where airalign-torch should be (copied under that name, or named by
// AIRALIGN_TORCH_BINARY) is refused: it used to exec itself for ever at full CPU. `timeout` makes the old code fail
// here instead of hanging the suite.
TEST(FrontBinary, AFrontBinaryInTheTorchBinarysPlaceIsRefused) {
  test::TempDir tmp;
  fs::copy_file(AIRALIGN_CLI, tmp.path() / "airalign");
  fs::copy_file(AIRALIGN_CLI, tmp.path() / "airalign-torch");
  auto run = [&](const std::string& env, const std::string& front) {
    const std::string cmd = env + " timeout 20 " + shell_quote(front) + " synth --help >" +
                            shell_quote(tmp.str("out.txt")) + " 2>" + shell_quote(tmp.str("err.txt"));
    const int rc = std::system(cmd.c_str());
    EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 1) << cmd << ": " << rc;  // 124: timeout killed a loop
    return test::slurp(tmp.str("err.txt"));
  };
  auto err = run("", tmp.str("airalign"));
  EXPECT_NE(err.find(tmp.str("airalign-torch") + " is this front binary itself"), std::string::npos) << err;
  err = run("AIRALIGN_TORCH_BINARY=" + shell_quote(AIRALIGN_CLI), AIRALIGN_CLI);
  EXPECT_NE(err.find(std::string(AIRALIGN_CLI) + " is this front binary itself"), std::string::npos) << err;
}

// An argument that is not valid UTF-8 (here a folder with a Latin-1 byte) is refused as that argument, exit 2, by
// both binaries, before anything is read or written (the JSON library's "invalid UTF-8 byte" named nothing and
// train left a run folder behind). follow keeps such names (its JSON lines carry U+FFFD).
TEST(FrontBinary, ArgumentsThatAreNotUtf8AreRefusedByName) {
  test::TempDir tmp;
  const std::string bad = tmp.str("u\xffu");
  fs::create_directories(bad);
  for (const auto& [args, name] : std::vector<std::pair<std::string, std::string>>{
           {"features check " + shell_quote(bad), "store"},
           {"eval --pred " + shell_quote(bad + "/p.txt") + " --truth " + shell_quote(bad + "/t.txt"), "--pred"},
           {"train --features " + shell_quote(bad) + " --out " + shell_quote(bad + "/run"), "--features"},
           {"predict --features x --model " + shell_quote(bad) + " --out y", "--model"}}) {
    SCOPED_TRACE(args);
    const auto r = test::run_cli(args);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find("airalign: error: " + name + ": not valid UTF-8 (\""), std::string::npos) << r.err;
  }
  EXPECT_FALSE(fs::exists(bad + "/run"));
  const auto r = test::run_cli("follow --weights w --model m --target t " + shell_quote(bad));
  EXPECT_EQ(r.err.find("not valid UTF-8"), std::string::npos) << r.err;  // fails on the missing files instead
}

// AIRALIGN_LOG names a log level; a name spdlog does not know (it takes any for "off") is said and logging stays at
// info: a typo hid every warning, here a missing file's message.
TEST(FrontBinary, AnUnknownLogLevelIsSaidAndIgnored) {
  for (const char* binary : {"", "torch"}) {
    SCOPED_TRACE(binary);
    const std::string args =
        std::string(binary[0] ? "data check /nonexistent-root" : "inspect /nonexistent.safetensors");
    auto r = test::run_cli(args, "AIRALIGN_LOG=verbose");
    EXPECT_NE(r.err.find("AIRALIGN_LOG=verbose: not a log level"), std::string::npos) << r.err;
    EXPECT_NE(r.exit_code, 0);
    r = test::run_cli(args, "AIRALIGN_LOG=warn");
    EXPECT_EQ(r.err.find("not a log level"), std::string::npos) << r.err;
  }
}

}  // namespace
}  // namespace airalign
