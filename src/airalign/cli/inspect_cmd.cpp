// airalign inspect: validate a safetensors file, list its tensors and describe a pi3 checkpoint. Needs no model and
// no libtorch (the front binary serves it, cli/main_front.cpp), so it answers at once on any file.
#include <fmt/format.h>

#include <cstdint>
#include <iostream>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "airalign/cli/command.h"
#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors_file.h"
#include "airalign/pi3/config.h"
#include "airalign/pi3/config_resolve.h"
#include "airalign/pi3/layout.h"

namespace airalign::cli {
namespace {

bool looks_like_pi3(const io::SafetensorsFile& f) {
  return f.contains("encoder.patch_embed.proj.weight") && f.contains("register_token");
}

}  // namespace

void setup_inspect(CLI::App& app) {
  auto* c = app.add_subcommand("inspect", "Validate a safetensors file; list its tensors; describe a pi3 checkpoint");
  auto file = std::make_shared<std::string>();
  auto json_out = std::make_shared<bool>(false);
  auto limit = std::make_shared<int64_t>(-1);
  c->add_option("file", *file, "a .safetensors file")->required();
  c->add_flag("--json", *json_out, "print one JSON object");
  c->add_option("--limit", *limit, "list at most this many tensors (-1: all)");
  auto config = std::make_shared<std::string>();
  c->add_option("--config", *config, "check this pi3 config JSON against the file (default: the file's own, if any)");
  c->callback([=] {
    auto f = io::SafetensorsFile::open(*file);  // full validation; throws with the rule broken
    io::json j;
    j["file"] = *file;
    j["valid"] = true;
    j["file_size"] = f->file_size();
    j["header_bytes"] = f->header().header_len;
    j["metadata"] = f->metadata();
    std::map<std::string, uint64_t> by_dtype;
    uint64_t total = 0;
    io::json list = io::json::array();
    for (const auto& e : f->tensors()) {
      by_dtype[e.dtype] += e.numel;
      total += e.numel;
      list.push_back({{"name", e.name}, {"dtype", e.dtype}, {"shape", e.shape}});
    }
    j["tensor_count"] = f->tensors().size();
    j["elements"] = total;
    j["elements_by_dtype"] = by_dtype;
    std::string pi3_error;
    pi3::ConfigReport report;
    if (looks_like_pi3(*f) || !config->empty()) {
      try {
        report = pi3::describe_config(*config, *f);
        io::json pj;
        pj["config_source"] = report.resolved ? io::json(report.result.source) : io::json(nullptr);
        pj["runnable_without_config"] = report.resolved && config->empty();
        pj["config_origins"] = report.origins;
        pj["full_pi3_layout"] = pi3::has_published_layout(*f);
        if (report.resolved) {
          // The layout comes from the config alone (pi3/layout.h): no model is built and libtorch is not loaded.
          const auto layout = pi3::checkpoint_layout(report.result.config);
          std::set<std::string> model_keys;
          std::vector<std::string> missing, mismatched, unexpected;
          for (const auto& [k, shape] : layout.tensors) {
            model_keys.insert(k);
            const auto* e = f->find(k);
            if (!e)
              missing.push_back(k);
            else if (e->shape != shape)
              mismatched.push_back(k);
          }
          for (const auto& e : f->tensors())
            if (!model_keys.count(e.name)) unexpected.push_back(e.name);
          pj["config"] = report.result.config.to_json();
          pj["parameters"] = layout.parameters;
          pj["loadable"] = missing.empty() && mismatched.empty() && unexpected.empty();
          pj["missing_keys"] = missing;
          pj["unexpected_keys"] = unexpected;
          pj["mismatched_keys"] = mismatched;
        } else {
          pj["loadable"] = false;
          pj["needs_config"] = report.unknown;
          pj["problem"] = report.problem;
        }
        j["pi3"] = pj;
      } catch (const std::exception& e) {
        pi3_error = describe_exception(e);
        j["pi3"] = {{"error", pi3_error}};
      }
    }
    if (*json_out) {
      j["tensors"] = list;
      std::cout << j.dump(1) << "\n";
      return;
    }
    std::cout << fmt::format("{}: valid safetensors, {} bytes, header {} bytes, {} tensors, {} elements\n", *file,
                             f->file_size(), f->header().header_len, f->tensors().size(), total);
    for (const auto& [d, n] : by_dtype) std::cout << fmt::format("  {:>5}: {} elements\n", d, n);
    if (!f->metadata().empty()) {
      std::cout << "metadata:\n";
      for (const auto& [k, v] : f->metadata())
        std::cout << fmt::format("  {} = {}\n", k, v.size() > 100 ? v.substr(0, 97) + "..." : v);
    }
    std::cout << "tensors:\n";
    int64_t shown = 0;
    for (const auto& e : f->tensors()) {
      if (*limit >= 0 && shown++ >= *limit) {
        std::cout << fmt::format("  ... {} more\n", f->tensors().size() - static_cast<size_t>(*limit));
        break;
      }
      std::cout << fmt::format("  {:<60} {:>5} {}\n", e.name, e.dtype, io::format_shape(e.shape));
    }
    if (j.contains("pi3")) {
      const auto& p = j["pi3"];
      if (p.contains("error")) {
        std::cout << "pi3: looks like a pi3 checkpoint but no config fits it: " << pi3_error << "\n";
      } else if (!report.resolved) {
        std::cout << "pi3 checkpoint: CANNOT RUN WITHOUT A CONFIG. " << report.problem << "\n";
        std::cout << "  values its shapes fix:\n";
        for (const auto& [k, o] : report.origins.items())
          if (o["source"] != "unknown")
            std::cout << fmt::format("    {} = {} ({})\n", k, o["value"].dump(), o["source"].get<std::string>());
      } else {
        std::cout << fmt::format("pi3 checkpoint: {} parameters; config from {}\n", p["parameters"].get<int64_t>(),
                                 report.result.source);
        std::cout << fmt::format("  loadable with that config: {}; full published pi3 layout: {}\n",
                                 p["loadable"].get<bool>() ? "yes" : "no",
                                 p["full_pi3_layout"].get<bool>() ? "yes" : "no");
        std::cout << "  config values (source; * = confirmed by the checkpoint's shapes or buffers):\n";
        for (const auto& [k, o] : report.origins.items())
          std::cout << fmt::format("    {:<36} {:<24} {}{}\n", k, o["value"].dump(), o["source"].get<std::string>(),
                                   o["checked"].get<bool>() ? " *" : "");
      }
    }
  });
}

}  // namespace airalign::cli
