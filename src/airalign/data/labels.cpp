#include "airalign/data/labels.h"

#include <cmath>
#include <set>

#include "airalign/common/circular.h"
#include "airalign/common/error.h"
#include "airalign/io/json.h"

namespace airalign::data {

using io::json;

// ---- closed form --------------------------------------------------------------------------------------------------

int64_t trajectory_step(int frame) {
  if (frame < 1) fail("frame number {} is not a frame (frames count from 1)", frame);
  return frame == 1 ? 0 : 4 + 5 * static_cast<int64_t>(frame - 2);
}

int64_t frame_offset(int frame_a, int frame_b) {
  return trajectory_step(frame_b) - trajectory_step(frame_a);
}

double closed_form_heading(int64_t offset) {
  return angles::wrap_heading(4.0 * static_cast<double>(offset));
}

double closed_form_range(int64_t offset) {
  return offset == 0 ? 0.0 : -0.5 * static_cast<double>(offset);  // no "-0.0" for self-pairs
}

std::vector<int64_t> legal_offsets(int frames) {
  if (frames < 1) fail("the number of frames must be at least 1, got {}", frames);
  std::set<int64_t> s;
  for (int a = 1; a <= frames; ++a)
    for (int b = 1; b <= frames; ++b) s.insert(frame_offset(a, b));
  return {s.begin(), s.end()};
}

double heading_distance(double a, double b) {
  return angles::circular_distance(angles::floor_mod360(a), angles::floor_mod360(b));
}

std::optional<int> frame_number(std::string_view name) {
  auto slash = name.find_last_of('/');
  if (slash != std::string_view::npos) name.remove_prefix(slash + 1);
  auto dot = name.find_last_of('.');
  if (dot != std::string_view::npos) name = name.substr(0, dot);
  constexpr std::string_view prefix = "image-";
  if (name.size() <= prefix.size() || name.size() > prefix.size() + 6) return std::nullopt;
  for (size_t i = 0; i < prefix.size(); ++i) {
    char c = name[i];
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
    if (c != prefix[i]) return std::nullopt;
  }
  int v = 0;
  for (size_t i = prefix.size(); i < name.size(); ++i) {
    if (name[i] < '0' || name[i] > '9') return std::nullopt;
    v = v * 10 + (name[i] - '0');
  }
  return v;
}

// ---- label files --------------------------------------------------------------------------------------------------

namespace {

constexpr int kLabelMaxDepth = 16;  // a label file is a flat object; anything deeper than this is not one

// After parse_json_strict failed: a second, SAX-only pass that finds which field the parser was reading, so that
// "NaN", "1e999" or a bad UTF-8 byte is reported with its field (the strict parser's message has only a column).
struct FieldTracker {
  int depth = 0;
  std::string last_key;     // last key seen in the top-level object
  bool in_value = false;    // the error came while reading that key's value
  bool top_closed = false;  // the top-level value had already ended
  bool overflow = false;

  bool scalar() {
    if (depth == 1) in_value = false;
    if (depth == 0) top_closed = true;
    return true;
  }
  bool null() { return scalar(); }
  bool boolean(bool) { return scalar(); }
  bool number_integer(json::number_integer_t) { return scalar(); }
  bool number_unsigned(json::number_unsigned_t) { return scalar(); }
  bool number_float(json::number_float_t v, const std::string&) {
    if (!std::isfinite(v)) {
      overflow = true;
      return false;
    }
    return scalar();
  }
  bool string(std::string&) { return scalar(); }
  bool binary(json::binary_t&) { return scalar(); }
  bool start_object(std::size_t) { return open(); }
  bool start_array(std::size_t) { return open(); }
  bool open() {
    ++depth;
    return depth <= kLabelMaxDepth + 1;
  }
  bool key(std::string& k) {
    if (depth == 1) {
      last_key = k;
      in_value = true;
    }
    return true;
  }
  bool end_object() { return close(); }
  bool end_array() { return close(); }
  bool close() {
    --depth;
    if (depth == 1) in_value = false;
    if (depth == 0) top_closed = true;
    return true;
  }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception&) { return false; }
};

std::string locate_field(std::string_view text) {
  FieldTracker t;
  // A pass that reads to the end found nothing the lexer refuses: the strict checks did (a duplicate key, a NUL
  // byte), and their message says where.
  if (json::sax_parse(text.begin(), text.end(), &t, json::input_format_t::json, /*strict=*/true,
                      /*ignore_comments=*/false))
    return "";
  if (t.top_closed) return " (after the top-level object)";
  if (t.last_key.empty()) return "";
  return fmt::format(t.in_value ? " (in the value of field \"{}\")" : " (after field \"{}\")", t.last_key);
}

std::optional<std::string> get_id(const json& obj, const char* field, const std::string& what) {
  auto it = obj.find(field);
  if (it == obj.end()) return std::nullopt;
  if (it->is_string()) return it->get<std::string>();
  if (it->is_number_integer()) return it->dump();  // as Python's str(int) writes it
  fail("{}: field \"{}\" must be a string or an integer, got {}", what, field, it->type_name());
}

double get_label_number(const json& obj, const char* field, const std::string& what, double limit) {
  double v = io::require_number(obj, field, what);
  if (!(std::fabs(v) <= limit)) fail("{}: field \"{}\" = {} is outside [{}, {}]", what, field, v, -limit, limit);
  return v;
}

}  // namespace

