// PairUAV labels: the closed form of docs/pairuav.md §3.2 (heading and range depend only on the two frame numbers)
// and the strict reading of one label file (docs/pairuav.md §3.1). Pure C++: no torch, no OpenCV.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "airalign/io/json.h"

namespace airalign::data {

constexpr int kDefaultFrames = 54;       // image-01 .. image-54 per building (docs/pairuav.md §4)
constexpr double kRangeLimit = 132.0;    // |range_num| <= 132 (docs/pairuav.md §3.1; t_min/t_max of the method)
constexpr double kHeadingLimit = 360.0;  // our bound on |heading_num|: labels lie in [-180, 180] up to float noise

// ---- closed form (docs/pairuav.md §3.2)
// ------------------------------------------------------------------------------

// Trajectory step of frame f (1-based): step(1) = 0, step(f) = 4 + 5 (f - 2) for f >= 2. Fails for f < 1.
int64_t trajectory_step(int frame);

// D = step(frame_b) - step(frame_a): the signed frame offset along the spiral.
int64_t frame_offset(int frame_a, int frame_b);

// heading = wrap180(4 D) in [-180, 180): for |4D| = 180 the closed form gives -180, while the real labels carry
// both +180 and -180 (and float noise), so compare headings with heading_distance(), never with ==.
double closed_form_heading(int64_t offset);
double closed_form_range(int64_t offset);  // -0.5 D metres

// Every D that two frames of 1..frames can give, ascending (211 values for 54 frames, 0 included).
std::vector<int64_t> legal_offsets(int frames = kDefaultFrames);

// Circular distance in degrees between two headings, in [0, 180] (common/circular.h's helpers).
double heading_distance(double a, double b);

// The frame number of an image name like "image-07.jpeg" or "0839/image-7.jpg" (basename "image-<digits>" plus an
// optional extension, "image" in any case); nullopt for other names (the masked test ids).
std::optional<int> frame_number(std::string_view image_name);

// ---- one label file (docs/pairuav.md §3.1)
// ----------------------------------------------------------------------------

struct LabelFile {
  std::string image_a, image_b;  // as written in the file (validated by check_image_value)
  bool has_label = false;        // heading_num and range_num both present
  double heading = 0.0, range = 0.0;
  std::optional<std::string> group_id,
      json_id;  // row-order overrides (docs/pairuav.md §5); integers become decimal text
};

// Parses one label file's text strictly (io::parse_json_strict: one object, no duplicate keys, no NaN/Infinity,
// no overflow, valid UTF-8, bounded nesting, no trailing garbage). `what` names the file in every error. With
// `require_label` (train) heading_num and range_num must be present; otherwise (test) they are optional, but if one
// is present both must be, and they are validated the same way. Throws airalign::Error naming the file and field.
LabelFile parse_label_file(std::string_view text, const std::string& what, bool require_label);

// The two steps of parse_label_file, for callers that tell malformed JSON from bad fields (`data check`):
// parse_label_json fails on anything that is not strict JSON (naming the field it was reading, when there is one);
// label_from_json fails on a missing, mistyped or out-of-range field.
io::json parse_label_json(std::string_view text, const std::string& what);
LabelFile label_from_json(const io::json& j, const std::string& what, bool require_label);

// Validates an image path value from a label file and returns it normalised ('/'-separated, no "." or empty
// components). Rejects what could leave the image root or is not a plain relative path: empty, absolute ("/x",
// "C:x"), any ".." component, backslashes, control characters, over-long values. `what` and `field` name the
// file and the field in the error.
std::string check_image_value(const std::string& value, const std::string& what, const char* field);

}  // namespace airalign::data
