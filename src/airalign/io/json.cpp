#include "airalign/io/json.h"

#include <cmath>
#include <unordered_set>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"

namespace airalign::io {

namespace {
// A value as JSON text for an error message. Values built in memory (a --set override taken verbatim) can hold
// bytes that are not UTF-8, on which plain dump() throws; those bytes become U+FFFD here.
std::string dump_for_message(const json& v) {
  return v.dump(-1, ' ', false, json::error_handler_t::replace);
}

// The strict checks as a SAX pass that builds nothing: nesting depth and duplicate keys (one set of seen keys per
// open object). The DOM is then built by a plain parse: nlohmann's callback parser, which could do both in one pass,
// walks the whole parent object at every nested object's end (quadratic: 40,000 tensors in a safetensors header
// took 13 s).
class StrictChecker : public nlohmann::json_sax<json> {
 public:
  explicit StrictChecker(JsonLimits limits) : limits_(limits) {}
  bool null() override { return true; }
  bool boolean(bool) override { return true; }
  bool number_integer(number_integer_t) override { return true; }
  bool number_unsigned(number_unsigned_t) override { return true; }
  bool number_float(number_float_t, const string_t&) override { return true; }
  bool string(string_t&) override { return true; }
  bool binary(binary_t&) override { return true; }
  bool start_object(std::size_t) override { return open(true); }
  bool key(string_t& k) override {
    if (!seen_.empty() && !seen_.back().insert(k).second) {
      problem = fmt::format("duplicate key \"{}\"", k);
      return false;
    }
    return true;
  }
  bool end_object() override { return close(); }
  bool start_array(std::size_t) override { return open(false); }
  bool end_array() override { return close(); }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception& ex) override {
    problem = ex.what();
    return false;
  }
  std::string problem;  // set when the pass stopped

 private:
  bool open(bool object) {
    if (static_cast<int>(is_object_.size()) + 1 > limits_.max_depth) {
      problem = fmt::format("nesting deeper than {} levels", limits_.max_depth);
      return false;
    }
    is_object_.push_back(object);
    if (object) seen_.emplace_back();
    return true;
  }
  bool close() {
    if (!is_object_.empty()) {
      if (is_object_.back()) seen_.pop_back();
      is_object_.pop_back();
    }
    return true;
  }
  JsonLimits limits_;
  std::vector<std::unordered_set<std::string>> seen_;
  std::vector<bool> is_object_;  // stack of open containers
};
}  // namespace

json parse_json_strict(std::string_view text, const std::string& what, JsonLimits limits) {
  // nlohmann-json's lexer takes a NUL byte for the end of the input: `{...}\0garbage` parsed as `{...}`.
  if (const size_t z = text.find('\0'); z != std::string_view::npos)
    fail("{}: invalid JSON: a NUL byte at offset {}", what, z);
  StrictChecker check(limits);
  if (!json::sax_parse(text.begin(), text.end(), &check, json::input_format_t::json, /*strict=*/true,
                       /*ignore_comments=*/false))
    fail("{}: invalid JSON: {}", what, check.problem.empty() ? "malformed" : check.problem);
  try {
    return json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/true, /*ignore_comments=*/false);
  } catch (const json::exception& e) {
    fail("{}: invalid JSON: {}", what, e.what());
  }
}

json read_json_file(const std::string& path, JsonLimits limits) {
  return parse_json_strict(read_file(path), path, limits);
}

const json& require_field(const json& obj, const char* key, const std::string& what) {
  if (!obj.is_object()) fail("{}: expected a JSON object", what);
  auto it = obj.find(key);
  if (it == obj.end()) fail("{}: missing field \"{}\"", what, key);
  return *it;
}

double require_number(const json& obj, const char* key, const std::string& what) {
  const auto& v = require_field(obj, key, what);
  if (!v.is_number()) fail("{}: field \"{}\" must be a number, got {}", what, key, v.type_name());
  double d = v.get<double>();
  if (!std::isfinite(d)) fail("{}: field \"{}\" is not finite", what, key);
  return d;
}

std::string require_string(const json& obj, const char* key, const std::string& what) {
  const auto& v = require_field(obj, key, what);
  if (!v.is_string()) fail("{}: field \"{}\" must be a string, got {}", what, key, v.type_name());
  return v.get<std::string>();
}

void choice_fail(const std::string& what, const char* key, const std::string& text) {
  fail("{}: field \"{}\" holds \"{}\", which this airalign does not know", what, key, text);
}

int64_t require_int(const json& obj, const char* key, const std::string& what) {
  const auto& v = require_field(obj, key, what);
  if (v.is_number_integer()) {
    if (v.is_number_unsigned() && v.get<uint64_t>() > static_cast<uint64_t>(INT64_MAX))
      fail("{}: field \"{}\" is too large", what, key);
    return v.get<int64_t>();
  }
  if (v.is_number_float()) {
    double d = v.get<double>();
    if (std::isfinite(d) && d == std::floor(d) && std::fabs(d) < 9.0e15) return static_cast<int64_t>(d);
  }
  fail("{}: field \"{}\" must be an integer, got {}", what, key, dump_for_message(v));
}

bool is_utf8(const std::string& text) {
  try {
    (void)json(text).dump();
    return true;
  } catch (const json::exception&) {
    return false;
  }
}

std::string utf8_for_message(const std::string& text) {
  const std::string quoted = json(text).dump(-1, ' ', false, json::error_handler_t::replace);
  return quoted.substr(1, quoted.size() - 2);  // without the quotes (escapes such as \" stay)
}

uint64_t require_uint(const json& obj, const char* key, const std::string& what) {
  const auto& v = require_field(obj, key, what);
  if (v.is_number_unsigned()) return v.get<uint64_t>();
  const int64_t i = require_int(obj, key, what);  // a float with an integral value, or a negative integer
  if (i < 0) fail("{}: field \"{}\" must be a non-negative integer, got {}", what, key, i);
  return static_cast<uint64_t>(i);
}

bool require_bool(const json& obj, const char* key, const std::string& what) {
  const auto& v = require_field(obj, key, what);
  if (!v.is_boolean()) fail("{}: field \"{}\" must be true or false, got {}", what, key, dump_for_message(v));
  return v.get<bool>();
}

double get_number(const json& obj, const char* key, double def, const std::string& what) {
  return obj.contains(key) ? require_number(obj, key, what) : def;
}
int64_t get_int(const json& obj, const char* key, int64_t def, const std::string& what) {
  return obj.contains(key) ? require_int(obj, key, what) : def;
}
bool get_bool(const json& obj, const char* key, bool def, const std::string& what) {
  return obj.contains(key) ? require_bool(obj, key, what) : def;
}
std::string get_string(const json& obj, const char* key, const std::string& def, const std::string& what) {
  return obj.contains(key) ? require_string(obj, key, what) : def;
}

}  // namespace airalign::io
