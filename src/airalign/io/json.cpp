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

struct DepthError {
  int depth;
};
struct DuplicateKey {
  std::string key;
};
}  // namespace

json parse_json_strict(std::string_view text, const std::string& what, JsonLimits limits) {
  // One set of seen keys per open object; the callback sees every key before its value.
  std::vector<std::unordered_set<std::string>> seen;
  std::vector<bool> is_object;  // stack of open containers
  auto cb = [&](int depth, json::parse_event_t ev, json& parsed) -> bool {
    switch (ev) {
      case json::parse_event_t::object_start:
      case json::parse_event_t::array_start:
        if (depth + 1 > limits.max_depth) throw DepthError{depth + 1};
        is_object.push_back(ev == json::parse_event_t::object_start);
        if (ev == json::parse_event_t::object_start) seen.emplace_back();
        break;
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        if (!is_object.empty()) {
          if (is_object.back()) seen.pop_back();
          is_object.pop_back();
        }
        break;
      case json::parse_event_t::key: {
        auto k = parsed.get<std::string>();
        if (!seen.empty() && !seen.back().insert(k).second) throw DuplicateKey{k};
        break;
      }
      default:
        break;
    }
    return true;
  };
  try {
    return json::parse(text.begin(), text.end(), cb, /*allow_exceptions=*/true, /*ignore_comments=*/false);
  } catch (const DepthError& e) {
    fail("{}: invalid JSON: nesting deeper than {} levels", what, limits.max_depth);
  } catch (const DuplicateKey& e) {
    fail("{}: invalid JSON: duplicate key \"{}\"", what, e.key);
  } catch (const json::out_of_range& e) {
    // 406: a number that overflows a double (1e999)
    fail("{}: invalid JSON: {}", what, e.what());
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
