#include "airalign/pipeline/store_tools.h"

#include <fmt/format.h>

#include <utility>

namespace airalign::pipeline {

nlohmann::json StoreCheckReport::json() const {
  return {{"store", store},
          {"complete", complete()},
          {"shards_planned", check.shards_planned},
          {"shards_complete", check.shards_complete},
          {"pairs_planned", check.pairs_planned},
          {"pairs_present", check.pairs_present},
          {"pairs_skipped", check.pairs_skipped},
          {"problems", check.problems}};
}

std::string StoreCheckReport::text() const {
  std::string s = fmt::format("{}: {}/{} shards complete, {} of {} pairs present, {} skipped (bad images)\n", store,
                              check.shards_complete, check.shards_planned, check.pairs_present, check.pairs_planned,
                              check.pairs_skipped);
  for (const auto& p : check.problems) s += "  problem: " + p + "\n";
  s += complete() ? "store is complete and consistent\n" : "store is NOT complete\n";
  return s;
}

StoreCheckReport check_features(const std::string& store) {
  return {store, features::check_store(store)};
}

StoreReader::StoreReader(std::string store) : dir_(std::move(store)), spec_(features::read_manifest(dir_)) {}

FeatureRows StoreReader::all() const {
  auto t = features::load_store(dir_, spec_);
  return {t.pair_index, t.f_cam, t.f_pts, t.heading, t.range};
}

FeatureRows StoreReader::shard(const std::string& name) const {
  auto d = features::read_shard(dir_, spec_, name);
  return {d.pair_index, d.f_cam, d.f_pts, d.heading, d.range};
}

std::vector<std::string> StoreReader::shard_names() const {
  std::vector<std::string> out;
  for (const auto& p : spec_.shards) out.push_back(p.name);
  return out;
}

}  // namespace airalign::pipeline
