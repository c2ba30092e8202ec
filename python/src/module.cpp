// airalign's Python module (`import airalign`, docs/python.md): nanobind bindings of the library's controllers and
// readers. Tensors cross the boundary through DLPack, without a copy where dtype and device allow: arrays come in
// as nanobind ndarrays (numpy, torch, anything with __dlpack__) and are wrapped with at::from_blob; tensors go out
// as torch tensors that own a reference to the libtorch tensor. Long calls release the GIL; progress goes through
// the process-wide progress hook (common/progress.h), which also checks for Ctrl-C. The Python package
// (python/airalign/__init__.py) adds keyword handling, path conversion, tqdm, and the torch version check.
#include <ATen/ATen.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>
#include <spdlog/spdlog.h>
#include <torch/version.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/progress.h"
#include "airalign/common/runtime.h"
#include "airalign/metric.h"
#include "airalign/pipeline/aligner.h"
#include "airalign/pipeline/evaluate.h"
#include "airalign/pipeline/extract.h"
#include "airalign/pipeline/pi3_runner.h"
#include "airalign/pipeline/predict.h"
#include "airalign/pipeline/store_tools.h"
#include "airalign/pipeline/train.h"

namespace nb = nanobind;
using namespace nb::literals;
using namespace airalign;

namespace {

// ---- exceptions ------------------------------------------------------------------------------------------------

// Ctrl-C seen by the progress hook: unwinds the job, becomes KeyboardInterrupt at the boundary.
struct Interrupted : std::exception {
  const char* what() const noexcept override { return "interrupted"; }
};

// ---- tensors across the boundary -------------------------------------------------------------------------------

c10::ScalarType scalar_of(nb::dlpack::dtype dt, const char* what) {
  using nb::dlpack::dtype_code;
  const auto code = static_cast<dtype_code>(dt.code);
  if (dt.lanes == 1) {
    if (code == dtype_code::Float && dt.bits == 32) return at::kFloat;
    if (code == dtype_code::Float && dt.bits == 64) return at::kDouble;
    if (code == dtype_code::Float && dt.bits == 16) return at::kHalf;
    if (code == dtype_code::Bfloat && dt.bits == 16) return at::kBFloat16;
    if (code == dtype_code::UInt && dt.bits == 8) return at::kByte;
    if (code == dtype_code::Int && dt.bits == 64) return at::kLong;
    if (code == dtype_code::Int && dt.bits == 32) return at::kInt;
  }
  usage_fail("{}: unsupported array dtype (code {}, {} bits)", what, static_cast<int>(dt.code), dt.bits);
}

nb::dlpack::dtype dlpack_of(c10::ScalarType t) {
  using nb::dlpack::dtype_code;
  auto mk = [](dtype_code c, int bits) {
    nb::dlpack::dtype d;
    d.code = static_cast<uint8_t>(c);
    d.bits = static_cast<uint8_t>(bits);
    d.lanes = 1;
    return d;
  };
  switch (t) {
    case at::kFloat:
      return mk(dtype_code::Float, 32);
    case at::kDouble:
      return mk(dtype_code::Float, 64);
    case at::kHalf:
      return mk(dtype_code::Float, 16);
    case at::kBFloat16:
      return mk(dtype_code::Bfloat, 16);
    case at::kByte:
      return mk(dtype_code::UInt, 8);
    case at::kLong:
      return mk(dtype_code::Int, 64);
    case at::kInt:
      return mk(dtype_code::Int, 32);
    case at::kBool:
      return mk(dtype_code::Bool, 8);
    default:
      fail("airalign: cannot hand a {} tensor to Python", c10::toString(t));
  }
}

bool interpreter_finalizing() {
#if PY_VERSION_HEX >= 0x030D0000
  return Py_IsFinalizing() != 0;
#else
  return _Py_IsFinalizing() != 0;
#endif
}

// Arrays the module only reads: read-only ones (np.frombuffer, np.broadcast_to, a read-only memory map) come in too.
using InArray = nb::ndarray<nb::ro>;

// A view of the caller's array (no copy). Without `keep_alive`, valid while the ndarray is alive: used only inside
// the call. With it, the tensor's storage holds a reference to the array (released with the GIL taken), so that a
// result that aliases it (Pi3.prepared) keeps it alive in Python, through every view of it. An array with
// negative strides (numpy's a[..., ::-1], a[::-1]) becomes a view of the same memory with the strides turned positive,
// then flipped along those dimensions: a copy in the caller's order (a tensor cannot hold negative strides, and
// at::from_blob given one aborts the process instead of throwing).
template <typename Array>
at::Tensor as_tensor(const Array& a, const char* what, bool keep_alive = false) {
  std::vector<int64_t> shape(a.ndim()), strides(a.ndim()), reversed;
  auto* base = static_cast<char*>(const_cast<void*>(a.data()));
  const auto item = static_cast<int64_t>(a.itemsize());
  bool empty = false;
  for (size_t i = 0; i < a.ndim(); ++i) {
    shape[i] = static_cast<int64_t>(a.shape(i));
    strides[i] = static_cast<int64_t>(a.stride(i));
    empty = empty || shape[i] == 0;
  }
  for (size_t i = 0; i < a.ndim() && !empty; ++i) {
    if (strides[i] >= 0) continue;
    base += (shape[i] - 1) * strides[i] * item;  // the lowest address along this dimension
    strides[i] = -strides[i];
    reversed.push_back(static_cast<int64_t>(i));
  }
  c10::Device dev = c10::kCPU;
  if (a.device_type() == nb::device::cuda::value)
    dev = c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(a.device_id()));
  else if (a.device_type() != nb::device::cpu::value)
    usage_fail("{}: arrays on device type {} are not supported (cpu or cuda)", what, a.device_type());
  auto opts = at::TensorOptions().dtype(scalar_of(a.dtype(), what)).device(dev);
  if (empty) return at::empty(shape, opts);
  at::Tensor t;
  if (keep_alive) {
    auto held = std::make_unique<Array>(a);  // a reference to the producer's buffer (nanobind's ndarray handle)
    t = at::from_blob(
        base, shape, strides,
        [h = held.get()](void*) {
          // At interpreter shutdown the reference is left: the GIL cannot be taken any more.
          if (!Py_IsInitialized() || interpreter_finalizing()) return;
          nb::gil_scoped_acquire gil;
          delete h;
        },
        opts);
    held.release();  // owned by the storage's deleter from here
  } else {
    t = at::from_blob(base, shape, strides, opts);
  }
  return reversed.empty() ? t : t.flip(reversed);
}

