// The epoch record's one field table: log.csv's header and rows and the checkpoint's JSON all come from it.
#include <gtest/gtest.h>

#include "airalign/align/epoch_record.h"
#include "airalign/common/error.h"
#include "test_util.h"

namespace airalign::align {
namespace {

EpochRecord sample() {
  EpochRecord r;
  r.fold = 2;
  r.epoch = 7;
  r.lr = 2e-3;
  r.loss = 1.0 / 3.0;
  r.head = 0.25;
  r.rel_ang = 0.5;
  r.trans = 1e-5;
  r.rel_dist = 2.0;
  r.val_dist = 0.125;
  r.val_ang = 0.0625;
  r.val_score = 0.09375;
  r.val_skipped_dist = 3;
  r.val_skipped_ang = 4;
  r.val_mae_deg = 12.5;
  r.val_mae_m = 1.75;
  r.best_epoch = 5;
  r.best_score = 0.0901;
  r.seconds = 1.23456;
  return r;
}

TEST(EpochRecord, LogCsvColumnsInTheirFixedOrder) {
  // RUN/log.csv's header, which scripts and the tests read by position
  EXPECT_EQ(EpochRecord::csv_header(),
            "fold,epoch,lr,loss,l_head,l_rel_ang,l_trans,l_rel_dist,val_dist,val_ang,val_score,val_skipped_dist,"
            "val_skipped_ang,val_mae_deg,val_mae_m,best_epoch,best_score,seconds");
  // doubles with 9 significant digits, the seconds to the millisecond, integers as integers
  EXPECT_EQ(sample().csv_row(),
            "2,7,0.002,0.333333333,0.25,0.5,1e-05,2,0.125,0.0625,0.09375,3,4,12.5,1.75,5,0.0901,1.235\n");
}

TEST(EpochRecord, JsonRoundTripsEveryField) {
  const auto r = sample();
  const auto j = r.to_json();
  EXPECT_EQ(j.size(), epoch_record_fields().size());
  EXPECT_EQ(EpochRecord::from_json(j, "x").to_json(), j);
  EXPECT_EQ(j["l_rel_ang"], 0.5);  // the JSON keys are the log.csv column names
  for (const auto& f : epoch_record_fields()) {
    auto partial = j;
    partial.erase(f.name);
    auto msg = test::error_of([&] { EpochRecord::from_json(partial, "ckpt history"); });
    EXPECT_NE(msg.find(std::string("\"") + f.name + "\""), std::string::npos) << msg;
  }
}

}  // namespace
}  // namespace airalign::align
