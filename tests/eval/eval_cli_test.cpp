// `airalign eval` end to end through the real binary: pure JSON on stdout, error exit codes, no score after an
// error. Expected numbers are worked out by hand in the comments.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <sstream>
#include <string>

#include "airalign/common/fs.h"
#include "test_util.h"

namespace airalign {
namespace {

using nlohmann::json;

const std::string kCliCsvHeader = "pair_index,heading,range,heading_spread_deg,range_std\n";

class EvalCli : public ::testing::Test {
 protected:
  std::string put(const std::string& name, const std::string& text) {
    std::string p = dir_.str(name);
    write_file_atomic(p, text);
    return test::shell_quote(p);
  }
  test::RunResult eval(const std::string& pred, const std::string& truth, const std::string& extra = "") {
    return test::run_cli("eval --pred " + pred + " --truth " + truth + (extra.empty() ? "" : " " + extra));
  }
  // An error run: exit 1, nothing on stdout (no score), the message on stderr.
  void expect_input_error(const test::RunResult& r, const std::vector<std::string>& needles) {
    EXPECT_EQ(r.exit_code, 1) << r.err;
    EXPECT_EQ(r.out, "");
    for (const auto& n : needles)
      EXPECT_NE(r.err.find(n), std::string::npos) << "missing \"" << n << "\" in: " << r.err;
  }
  test::TempDir dir_;
};

// Truth rows: (90, 40), (20, -25), (0, 0) self-pair. Pred: (100, 50), (-10, -20), (3, 0.5).
// Default rule: row 2 is left out of both means.
//   dist = (10/40 + 5/25)/2 = 0.225; ang = (10/90 + 30/20)/2 = 0.8055...; score = (0.225 + 0.80555...)/2.
//   MAE deg = (10 + 30 + 3)/3, MAE m = (10 + 5 + 0.5)/3.
TEST_F(EvalCli, JsonIsOneObjectWithTheScores) {
  auto pred = put("pred.txt", "100 50\n-10,-20\n3 0.5\n");
  auto truth = put("truth.txt", "90.000000 40.000000\n20.000000 -25.000000\n0.000000 0.000000\n");
  auto r = eval(pred, truth, "--json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  json j = json::parse(r.out);  // throws on anything but exactly one JSON value (and whitespace)
  ASSERT_TRUE(j.is_object());
  EXPECT_EQ(j["rule"], "default");
  EXPECT_EQ(j["rows"], 3);
  EXPECT_NEAR(j["dist"].get<double>(), 0.225, 1e-12);
  EXPECT_NEAR(j["ang"].get<double>(), (10.0 / 90 + 1.5) / 2, 1e-12);
  EXPECT_NEAR(j["score"].get<double>(), (0.225 + (10.0 / 90 + 1.5) / 2) / 2, 1e-12);
  EXPECT_EQ(j["skipped_dist"], 1);
  EXPECT_EQ(j["skipped_ang"], 1);
  EXPECT_NEAR(j["mae_deg"].get<double>(), 43.0 / 3, 1e-12);
  EXPECT_NEAR(j["mae_m"].get<double>(), 15.5 / 3, 1e-12);
  EXPECT_NEAR(j["ang_180"].get<double>(), 43.0 / 3 / 180, 1e-12);
  ASSERT_TRUE(j["buckets"].is_array());
  EXPECT_EQ(j["buckets"].size(), 7u);
  EXPECT_EQ(j["buckets"][0]["rows"], 1);  // |0| -> [0, 5)
  EXPECT_EQ(j["buckets"][2]["rows"], 1);  // |-25| -> [15, 35)
  EXPECT_EQ(j["buckets"][3]["rows"], 1);  // |40| -> [35, 55)
  EXPECT_EQ(j["buckets"][3]["lo"], 35.0);
  EXPECT_TRUE(j["buckets"][6]["hi"].is_null());
  // Logs, if any, are on stderr only; stdout starts with the object.
  EXPECT_EQ(r.out.front(), '{');
}

// Every truth at zero: under the default rule no row counts in either mean, each mean is 0 by definition
// (airalign/metric.h), and the command warns that these zeros are no score, naming the truth file; one mean
// empty (every range 0, headings not) warns for that one alone.
TEST_F(EvalCli, AMeanOverNoRowsIsWarnedAboutNotReportedAsAPerfectScore) {
  auto pred = put("pred.txt", "10 5\n20 6\n");
  auto r = eval(pred, put("zeros.txt", "0 0\n0 0\n"), "--json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(r.out)["counted_dist"], 0);
  for (const std::string mean : {"dist", "ang"})
    EXPECT_NE(r.err.find("zeros.txt counts in the " + mean + " mean under rule default"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("its 0 is not a score"), std::string::npos) << r.err;

  r = eval(pred, put("no_range.txt", "30 0\n40 0\n"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("counts in the dist mean"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("counts in the ang mean"), std::string::npos) << r.err;

  r = eval(pred, put("truth.txt", "30 7\n40 8\n"));  // every row counts: no warning
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("not a score"), std::string::npos) << r.err;
}

TEST_F(EvalCli, HumanTable) {
  auto pred = put("pred.txt", "100 50\n-10 -20\n3 0.5\n");
  auto truth = put("truth.txt", "90 40\n20 -25\n0 0\n");
  auto r = eval(pred, truth);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("dist   0.225000"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ang    0.805556"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("score  0.515278"), std::string::npos) << r.out;  // (0.225 + 0.805556) / 2
  EXPECT_NE(r.out.find("(1 left out)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("[15, 35)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("14.333333 deg"), std::string::npos) << r.out;  // MAE 43/3
}

TEST_F(EvalCli, Rules) {
  // Truth (0, 0) twice: pred exact, then (3, 0.5). Plus (90, 40) predicted (100, 50).
  auto pred = put("pred.txt", "0 0\n3 0.5\n100 50\n");
  auto truth = put("truth.txt", "0 0\n0 0\n90 40\n");
  auto lamp = eval(pred, truth, "--rule lamp --json");
  ASSERT_EQ(lamp.exit_code, 0) << lamp.err;
  json l = json::parse(lamp.out);
  EXPECT_EQ(l["rule"], "lamp");
  EXPECT_NEAR(l["dist"].get<double>(), (0 + 0.25) / 2, 1e-12);  // exact zero row scores 0, the other is left out
  EXPECT_NEAR(l["ang"].get<double>(), (0 + 10.0 / 90) / 2, 1e-12);
  EXPECT_EQ(l["skipped_dist"], 1);
  auto clamp = eval(pred, truth, "--rule clamp1 --json");
  ASSERT_EQ(clamp.exit_code, 0) << clamp.err;
  json c = json::parse(clamp.out);
  EXPECT_NEAR(c["dist"].get<double>(), (0 + 0.5 + 0.25) / 3, 1e-12);
  EXPECT_NEAR(c["ang"].get<double>(), (0 + 3 + 10.0 / 90) / 3, 1e-12);
  EXPECT_EQ(c["skipped_ang"], 0);
  auto def = eval(pred, truth, "--rule default --json");
  json d = json::parse(def.out);
  EXPECT_NEAR(d["dist"].get<double>(), 0.25, 1e-12);
  EXPECT_EQ(d["skipped_dist"], 2);
}

// Without --rule, the rule is the one the predictions' training run selected by: from summary.json beside them (a
// run's held-out file) or predict.json's record, never from a run folder that has moved, and never a silent default
// when the record cannot be read. An explicit --rule scores whatever the records say.
TEST_F(EvalCli, TheRuleComesFromThePredictionsOwnRecords) {
  auto truth = put("truth.txt", "0 0\n0 0\n90 40\n");
  const std::string rows = "0 0\n3 0.5\n100 50\n";  // lamp: dist 0.125; default: 0.25 (see Rules)
  auto dist_of = [](const test::RunResult& r) { return json::parse(r.out)["dist"].get<double>(); };
  std::filesystem::create_directories(dir_.path() / "run");
  write_file_atomic(dir_.str("run/summary.json"), R"({"format": "airalign-train-summary", "rule": "lamp"})");
  auto r = eval(put("run/heldout.txt", rows), truth, "--json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NEAR(dist_of(r), 0.125, 1e-12);
  std::filesystem::create_directories(dir_.path() / "pred");
  const auto pred = put("pred/result.txt", rows);
  write_file_atomic(dir_.str("pred/predict.json"), R"({"rule": "lamp", "model": "/nowhere/run"})");
  r = eval(pred, truth, "--json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NEAR(dist_of(r), 0.125, 1e-12);
  // A record from before predict.json carried the rule: the run it names, while it is there.
  write_file_atomic(dir_.str("pred/predict.json"), R"({"model": ")" + dir_.str("run") + R"("})");
  r = eval(pred, truth, "--json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NEAR(dist_of(r), 0.125, 1e-12);
  write_file_atomic(dir_.str("pred/predict.json"), R"({"model": "/nowhere/run"})");
  expect_input_error(eval(pred, truth), {"predict.json: names the training run /nowhere/run", "give --rule"});
  for (const std::string bad : {"{", "[1, 2]", R"({"rule": "bogus"})"}) {
    SCOPED_TRACE(bad);
    write_file_atomic(dir_.str("pred/predict.json"), bad);
    expect_input_error(eval(pred, truth), {"predict.json"});
    r = eval(pred, truth, "--rule default --json");  // the rule given: the damaged record is said and passed over
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NEAR(dist_of(r), 0.25, 1e-12);
    EXPECT_NE(r.err.find("scoring with --rule default as given"), std::string::npos) << r.err;
  }
  write_file_atomic(dir_.str("run/summary.json"), R"({"format": "airalign-train-summary", "rule": "bogus"})");
  expect_input_error(eval(put("run/heldout.txt", rows), truth), {"summary.json: field \"rule\""});
}

// Finite predictions whose relative error is beyond double range give no score (it was NaN, exit 0).
TEST_F(EvalCli, AScoreBeyondDoubleRangeIsAnError) {
  expect_input_error(eval(put("big.txt", "1e308 1e308\n1e308 1e308\n"), put("t.txt", "90 0.01\n20 -25\n")),
                     {"big.txt: the score is not finite (dist inf, ", "largest |range| 1e+308 m"});
}

// A huge but finite score (a diverged model) reads in exponent form in the human table, not as 300 digits; the JSON
// keeps the number itself.
TEST_F(EvalCli, AHugeFiniteScoreReadsInExponentFormInTheTable) {
  auto pred = put("huge.txt", "1e300 1e300\n20 -25\n");
  auto truth = put("t.txt", "90 40\n20 -25\n");
  auto r = eval(pred, truth);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("dist   1.250000e+298 "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("score  "), std::string::npos) << r.out;
  size_t longest = 0;
  std::istringstream lines(r.out);
  for (std::string line; std::getline(lines, line);) longest = std::max(longest, line.size());
  EXPECT_LT(longest, 200u) << r.out;
  r = eval(pred, truth, "--json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NEAR(json::parse(r.out)["dist"].get<double>(), 1.25e298, 1e286);
}

TEST_F(EvalCli, CsvAgainstResultTxtAndCsv) {
  auto csv = put("predictions.csv", kCliCsvHeader + "2,3,0.5,0.1,0.1\n0,100,50,0,0\n1,-10,-20,1,1\n");
  auto txt = put("truth.txt", "90 40\n20 -25\n0 0\n");
  auto r = eval(csv, txt, "--json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NEAR(json::parse(r.out)["dist"].get<double>(), 0.225, 1e-12);
  auto tcsv = put("truth.csv", kCliCsvHeader + "1,20,-25,0,0\n2,0,0,0,0\n0,90,40,0,0\n");
  auto r2 = eval(csv, tcsv, "--json");
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  EXPECT_NEAR(json::parse(r2.out)["ang"].get<double>(), (10.0 / 90 + 1.5) / 2, 1e-12);
}

TEST_F(EvalCli, LineCountMismatchNamesBothFilesAndCounts) {
  auto pred = put("pred.txt", "1 2\n3 4\n");
  auto truth = put("truth.txt", "1 2\n3 4\n5 6\n");
  expect_input_error(eval(pred, truth, "--json"),
                     {"pred.txt (result.txt) has 2 rows", "truth.txt (result.txt) has 3 rows"});
}

TEST_F(EvalCli, MalformedInputPrintsNoScore) {
  auto good = put("good.txt", "1 2\n3 4\n");
  expect_input_error(eval(put("bad.txt", "1 2\n3 12.5x\n"), good), {"bad.txt:2: field 2: trailing characters"});
  expect_input_error(eval(good, put("trunc.txt", "1 2\n3")), {"trunc.txt:2: missing second field"});
  expect_input_error(eval(put("nan.txt", "nan 2\n3 4\n"), good, "--json"), {"nan.txt:1: field 1: NaN"});
  expect_input_error(eval(put("nul.txt", std::string("1 2\n3 4\0", 8)), good), {"nul.txt:2:4: NUL byte"});
  expect_input_error(eval(good, put("blank.txt", "1 2\n\n3 4\n")), {"blank.txt:2: empty line"});
  expect_input_error(eval(put("empty.txt", ""), put("empty2.txt", "")), {"no rows to score"});
  expect_input_error(eval(test::shell_quote(dir_.str("missing.txt")), good), {"missing.txt", "cannot open"});
}

TEST_F(EvalCli, IndexMismatch) {
  auto csv = put("p.csv", kCliCsvHeader + "0,1,1,0,0\n1,1,1,0,0\n3,1,1,0,0\n");
  expect_input_error(eval(csv, put("t.txt", "1 1\n2 2\n3 3\n")), {"pair_index 2", "is missing from"});
  expect_input_error(eval(csv, put("t.csv", kCliCsvHeader + "0,1,1,0,0\n1,1,1,0,0\n2,1,1,0,0\n")),
                     {"pair_index 2", "t.csv (predictions.csv)", "is missing from", "p.csv"});
}

TEST_F(EvalCli, DirectoryThatIsNoStoreIsAnInputError) {
  std::filesystem::create_directories(dir_.path() / "store");
  expect_input_error(eval(test::shell_quote(dir_.str("store")), put("t.txt", "1 1\n")), {"not a feature store"});
}

TEST_F(EvalCli, UsageErrorsExitTwo) {
  auto f = put("a.txt", "1 2\n");
  auto bad_rule = eval(f, f, "--rule official");
  EXPECT_EQ(bad_rule.exit_code, 2) << bad_rule.err;
  EXPECT_EQ(bad_rule.out.find("score"), std::string::npos);
  auto no_truth = test::run_cli("eval --pred " + f);
  EXPECT_EQ(no_truth.exit_code, 2);
  EXPECT_NE(no_truth.err.find("--truth"), std::string::npos) << no_truth.err;
  EXPECT_EQ(no_truth.out.find("score"), std::string::npos);
}

}  // namespace
}  // namespace airalign