// An array of `Framework` (nb::pytorch, nb::numpy) sharing `t`'s memory: it keeps a reference to the tensor.
template <typename Framework>
nb::object share(const at::Tensor& t_in) {
  auto* held = new at::Tensor(t_in);
  nb::capsule owner(held, [](void* p) noexcept { delete static_cast<at::Tensor*>(p); });
  const at::Tensor& t = *held;
  std::vector<size_t> shape(static_cast<size_t>(t.dim()));
  std::vector<int64_t> strides(static_cast<size_t>(t.dim()));
  for (int64_t i = 0; i < t.dim(); ++i) {
    shape[static_cast<size_t>(i)] = static_cast<size_t>(t.size(i));
    strides[static_cast<size_t>(i)] = t.stride(i);
  }
  const int dev_type = t.is_cuda() ? nb::device::cuda::value : nb::device::cpu::value;
  const int dev_id = t.is_cuda() ? t.device().index() : 0;
  nb::ndarray<Framework> a(t.data_ptr(), shape.size(), shape.data(), owner, strides.data(), dlpack_of(t.scalar_type()),
                           dev_type, dev_id);
  return nb::cast(a, nb::rv_policy::reference);
}

nb::object to_python(const at::Tensor& t) {
  return t.defined() ? share<nb::pytorch>(t) : nb::none();
}

// numpy has no bfloat16: such tensors come out as float32.
nb::object to_numpy(const at::Tensor& t) {
  if (!t.defined()) return nb::none();
  at::Tensor c = t.cpu();
  return share<nb::numpy>(c.scalar_type() == at::kBFloat16 ? c.to(at::kFloat) : c);
}

nb::object out_tensor(const at::Tensor& t, bool as_numpy) {
  return as_numpy ? to_numpy(t) : to_python(t);
}

// ---- progress and Ctrl-C -----------------------------------------------------------------------------------------

