// Strict JSON for files that come from outside (checkpoint headers, label files, configs): one value, no
// duplicate keys (nlohmann-json would keep the last one silently), bounded nesting, valid UTF-8, no NaN/Infinity,
// no numbers that overflow a double, nothing after the value but whitespace.
#pragma once

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <string_view>

namespace airalign::io {

using nlohmann::json;

struct JsonLimits {
  int max_depth = 64;
};

// Parses `text`; on any failure throws airalign::Error "<what>: <reason>" (what = usually the file name).
json parse_json_strict(std::string_view text, const std::string& what, JsonLimits limits = {});

// Reads and parses a whole file strictly.
json read_json_file(const std::string& path, JsonLimits limits = {});

// Typed field access with errors that name the file and the field.
const json& require_field(const json& obj, const char* key, const std::string& what);
double require_number(const json& obj, const char* key, const std::string& what);
std::string require_string(const json& obj, const char* key, const std::string& what);
int64_t require_int(const json& obj, const char* key, const std::string& what);
// Whether `text` is valid UTF-8 (what a JSON record can hold), and the text with its bad bytes as U+FFFD (for
// messages).
bool is_utf8(const std::string& text);
std::string utf8_for_message(const std::string& text);
// A non-negative integer up to 2^64 - 1 (a seed: written as uint64, it must read back as one).
uint64_t require_uint(const json& obj, const char* key, const std::string& what);
bool require_bool(const json& obj, const char* key, const std::string& what);

// A field holding one of a typed choice's canonical text forms (airalign/types.h: `parse` and its to_string), as
// airalign writes it; a synonym, a misspelling or what `parse` refuses fails naming the file and the field.
[[noreturn]] void choice_fail(const std::string& what, const char* key, const std::string& text);
template <class Parse>
auto require_choice(const json& obj, const char* key, const std::string& what, Parse parse) {
  const std::string text = require_string(obj, key, what);
  std::optional<decltype(parse(text))> value;
  try {
    value = parse(text);
  } catch (const std::exception&) {
  }
  if (!value || to_string(*value) != text) choice_fail(what, key, text);
  return *value;
}

// Optional fields: default when absent, error when present with the wrong type.
double get_number(const json& obj, const char* key, double def, const std::string& what);
int64_t get_int(const json& obj, const char* key, int64_t def, const std::string& what);
bool get_bool(const json& obj, const char* key, bool def, const std::string& what);
std::string get_string(const json& obj, const char* key, const std::string& def, const std::string& what);

}  // namespace airalign::io
