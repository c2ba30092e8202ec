// libFuzzer target: one PairUAV label file (data::parse_label_file), read as a train file (labels required) and as
// a test file (labels optional). Any byte string must either parse or throw airalign::Error. What parses must be
// consistent: a train parse has labels, a test parse of the same text agrees with it, the image values are
// already normalised (check_image_value leaves them unchanged) and the numbers are finite and within bounds.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "airalign/common/error.h"
#include "airalign/data/labels.h"

namespace {

using airalign::data::LabelFile;

void check(const LabelFile& f) {
  using airalign::data::check_image_value;
  if (check_image_value(f.image_a, "fuzz", "image_a") != f.image_a) __builtin_trap();
  if (check_image_value(f.image_b, "fuzz", "image_b") != f.image_b) __builtin_trap();
  if (f.has_label) {
    if (!std::isfinite(f.heading) || !std::isfinite(f.range)) __builtin_trap();
    if (std::fabs(f.heading) > airalign::data::kHeadingLimit || std::fabs(f.range) > airalign::data::kRangeLimit)
      __builtin_trap();
  }
  (void)airalign::data::frame_number(f.image_a);
  (void)airalign::data::frame_number(f.image_b);
}

bool same(const LabelFile& a, const LabelFile& b) {
  return a.image_a == b.image_a && a.image_b == b.image_b && a.has_label == b.has_label && a.heading == b.heading &&
         a.range == b.range && a.group_id == b.group_id && a.json_id == b.json_id;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  bool train_ok = false;
  LabelFile train;
  try {
    train = airalign::data::parse_label_file(text, "fuzz/train/0001/01_02.json", true);
    train_ok = true;
    if (!train.has_label) __builtin_trap();
    check(train);
  } catch (const airalign::Error&) {
  }
  try {
    LabelFile test = airalign::data::parse_label_file(text, "fuzz/test/0001/01_02.json", false);
    check(test);
    if (train_ok && !same(train, test)) __builtin_trap();
  } catch (const airalign::Error&) {
    if (train_ok) __builtin_trap();  // a valid train file is a valid test file
  }
  return 0;
}