// Installs a progress hook on the calling thread (common/progress.h: other Python threads' calls keep theirs) for
// the duration of one long call: it calls `callback(label, done, total, unit, final)`
// (None: nothing) and checks for Ctrl-C, with the GIL held, at most every 50 ms except for final events.
class ProgressScope {
 public:
  explicit ProgressScope(nb::object callback) : cb_(std::move(callback)) {
    const bool quiet = !cb_.is_none();
    prev_ = set_progress_hook([this](const ProgressEvent& e) { on_event(e); }, quiet);
  }
  ~ProgressScope() { set_progress_hook(std::move(prev_), false); }
  ProgressScope(const ProgressScope&) = delete;
  ProgressScope& operator=(const ProgressScope&) = delete;

 private:
  void on_event(const ProgressEvent& e) {
    const auto now = std::chrono::steady_clock::now();
    if (!e.final && now - last_ < std::chrono::milliseconds(50)) return;
    last_ = now;
    nb::gil_scoped_acquire gil;
    if (PyErr_CheckSignals() != 0) {
      PyErr_Clear();  // raised again as KeyboardInterrupt once the job has unwound
      throw Interrupted();
    }
    if (!cb_.is_none()) cb_(e.label, e.done, e.total, e.unit, e.final);  // a Python error propagates as python_error
  }
  nb::object cb_;
  ProgressHook prev_;
  std::chrono::steady_clock::time_point last_{};
};

// ---- π³ ---------------------------------------------------------------------------------------------------------

class PyPi3 {
 public:
  PyPi3(const std::string& weights, const std::string& config, const std::string& device, const std::string& dtype)
      : runner_(run_options(weights, config, device, dtype)) {}
  // [B, N, 3, H, W] or [N, 3, H, W] as the model receives it: the caller's memory when dtype and device allow.
  // `keep_alive`: for a result handed back to Python (see as_tensor).
  template <typename Array>
  at::Tensor prepare(const Array& images, bool keep_alive = false) const {
    return runner_.prepare(as_tensor(images, "images", keep_alive));
  }
  // The caller's memory, uncopied where it can be: the result keeps the caller's array alive (it read freed memory
  // once the array was gone: garbage values, or a segfault).
  nb::object prepared(const nb::ndarray<>& images) const { return to_python(prepare(images, true)); }
  // A read-only array (the overload tried second): never handed back as a writable view of its memory.
  nb::object prepared_ro(const InArray& images) const {
    at::Tensor x = prepare(images, true);
    return to_python(x.data_ptr() == images.data() ? x.clone() : x);
  }

  nb::dict forward(const InArray& images) const {
    at::Tensor x = prepare(images);
    pipeline::Pi3Maps out;
    {
      nb::gil_scoped_release nogil;
      out = runner_.forward(x);
    }
    nb::dict d;
    d["points"] = to_python(out.points);
    d["local_points"] = to_python(out.local_points);
    d["conf"] = to_python(out.conf);
    d["camera_poses"] = to_python(out.camera_poses);
    return d;
  }

  nb::tuple features(const InArray& images) const {
    at::Tensor x = prepare(images);
    pipeline::Pi3PooledFeatures f;
    {
      nb::gil_scoped_release nogil;
      f = runner_.features(x);
    }
    return nb::make_tuple(to_python(f.cam), to_python(f.pts));
  }

  std::string config_json() const { return runner_.config_json().dump(); }
  std::string config_source() const { return runner_.config_source(); }
  std::string device() const { return runner_.device(); }
  std::string dtype() const { return runner_.dtype(); }
  int64_t parameters() const { return runner_.parameters(); }

 private:
  static pipeline::Pi3RunOptions run_options(const std::string& weights, const std::string& config,
                                             const std::string& device, const std::string& dtype) {
    pipeline::Pi3RunOptions o;
    o.weights = weights;
    o.config = config;
    o.device = Device::parse(device);  // the CLI's message for a bad name
    o.dtype = parse_compute_dtype(dtype);
    return o;
  }
  pipeline::Pi3Runner runner_;
};

// ---- the Aligner ------------------------------------------------------------------------------------------------

struct PyAlignResult {
  double heading_deg, range_m, heading_spread_deg, range_std, total_ms;
  bool self_pair;
  std::string timings_json;
};

PyAlignResult to_result(const pipeline::AlignResult& r) {
  return {r.prediction.heading_deg, r.prediction.range_m, r.prediction.heading_spread_deg,
          r.prediction.range_std,   r.total_ms,           r.self_pair,
          r.timings.dump()};
}

