#include "airalign/pipeline/data_tree.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/image.h"

namespace airalign::pipeline {

using data::Split;

std::optional<Split> parse_split_choice(const std::string& text) {
  if (text == "train") return Split::Train;
  if (text == "test") return Split::Test;
  if (text != "both") usage_fail("--split must be train, test or both, got \"{}\"", text);
  return std::nullopt;
}

std::vector<Split> splits_of(const std::string& root, std::optional<Split> choice) {
  if (choice) return {*choice};
  std::vector<Split> v;
  for (Split s : {Split::Train, Split::Test})
    if (fs::is_directory(fs::path(root) / data::split_name(s))) v.push_back(s);
  if (v.empty()) fail("{}: neither train/ nor test/ found (is this the PairUAV root?)", root);
  return v;
}

void DataCheckOptions::validate() const {
  if (frames < 1) usage_fail("--frames must be at least 1");
  if (max_problems < 0) usage_fail("--max-problems must be >= 0");
}

DataCheckResult check_tree(const DataCheckOptions& o) {
  o.validate();
  data::CheckOptions opts;
  opts.frames = o.frames;
  opts.index.cache = o.use_cache ? data::CacheMode::Auto : data::CacheMode::Off;
  opts.index.threads = o.threads;
  if (o.decode) {
    if (!io::image_support_built())
      spdlog::warn("data check --decode: built without OpenCV, this airalign decodes binary PNM images only");
    opts.decode = [](const std::string& path) { io::probe_image(path); };
  }
  DataCheckResult r;
  for (Split s : splits_of(o.root, o.split)) {
    r.splits.push_back(data::check_split(o.root, s, opts));
    r.errors += r.splits.back().errors();
    r.warnings += r.splits.back().warnings();
  }
  return r;
}

void DataIndexOptions::validate() const {
  if (index.pairs_per_scene < 0) usage_fail("--pairs-per-scene must be >= 0");
}

namespace {

void write_pairs_tsv(const std::string& path, const data::PairIndex& index) {
  AtomicFile f(path);
  auto& o = f.stream();
  o << "index\tscene\tjson_path\timage_a\timage_b\theading_num\trange_num\n";
  for (const auto& p : index.pairs) {
    for (const std::string* v : {&p.scene, &p.json_path})
      if (v->find_first_of("\t\n\r") != std::string::npos)
        fail("{}: a tab or newline in \"{}\" cannot be written as TSV", path, *v);
    o << p.index << '\t' << p.scene << '\t' << p.json_path << '\t' << p.image_a << '\t' << p.image_b << '\t';
    if (p.has_label)
      o << fmt::format("{}\t{}", p.heading, p.range);  // shortest round-trip form
    else
      o << '\t';
    o << '\n';
  }
  f.commit();
}

}  // namespace

std::vector<SplitIndex> index_tree(const DataIndexOptions& o) {
  o.validate();
  const auto splits = splits_of(o.root, o.split);
  if (!o.pairs_tsv.empty() && splits.size() != 1) usage_fail("--pairs-tsv needs one split (--split train|test)");
  std::vector<SplitIndex> out;
  for (Split s : splits) {
    SplitIndex si;
    si.index = data::load_pair_index(o.root, s, o.index);
    si.images = static_cast<int64_t>(si.index.images().size());
    si.labelled =
        std::count_if(si.index.pairs.begin(), si.index.pairs.end(), [](const data::Pair& p) { return p.has_label; });
    if (!o.pairs_tsv.empty()) write_pairs_tsv(o.pairs_tsv, si.index);
    out.push_back(std::move(si));
  }
  return out;
}

}  // namespace airalign::pipeline