json parse_label_json(std::string_view text, const std::string& what) {
  try {
    return io::parse_json_strict(text, what, {kLabelMaxDepth});
  } catch (const Error& e) {
    throw Error(e.what() + locate_field(text));
  }
}

LabelFile parse_label_file(std::string_view text, const std::string& what, bool require_label) {
  return label_from_json(parse_label_json(text, what), what, require_label);
}

LabelFile label_from_json(const json& j, const std::string& what, bool require_label) {
  if (!j.is_object()) fail("{}: a label file must hold one JSON object, got {}", what, j.type_name());
  LabelFile f;
  f.image_a = check_image_value(io::require_string(j, "image_a", what), what, "image_a");
  f.image_b = check_image_value(io::require_string(j, "image_b", what), what, "image_b");
  bool has_h = j.contains("heading_num"), has_r = j.contains("range_num");
  if (require_label || has_h || has_r) {
    if (!has_h && has_r) fail("{}: missing field \"heading_num\" (range_num is present)", what);
    if (has_h && !has_r) fail("{}: missing field \"range_num\" (heading_num is present)", what);
    f.heading = get_label_number(j, "heading_num", what, kHeadingLimit);
    f.range = get_label_number(j, "range_num", what, kRangeLimit);
    f.has_label = true;
  }
  f.group_id = get_id(j, "group_id", what);
  f.json_id = get_id(j, "json_id", what);
  return f;
}

std::string check_image_value(const std::string& value, const std::string& what, const char* field) {
  if (value.empty()) fail("{}: field \"{}\" is empty", what, field);
  if (value.size() > 4096) fail("{}: field \"{}\" is too long ({} bytes)", what, field, value.size());
  for (unsigned char c : value) {
    if (c < 0x20 || c == 0x7f) fail("{}: field \"{}\" contains a control character", what, field);
    if (c == '\\') fail("{}: field \"{}\" = \"{}\" contains a backslash (paths use '/')", what, field, value);
  }
  if (value[0] == '/') fail("{}: field \"{}\" = \"{}\" is an absolute path", what, field, value);
  auto drive = [](const std::string& v) {
    return v.size() >= 2 && v[1] == ':' && ((v[0] >= 'A' && v[0] <= 'Z') || (v[0] >= 'a' && v[0] <= 'z'));
  };
  if (drive(value)) fail("{}: field \"{}\" = \"{}\" is a drive path", what, field, value);
  std::string out;
  size_t pos = 0;
  while (pos <= value.size()) {
    size_t end = value.find('/', pos);
    if (end == std::string::npos) end = value.size();
    std::string_view comp(value.data() + pos, end - pos);
    if (comp == "..")
      fail("{}: field \"{}\" = \"{}\" has a \"..\" component (it would leave the data root)", what, field, value);
    if (!comp.empty() && comp != ".") {
      if (!out.empty()) out += '/';
      out.append(comp);
    }
    pos = end + 1;
  }
  if (out.empty()) fail("{}: field \"{}\" = \"{}\" names no file", what, field, value);
  // Normalising can expose a drive prefix ("./C:x" -> "C:x"): the returned value must pass this check itself.
  if (drive(out)) fail("{}: field \"{}\" = \"{}\" is a drive path once normalised", what, field, value);
  return out;
}

}  // namespace airalign::data