class PyAligner {
 public:
  PyAligner(const std::string& weights, const std::string& model, const std::string& config, const std::string& device,
            const std::string& dtype, bool verify_weights) {
    pipeline::AlignerOptions o;
    o.weights = weights;
    o.model = model;
    o.config = config;
    o.device = Device::parse(device);
    if (!dtype.empty()) o.dtype = parse_compute_dtype(dtype);  // empty: the training store's
    o.verify_weights = verify_weights;
    o.validate();
    nb::gil_scoped_release nogil;
    a_ = std::make_unique<pipeline::Aligner>(pipeline::Aligner::load(o));
  }

  PyAlignResult align_paths(const std::string& source, const std::string& target) const {
    nb::gil_scoped_release nogil;
    return to_result(a_->align(source, target));
  }
  PyAlignResult align_frame_path(const std::string& frame) const {
    nb::gil_scoped_release nogil;
    return to_result(a_->align(frame));
  }
  PyAlignResult align_frame_array(const InArray& frame, const std::string& order) const {
    auto [kind, t, view] = image_arg(frame, order);
    nb::gil_scoped_release nogil;
    return to_result(kind == 0 ? a_->align(view) : a_->align(t));
  }
  std::string set_target_path(const std::string& path) {
    nb::gil_scoped_release nogil;
    return a_->set_target(path).dump();
  }
  std::string set_target_array(const InArray& image, const std::string& order) {
    auto [kind, t, view] = image_arg(image, order);
    nb::gil_scoped_release nogil;
    return (kind == 0 ? a_->set_target(view) : a_->set_target(t)).dump();
  }
  bool has_target() const { return a_->has_target(); }
  std::string provenance() const { return a_->provenance().dump(); }
  std::string load_timings() const { return a_->load_timings().dump(); }
  size_t models() const { return a_->models(); }

 private:
  // An 8-bit [H, W, 3] buffer (kind 0, a PixelView over the caller's memory) or a float [3, H, W] image (kind 1).
  static std::tuple<int, at::Tensor, io::PixelView> image_arg(const InArray& a, const std::string& order) {
    at::Tensor t = as_tensor(a, "image");
    if (t.scalar_type() == at::kByte) {
      if (t.dim() != 3 || t.size(2) != 3 || !t.is_cpu())
        usage_fail("image: an 8-bit image must be a CPU array [H, W, 3], got {} on {}", c10::str(t.sizes()),
                   t.device().str());
      // Rows of packed pixels are read in place (any row stride); other layouts (a[::2, ::2], the first three
      // channels of a [H, W, 4] array) are copied into packed rows first.
      if (t.stride(2) != 1 || t.stride(1) != 3) t = t.contiguous();
      io::PixelView v;
      v.data = t.data_ptr<uint8_t>();
      v.height = t.size(0);
      v.width = t.size(1);
      v.stride = t.stride(0);
      if (order == "rgb")
        v.order = io::ChannelOrder::RGB;
      else if (order == "bgr")
        v.order = io::ChannelOrder::BGR;
      else
        usage_fail("order must be \"rgb\" or \"bgr\", got \"{}\"", order);
      return {0, t, v};
    }
    if (!at::isFloatingType(t.scalar_type()) || t.dim() != 3 || t.size(0) != 3)
      usage_fail("image: expected an 8-bit [H, W, 3] array or a float [3, H, W] RGB image in [0, 1], got {} {}",
                 c10::toString(t.scalar_type()), c10::str(t.sizes()));
    return {1, t, io::PixelView{}};
  }
  std::unique_ptr<pipeline::Aligner> a_;
};

// ---- the feature store ------------------------------------------------------------------------------------------

nb::dict table_dict(const at::Tensor& pair_index, const at::Tensor& f_cam, const at::Tensor& f_pts,
                    const at::Tensor& heading, const at::Tensor& range, bool as_numpy) {
  nb::dict d;
  d["pair_index"] = out_tensor(pair_index, as_numpy);
  d["f_cam"] = out_tensor(f_cam, as_numpy);
  d["f_pts"] = out_tensor(f_pts, as_numpy);
  d["heading"] = out_tensor(heading, as_numpy);
  d["range"] = out_tensor(range, as_numpy);
  return d;
}

