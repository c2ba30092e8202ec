#include "airalign/pipeline/inspect.h"

#include <cstdint>
#include <map>
#include <set>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/pi3/layout.h"

namespace airalign::pipeline {
namespace {

bool looks_like_pi3(const io::SafetensorsFile& f) {
  return f.contains("encoder.patch_embed.proj.weight") && f.contains("register_token");
}

// The "pi3" object of the report for a resolved config: its layout's keys and shapes against the file's.
nlohmann::json check_layout(const io::SafetensorsFile& f, const pi3::ConfigReport& report) {
  nlohmann::json pj;
  const auto layout = pi3::checkpoint_layout(report.result.config);
  std::set<std::string> model_keys;
  std::vector<std::string> missing, mismatched, unexpected;
  for (const auto& [k, shape] : layout.tensors) {
    model_keys.insert(k);
    const auto* e = f.find(k);
    if (!e)
      missing.push_back(k);
    else if (e->shape != shape)
      mismatched.push_back(k);
  }
  for (const auto& e : f.tensors())
    if (!model_keys.count(e.name)) unexpected.push_back(e.name);
  pj["config"] = report.result.config.to_json();
  pj["parameters"] = layout.parameters;
  pj["loadable"] = missing.empty() && mismatched.empty() && unexpected.empty();
  pj["missing_keys"] = missing;
  pj["unexpected_keys"] = unexpected;
  pj["mismatched_keys"] = mismatched;
  return pj;
}

}  // namespace

InspectResult inspect_file(const std::string& file, const std::string& config) {
  InspectResult r;
  r.file = io::SafetensorsFile::open(file);  // full validation; throws with the rule broken
  const auto& f = *r.file;
  auto& j = r.report;
  j["file"] = file;
  j["valid"] = true;
  j["file_size"] = f.file_size();
  j["header_bytes"] = f.header().header_len;
  j["metadata"] = f.metadata();
  std::map<std::string, uint64_t> by_dtype;
  uint64_t total = 0;
  r.tensors = nlohmann::json::array();
  for (const auto& e : f.tensors()) {
    by_dtype[e.dtype] += e.numel;
    total += e.numel;
    r.tensors.push_back({{"name", e.name}, {"dtype", e.dtype}, {"shape", e.shape}});
  }
  j["tensor_count"] = f.tensors().size();
  j["elements"] = total;
  j["elements_by_dtype"] = by_dtype;
  if (!looks_like_pi3(f) && config.empty()) return r;
  try {
    r.config = pi3::describe_config(config, f);
    const auto& report = r.config;
    nlohmann::json pj;
    if (report.resolved) {
      pj = check_layout(f, report);  // from the config alone: no model is built and libtorch is not loaded
    } else {
      pj["loadable"] = false;
      pj["needs_config"] = report.unknown;
      pj["problem"] = report.problem;
    }
    pj["config_source"] = report.resolved ? nlohmann::json(report.result.source) : nlohmann::json(nullptr);
    pj["runnable_without_config"] = report.resolved && config.empty();
    pj["config_origins"] = report.origins;
    pj["full_pi3_layout"] = pi3::has_published_layout(f);
    j["pi3"] = pj;
  } catch (const std::exception& e) {
    r.pi3_error = describe_exception(e);
    j["pi3"] = {{"error", r.pi3_error}};
  }
  return r;
}

}  // namespace airalign::pipeline
