// Helpers of the align tests that train runs through the CLI and compare their folders: a small synthetic store,
// the `train` command line, log.csv as a table, and a run's results read back for exact comparison.
#pragma once

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "airalign/common/fs.h"
#include "airalign/io/safetensors.h"
#include "synthetic_store.h"
#include "test_util.h"

namespace airalign::align {

inline std::vector<std::string> lines_of(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> out;
  std::string l;
  while (std::getline(in, l)) out.push_back(l);
  return out;
}

inline std::vector<std::vector<std::string>> csv(const std::string& path) {
  std::vector<std::vector<std::string>> rows;
  for (const auto& l : lines_of(path)) {
    std::vector<std::string> f;
    std::stringstream ss(l);
    std::string x;
    while (std::getline(ss, x, ',')) f.push_back(x);
    rows.push_back(f);
  }
  return rows;
}

// The small store of the resume tests: 4 scenes of 50 pairs (2 self-pairs each), f_cam 6, f_pts 5.
inline test::SynthOptions small_opts() {
  test::SynthOptions o;
  o.scenes = 4;
  o.pairs_per_scene = 50;
  o.self_per_scene = 2;
  o.cam_dim = 6;
  o.pts_dim = 5;
  return o;
}

inline std::string train_cmd(const std::string& store, const std::string& run, const std::string& extra) {
  return "train --features " + test::shell_quote(store) + " --out " + test::shell_quote(run) + " --device " +
         test::device_flag() + " " + extra;
}

// A run's results, minus what legitimately differs between runs (the seconds column of log.csv).
struct RunFiles {
  std::string summary, folds, log, heldout;
  std::vector<std::vector<std::pair<std::string, at::Tensor>>> best;
};

inline RunFiles read_run(const std::string& run) {
  RunFiles f;
  f.summary = read_file(run + "/summary.json");
  f.folds = read_file(run + "/folds.json");
  f.heldout = read_file(run + "/heldout_predictions.csv");
  for (const auto& l : lines_of(run + "/log.csv")) f.log += l.substr(0, l.rfind(',')) + "\n";
  for (int k = 0; k < 3; ++k) {
    auto st = io::SafetensorsFile::open(run + "/fold_" + std::to_string(k) + "/best.safetensors");
    std::vector<std::pair<std::string, at::Tensor>> ts;
    for (const auto& e : st->tensors()) ts.emplace_back(e.name, io::tensor(*st, e.name).clone());
    f.best.push_back(ts);
  }
  return f;
}

inline void expect_same_run(const RunFiles& a, const RunFiles& b, const std::string& what) {
  EXPECT_EQ(a.summary, b.summary) << what;
  EXPECT_EQ(a.folds, b.folds) << what;
  EXPECT_EQ(a.log, b.log) << what;
  EXPECT_EQ(a.heldout, b.heldout) << what;
  ASSERT_EQ(a.best.size(), b.best.size());
  for (size_t k = 0; k < a.best.size(); ++k) {
    ASSERT_EQ(a.best[k].size(), b.best[k].size());
    for (size_t i = 0; i < a.best[k].size(); ++i) {
      EXPECT_EQ(a.best[k][i].first, b.best[k][i].first);
      EXPECT_TRUE(at::equal(a.best[k][i].second, b.best[k][i].second))
          << what << " fold " << k << " " << a.best[k][i].first;
    }
  }
}

}  // namespace airalign::align