// A store opened once: its manifest (and pairs.tsv) read and validated at construction, kept for the shards.
class PyFeatureStore {
 public:
  explicit PyFeatureStore(const std::string& dir) : reader_(open(dir)) {}
  nb::dict features(bool as_numpy) const {
    pipeline::FeatureRows t;
    {
      nb::gil_scoped_release nogil;
      t = reader_.all();
    }
    return table_dict(t.pair_index, t.f_cam, t.f_pts, t.heading, t.range, as_numpy);
  }
  nb::dict shard(const std::string& name, bool as_numpy) const {
    pipeline::FeatureRows d;
    {
      nb::gil_scoped_release nogil;
      d = reader_.shard(name);
    }
    return table_dict(d.pair_index, d.f_cam, d.f_pts, d.heading, d.range, as_numpy);
  }
  nb::dict pairs() const {
    std::vector<int64_t> idx;
    std::vector<std::string> scene, json_path, a, b;
    for (const auto& r : reader_.pairs()) {
      idx.push_back(r.pair_index);
      scene.push_back(r.scene);
      json_path.push_back(r.json_path);
      a.push_back(r.image_a);
      b.push_back(r.image_b);
    }
    nb::dict d;
    d["pair_index"] = idx;
    d["scene"] = scene;
    d["json_path"] = json_path;
    d["image_a"] = a;
    d["image_b"] = b;
    return d;
  }
  std::vector<std::string> shard_names() const { return reader_.shard_names(); }

 private:
  static pipeline::StoreReader open(const std::string& dir) {
    nb::gil_scoped_release nogil;
    return pipeline::StoreReader(dir);
  }
  pipeline::StoreReader reader_;
};

// ---- the metric -------------------------------------------------------------------------------------------------

std::string metric_files(const std::string& pred, const std::string& truth, const std::optional<std::string>& rule) {
  const auto parsed = rule ? std::optional<eval::Rule>(eval::parse_rule(*rule)) : std::nullopt;
  nb::gil_scoped_release nogil;
  return pipeline::evaluate_files(pred, truth, parsed).json().dump();
}

std::vector<double> doubles(const InArray& a, const char* what) {
  at::Tensor t = as_tensor(a, what);
  if (t.dim() != 1) usage_fail("{}: expected a 1-D array, got {}", what, c10::str(t.sizes()));
  t = t.to(at::kCPU, at::kDouble).contiguous();
  return std::vector<double>(t.data_ptr<double>(), t.data_ptr<double>() + t.numel());
}

std::string metric_arrays(const InArray& ph, const InArray& pr, const InArray& th, const InArray& tr,
                          const std::string& rule) {
  return pipeline::evaluate_columns(doubles(ph, "pred heading"), doubles(pr, "pred range"),
                                    doubles(th, "truth heading"), doubles(tr, "truth range"), eval::parse_rule(rule))
      .dump();
}

nb::tuple result_txt(const std::string& path) {
  auto r = pipeline::read_result_columns(path);
  return nb::make_tuple(r.heading, r.range);
}

nb::dict predictions_csv(const std::string& path) {
  auto p = pipeline::read_prediction_columns(path);
  nb::dict d;
  d["pair_index"] = p.pair_index;
  d["heading"] = p.heading;
  d["range"] = p.range;
  d["heading_spread_deg"] = p.heading_spread_deg;
  d["range_std"] = p.range_std;
  return d;
}

// ---- the long jobs ------------------------------------------------------------------------------------------------

std::string run_extract(pipeline::ExtractOptions o, nb::object progress) {
  ProgressScope scope(std::move(progress));
  pipeline::ExtractSummary s;
  {
    nb::gil_scoped_release nogil;
    s = pipeline::run_extract(o);
  }
  nlohmann::json j = {{"rank", s.rank},
                      {"world", s.world},
                      {"shards_total", s.shards_total},
                      {"shards_mine", s.shards_mine},
                      {"shards_already", s.shards_already},
                      {"shards_written", s.shards_written},
                      {"pairs_written", s.pairs_written},
                      {"pairs_skipped", s.pairs_skipped},
                      {"seconds", s.seconds},
                      {"pairs_per_second", s.pairs_per_second},
                      {"batch", s.batch}};
  return j.dump();
}

// The training options as `airalign train` resolves them: the config file, then each "key=value" of `sets`, then
// the named options given (as sets, with the config's own checks and messages); validated once.
std::string run_train(const std::string& features, const std::string& out, const std::string& config,
                      const std::vector<std::string>& sets, nb::object progress) {
  pipeline::TrainConfig cfg = pipeline::resolve_train_config(config, sets);
  cfg.validate("training config");
  ProgressScope scope(std::move(progress));
  pipeline::TrainSummary s;
  {
    nb::gil_scoped_release nogil;
    s = pipeline::train_from_store(features, out, cfg);
  }
  return s.json.dump();
}

