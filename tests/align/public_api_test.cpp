// The public API (include/airalign/) against the controllers it binds: its defaults are theirs, its typed choices
// read and print the CLI's spellings, and train / predict / the store reader give what the controllers and the
// store's own reader give on the same input.
#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include <string>

#include "airalign/airalign.h"
#include "airalign/align/config.h"
#include "airalign/features/store.h"
#include "airalign/io/json.h"
#include "airalign/pipeline/aligner.h"
#include "airalign/pipeline/extract.h"
#include "airalign/pipeline/predict.h"
#include "airalign/pipeline/train.h"
#include "synthetic_store.h"
#include "test_util.h"

namespace airalign {
namespace {

TEST(PublicApi, DefaultsAreTheControllers) {
  const ExtractOptions e;
  const pipeline::ExtractOptions ie;
  EXPECT_EQ(e.split, ie.split);
  EXPECT_EQ(e.image_size, ie.image_size);
  EXPECT_EQ(e.resize, ie.resize);
  EXPECT_EQ(e.dtype, ie.dtype);
  EXPECT_EQ(e.store_dtype, ie.store_dtype);
  EXPECT_EQ(e.device, ie.device);
  EXPECT_EQ(e.batch, ie.batch);
  EXPECT_EQ(e.shard, ie.shard);
  EXPECT_EQ(e.pairs_per_scene, ie.pairs_per_scene);
  EXPECT_EQ(e.subsample == ExtractOptions::Subsample::Uniform, ie.subsample == data::SubsampleMode::Uniform);
  EXPECT_EQ(e.seed, ie.seed);
  EXPECT_EQ(e.on_bad_image == ExtractOptions::OnBadImage::Error,
            ie.on_bad_image == pipeline::ExtractOptions::OnBadImage::Error);
  EXPECT_EQ(e.shard_pairs, ie.shard_pairs);
  EXPECT_EQ(e.loader_threads, ie.loader_threads);
  EXPECT_EQ(e.overlap, ie.overlap);
  EXPECT_EQ(e.verify_weights, ie.verify_weights);

  const PredictOptions p;
  const pipeline::PredictOptions ip;
  EXPECT_EQ(p.snap == PredictOptions::Snap::Off, ip.snap == pipeline::PredictOptions::Snap::Off);
  EXPECT_EQ(p.snap_sigma_heading_deg, ip.snap_options.sigma_heading_deg);
  EXPECT_EQ(p.snap_sigma_range_m, ip.snap_options.sigma_range_m);
  EXPECT_EQ(p.device, ip.device);
  EXPECT_EQ(p.batch, ip.batch);

  const AlignerOptions a;
  const pipeline::AlignerOptions ia;
  EXPECT_EQ(a.device, ia.device);
  EXPECT_EQ(a.dtype, ia.dtype);
  EXPECT_EQ(a.verify_weights, ia.verify_weights);
}

TEST(PublicApi, TypedChoicesReadAndPrintTheCliSpellings) {
  for (const char* d : {"cpu", "cuda", "cuda:0", "cuda:12"}) EXPECT_EQ(Device::parse(d).str(), d);
  EXPECT_EQ(Device::parse("cuda:3"), Device::cuda(3));
  EXPECT_NE(Device::parse("cuda"), Device::cuda(0));
  for (const char* bad : {"", "gpu", "cuda:", "cuda:x", "cuda:-1", "CPU", "cuda:1:2"}) {
    SCOPED_TRACE(bad);
    test::expect_error([&] { Device::parse(bad); },
                       std::string("device \"") + bad + "\": expected cpu, cuda or cuda:N");
  }
  for (auto d : {ComputeDtype::Auto, ComputeDtype::F32, ComputeDtype::BF16, ComputeDtype::F16, ComputeDtype::F64})
    EXPECT_EQ(parse_compute_dtype(to_string(d)), d);
  EXPECT_EQ(parse_compute_dtype("bfloat16"), ComputeDtype::BF16);
  EXPECT_THROW(parse_compute_dtype("f8"), UsageError);
  for (auto d : {StoreDtype::F16, StoreDtype::F32}) EXPECT_EQ(parse_store_dtype(to_string(d)), d);
  EXPECT_THROW(parse_store_dtype("bf16"), UsageError);  // extract refuses it too
  for (auto r : {Resize::Area, Resize::BicubicAA}) EXPECT_EQ(parse_resize(to_string(r)), r);
  EXPECT_THROW(parse_resize("nearest"), UsageError);
  for (auto s : {Split::Train, Split::Test}) EXPECT_EQ(parse_split(to_string(s)), s);
  test::expect_error([] { parse_split("val"); }, "unknown split \"val\" (expected train or test)");
  // What a file records ran in a concrete dtype: "auto" is a choice, not a record.
  EXPECT_EQ(parse_recorded_dtype("bf16"), ComputeDtype::BF16);
  test::expect_error([] { parse_recorded_dtype("auto"); }, "dtype \"auto\": a recorded dtype is the one that ran");
}

test::SynthOptions small_store() {
  test::SynthOptions o;
  o.scenes = 4;
  o.pairs_per_scene = 60;
  o.self_per_scene = 2;
  return o;
}

TEST(PublicApi, StoreReaderGivesWhatTheStoreHolds) {
  test::TempDir tmp;
  const std::string dir = tmp.str("store");
  test::write_synth_store(dir, small_store());
  const features::StoreSpec spec = features::read_manifest(dir);
  const StoreInfo info = read_store_info(dir);
  EXPECT_EQ(to_string(info.split), spec.split);
  EXPECT_EQ(to_string(info.resize), spec.resize_method);
  EXPECT_EQ(to_string(info.compute_dtype), spec.compute_dtype);
  EXPECT_EQ(info.cam_dim, spec.cam_dim);
  EXPECT_EQ(info.pts_dim, spec.pts_dim);
  EXPECT_EQ(to_string(info.store_dtype), spec.store_dtype);
  EXPECT_EQ(info.labels, spec.labels);
  EXPECT_EQ(info.pairs, spec.pairs.size());
  EXPECT_EQ(info.shards, spec.shards.size());
  EXPECT_EQ(info.fingerprint, spec.fingerprint());
  const auto pairs = read_store_pairs(dir);
  ASSERT_EQ(pairs.size(), spec.pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i) {
    EXPECT_EQ(pairs[i].pair_index, spec.pairs[i].pair_index);
    EXPECT_EQ(pairs[i].image_a, spec.pairs[i].image_a);
    EXPECT_EQ(pairs[i].image_b, spec.pairs[i].image_b);
  }
  const auto labels = read_store_labels(dir);
  const auto ref = features::load_store_labels(dir);
  EXPECT_EQ(labels.pair_index, ref.pair_index);
  EXPECT_EQ(labels.heading_deg, ref.heading);
  EXPECT_EQ(labels.range_m, ref.range);

  const StoreFeatures f = read_store_features(dir);
  const features::FeatureTable t = features::load_store(dir);
  const at::Tensor order = at::argsort(t.pair_index);
  const at::Tensor cam = t.f_cam.index_select(0, order).to(at::kFloat).contiguous();
  const at::Tensor pts = t.f_pts.index_select(0, order).to(at::kFloat).contiguous();
  ASSERT_EQ(f.cam.size(), static_cast<size_t>(cam.numel()));
  ASSERT_EQ(f.pts.size(), static_cast<size_t>(pts.numel()));
  EXPECT_TRUE(std::equal(f.cam.begin(), f.cam.end(), cam.data_ptr<float>()));
  EXPECT_TRUE(std::equal(f.pts.begin(), f.pts.end(), pts.data_ptr<float>()));
  for (size_t i = 1; i < f.pair_index.size(); ++i) ASSERT_LT(f.pair_index[i - 1], f.pair_index[i]);
  EXPECT_EQ(f.heading_deg.size(), f.pair_index.size());
  test::expect_error([&] { read_store_info(tmp.str("nothing")); }, tmp.str("nothing"));
}

TEST(PublicApi, TrainAndPredictEqualTheControllers) {
  test::TempDir tmp;
  const std::string store = tmp.str("store");
  test::write_synth_store(store, small_store());

  TrainOptions t;
  t.features = store;
  t.out = tmp.str("run_public");
  t.set = {"standardize=true"};
  t.folds = 3;
  t.epochs = 3;
  t.batch = 64;
  t.hidden = 16;
  t.seed = 4;
  const TrainSummary s = train(t);

  align::TrainConfig cfg;
  for (const char* kv : {"standardize=true", "folds=3", "epochs=3", "batch=64", "hidden=16", "seed=4"}) cfg.set(kv);
  const auto ref = pipeline::train_from_store(store, tmp.str("run_internal"), cfg);
  ASSERT_EQ(s.folds.size(), 3u);
  EXPECT_EQ(s.cv_score, ref.cv_score);
  EXPECT_EQ(s.mean_fold_score, ref.mean_fold_score);
  for (size_t k = 0; k < s.folds.size(); ++k) {
    EXPECT_EQ(s.folds[k].best_epoch, ref.folds[k].best_epoch);
    EXPECT_EQ(s.folds[k].score, ref.folds[k].score);
  }
  EXPECT_EQ(test::slurp(tmp.path() / "run_public" / "config.json"),
            test::slurp(tmp.path() / "run_internal" / "config.json"));

  PredictOptions p;
  p.features = store;
  p.model = tmp.str("run_public");
  p.out = tmp.str("pred_public");
  const PredictSummary ps = predict(p);
  pipeline::PredictOptions ip;
  ip.features = store;
  ip.model = tmp.str("run_public");
  ip.out = tmp.str("pred_internal");
  const auto ir = pipeline::run_predict(ip);
  EXPECT_EQ(ps.rows, ir.rows);
  EXPECT_EQ(ps.score, ir.score);
  EXPECT_EQ(test::slurp(tmp.path() / "pred_public" / "predictions.csv"),
            test::slurp(tmp.path() / "pred_internal" / "predictions.csv"));
  // The snap with given sigmas, as `predict --snap pairuav --snap-sigma-heading 3 --snap-sigma-range 0.5`.
  p.snap = PredictOptions::Snap::PairUAV;
  p.snap_sigma_heading_deg = 3;
  p.snap_sigma_range_m = 0.5;
  p.out = tmp.str("snap_public");
  predict(p);
  ip.snap = pipeline::PredictOptions::Snap::PairUAV;
  ip.snap_options.sigma_heading_deg = 3;
  ip.snap_options.sigma_range_m = 0.5;
  ip.out = tmp.str("snap_internal");
  pipeline::run_predict(ip);
  EXPECT_EQ(test::slurp(tmp.path() / "snap_public" / "predictions.csv"),
            test::slurp(tmp.path() / "snap_internal" / "predictions.csv"));
  const auto rec = io::read_json_file((tmp.path() / "snap_public" / "predict.json").string());
  EXPECT_EQ(rec["snap_sigma"]["heading_deg"].get<double>(), 3.0) << rec.dump();
  EXPECT_EQ(rec["snap_sigma"]["range_m"].get<double>(), 0.5) << rec.dump();

  // Bad options are refused before RUN exists, with the config's own message (what `train --folds 1` says).
  TrainOptions bad = t;
  bad.out = tmp.str("run_bad");
  bad.folds = 1;
  test::expect_error([&] { train(bad); }, "folds 1: field \"folds\" must be at least 2");
  EXPECT_FALSE(std::filesystem::exists(tmp.path() / "run_bad"));
}

}  // namespace
}  // namespace airalign
