// airalign inspect: validate a safetensors file, list its tensors and describe a pi3 checkpoint. Needs no model and
// no libtorch (the front binary serves it, cli/front_main.cpp), so it answers at once on any file.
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
#include "airalign/pi3/layout.h"

namespace airalign::cli {
namespace {

bool looks_like_pi3(const io::SafetensorsFile& f) {
  return f.contains("encoder.patch_embed.proj.weight") && f.contains("register_token");
}

void setup_inspect(CLI::App& app) {
  auto* c = app.add_subcommand("inspect", "Validate a safetensors file; list its tensors; describe a pi3 checkpoint");
  auto file = std::make_shared<std::string>();
  auto json_out = std::make_shared<bool>(false);
  auto limit = std::make_shared<int64_t>(-1);
  c->add_option("file", *file, "a .safetensors file")->required();
  c->add_flag("--json", *json_out, "print one JSON object");
  c->add_option("--limit", *limit, "list at most this many tensors (-1: all)");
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
    if (looks_like_pi3(*f)) {
      try {
        auto rc = pi3::infer_config(*f);
        const auto layout = pi3::checkpoint_layout(rc.config);
        std::set<std::string> model_keys;
        std::vector<std::string> missing, mismatched;
        for (const auto& [k, shape] : layout.tensors) {
          model_keys.insert(k);
          const auto* e = f->find(k);
          if (!e)
            missing.push_back(k);
          else if (e->shape != shape)
            mismatched.push_back(k);
        }
        std::vector<std::string> unexpected;
        for (const auto& e : f->tensors())
          if (!model_keys.count(e.name)) unexpected.push_back(e.name);
        const bool loadable = missing.empty() && mismatched.empty() && unexpected.empty();
        // The layout comes from the config alone (pi3/layout.h): no model is built and libtorch is not loaded.
        const auto full = pi3::checkpoint_layout(pi3::Pi3Config::full());
        bool is_full = full.tensors.size() == f->tensors().size();
        for (const auto& [k, shape] : full.tensors) {
          const auto* e = f->find(k);
          if (!e || e->shape != shape) is_full = false;
        }
        j["pi3"] = {{"config", rc.config.to_json()},   {"config_source", rc.source},    {"config_notes", rc.notes},
                    {"parameters", layout.parameters}, {"loadable", loadable},          {"missing_keys", missing},
                    {"unexpected_keys", unexpected},   {"mismatched_keys", mismatched}, {"full_pi3_layout", is_full}};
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
      } else {
        std::cout << fmt::format(
            "pi3 checkpoint: {} parameters; config {}{}\n", p["parameters"].get<int64_t>(),
            p["config_source"].get<std::string>(),
            p["config_notes"].get<std::string>().empty() ? "" : " (" + p["config_notes"].get<std::string>() + ")");
        std::cout << fmt::format("  loadable with that config: {}; full published pi3 layout: {}\n",
                                 p["loadable"].get<bool>() ? "yes" : "no",
                                 p["full_pi3_layout"].get<bool>() ? "yes" : "no");
        std::cout << "  config: " << p["config"].dump() << "\n";
      }
    }
  });
}

AIRALIGN_COMMAND(12, "inspect", setup_inspect);

}  // namespace
}  // namespace airalign::cli