std::string run_predict(const pipeline::PredictOptions& o, nb::object progress) {
  ProgressScope scope(std::move(progress));
  pipeline::PredictResult r;
  {
    nb::gil_scoped_release nogil;
    r = pipeline::run_predict(o);
  }
  nlohmann::json j = {{"rows", r.rows}, {"self_pairs", r.self_pairs}, {"wrote_result_txt", r.wrote_result_txt}};
  j["score"] = r.score ? nlohmann::json(*r.score) : nlohmann::json(nullptr);
  return j.dump();
}

}  // namespace

NB_MODULE(_airalign, m) {
  m.doc() = "airalign's C++ core (use the airalign package, not this module)";
  m.attr("torch_version") = TORCH_VERSION;
  m.attr("version") = AIRALIGN_VERSION;

  // Translators run newest first: the subclass (UsageError) is registered after its base (Error).
  static nb::exception<Error> input_error(m, "InputError", PyExc_ValueError);
  static nb::exception<UsageError> usage_error(m, "UsageError", PyExc_ValueError);
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const Interrupted&) {
      PyErr_SetNone(PyExc_KeyboardInterrupt);
    } catch (const std::filesystem::filesystem_error& e) {
      PyErr_SetObject(PyExc_OSError, nb::make_tuple(e.code().value(), describe_exception(e), e.path1().string()).ptr());
    } catch (const c10::Error& e) {
      PyErr_SetString(PyExc_RuntimeError, describe_exception(e).c_str());
    }
  });

  nb::class_<PyPi3>(m, "Pi3")
      .def(nb::init<const std::string&, const std::string&, const std::string&, const std::string&>(), "weights"_a,
           "config"_a, "device"_a, "dtype"_a)
      .def("forward", &PyPi3::forward, "images"_a)
      .def("features", &PyPi3::features, "images"_a)
      .def("prepared", &PyPi3::prepared, "images"_a)
      .def("prepared", &PyPi3::prepared_ro, "images"_a)
      .def_prop_ro("config_json", &PyPi3::config_json)
      .def_prop_ro("config_source", &PyPi3::config_source)
      .def_prop_ro("device", &PyPi3::device)
      .def_prop_ro("dtype", &PyPi3::dtype)
      .def_prop_ro("parameters", &PyPi3::parameters);

  nb::class_<PyAlignResult>(m, "AlignResult")
      .def_ro("heading_deg", &PyAlignResult::heading_deg)
      .def_ro("range_m", &PyAlignResult::range_m)
      .def_ro("heading_spread_deg", &PyAlignResult::heading_spread_deg)
      .def_ro("range_std", &PyAlignResult::range_std)
      .def_ro("total_ms", &PyAlignResult::total_ms)
      .def_ro("self_pair", &PyAlignResult::self_pair)
      .def_ro("timings_json", &PyAlignResult::timings_json);

  nb::class_<PyAligner>(m, "Aligner")
      .def(nb::init<const std::string&, const std::string&, const std::string&, const std::string&, const std::string&,
                    bool>(),
           "weights"_a, "model"_a, "config"_a, "device"_a, "dtype"_a, "verify_weights"_a)
      .def("align_paths", &PyAligner::align_paths)
      .def("align_frame_path", &PyAligner::align_frame_path)
      .def("align_frame_array", &PyAligner::align_frame_array)
      .def("set_target_path", &PyAligner::set_target_path)
      .def("set_target_array", &PyAligner::set_target_array)
      .def_prop_ro("has_target", &PyAligner::has_target)
      .def_prop_ro("provenance_json", &PyAligner::provenance)
      .def_prop_ro("load_timings_json", &PyAligner::load_timings)
      .def_prop_ro("models", &PyAligner::models);

  m.def("set_log_level", [](const std::string& level) {
    const auto l = spdlog::level::from_str(level == "warning" ? "warn" : level);
    if (l == spdlog::level::off && level != "off")
      usage_fail("log level must be debug, info, warning, error or off, got \"{}\"", level);
    spdlog::set_level(l);
  });
  nb::class_<PyFeatureStore>(m, "FeatureStore")
      .def(nb::init<const std::string&>(), "path"_a)
      .def("features", &PyFeatureStore::features, "as_numpy"_a)
      .def("shard", &PyFeatureStore::shard, "name"_a, "as_numpy"_a)
      .def_prop_ro("pairs", &PyFeatureStore::pairs)
      .def_prop_ro("shards", &PyFeatureStore::shard_names);
  m.def("metric_files", &metric_files);
  m.def("metric_arrays", &metric_arrays);
  m.def("read_result_txt", &result_txt);
  m.def("read_predictions_csv", &predictions_csv);

  m.def(
      "extract",
      [](const std::string& data, const std::string& weights, const std::string& out, const std::string& split,
         const std::string& config, int64_t image_size, const std::string& resize, const std::string& dtype,
         const std::string& store_dtype, const std::string& device, int64_t batch, const std::string& shard,
         const std::vector<std::string>& scenes, int64_t pairs_per_scene, const std::string& subsample, uint64_t seed,
         const std::string& on_bad_image, int64_t shard_pairs, int loader_threads, bool overlap, bool verify_weights,
         nb::object progress) {
        pipeline::ExtractOptions o;
        o.data_root = data;
        o.weights = weights;
        o.out = out;
        o.split = data::parse_split(split);
        o.config = config;
        o.image_size = image_size;
        o.resize = parse_resize(resize);
        o.dtype = parse_compute_dtype(dtype);
        o.store_dtype = parse_store_dtype(store_dtype);
        o.device = Device::parse(device);
        o.batch = batch;
        if (!shard.empty()) o.shard = pipeline::parse_shard(shard);
        o.scenes = scenes;
        o.pairs_per_scene = pairs_per_scene;
        o.subsample = data::parse_subsample_mode(subsample);
        o.seed = seed;
        o.on_bad_image = pipeline::parse_on_bad_image(on_bad_image);
        o.shard_pairs = shard_pairs;
        o.loader_threads = loader_threads;
        o.overlap = overlap;
        o.verify_weights = verify_weights;
        return run_extract(o, std::move(progress));
      },
      "data"_a, "weights"_a, "out"_a, "split"_a, "config"_a, "image_size"_a, "resize"_a, "dtype"_a, "store_dtype"_a,
      "device"_a, "batch"_a, "shard"_a, "scenes"_a, "pairs_per_scene"_a, "subsample"_a, "seed"_a, "on_bad_image"_a,
      "shard_pairs"_a, "loader_threads"_a, "overlap"_a, "verify_weights"_a, "progress"_a.none());
  m.def("train", &run_train, "features"_a, "out"_a, "config"_a, "sets"_a, "progress"_a.none());
  m.def(
      "predict",
      [](const std::string& features, const std::string& model, const std::string& out, const std::string& snap,
         double sigma_heading, double sigma_range, const std::string& device, int64_t batch, nb::object progress) {
        pipeline::PredictOptions o;
        o.features = features;
        o.model = model;
        o.out = out;
        o.snap = pipeline::parse_snap(snap);
        o.snap_options.sigma_heading_deg = sigma_heading;
        o.snap_options.sigma_range_m = sigma_range;
        o.device = Device::parse(device);
        o.batch = batch;
        return run_predict(o, std::move(progress));
      },
      "features"_a, "model"_a, "out"_a, "snap"_a, "sigma_heading"_a, "sigma_range"_a, "device"_a, "batch"_a,
      "progress"_a.none());
  m.def("default_predict_options", [] {
    pipeline::PredictOptions o;
    return nlohmann::json{{"device", o.device.str()}, {"batch", o.batch}}.dump();
  });
  m.def("default_extract_options", [] {
    pipeline::ExtractOptions o;
    nlohmann::json j = {{"split", data::split_name(o.split)},
                        {"image_size", o.image_size},
                        {"resize", to_string(o.resize)},
                        {"dtype", to_string(o.dtype)},
                        {"store_dtype", to_string(o.store_dtype)},
                        {"device", o.device.str()},
                        {"batch", o.batch},
                        {"pairs_per_scene", o.pairs_per_scene},
                        {"subsample", data::subsample_mode_name(o.subsample)},
                        {"seed", o.seed},
                        {"on_bad_image", pipeline::on_bad_image_name(o.on_bad_image)},
                        {"shard_pairs", o.shard_pairs},
                        {"loader_threads", o.loader_threads}};
    return j.dump();
  });
}
