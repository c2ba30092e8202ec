// airalign inspect: validate a safetensors file, list its tensors and describe a pi3 checkpoint (the controller:
// pipeline/inspect.h; this file prints its result). Needs no model and no libtorch (the front binary serves it,
// cli/main_front.cpp), so it answers at once on any file.
#include <fmt/format.h>

#include <cstdint>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "airalign/cli/command.h"
#include "airalign/io/json.h"
#include "airalign/pipeline/inspect.h"

namespace airalign::cli {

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
    const auto r = pipeline::inspect_file(*file, *config);
    const auto& f = r.file;
    const auto& report = r.config;
    const auto& pi3_error = r.pi3_error;
    io::json j = r.report;
    const auto total = j["elements"].get<uint64_t>();
    const auto by_dtype = j["elements_by_dtype"].get<std::map<std::string, uint64_t>>();
    if (*json_out) {
      j["tensors"] = r.tensors;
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
