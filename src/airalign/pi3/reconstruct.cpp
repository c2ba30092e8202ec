#include "airalign/pi3/reconstruct.h"

#include <ATen/ATen.h>

#include <filesystem>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/json.h"

namespace airalign::pi3 {

ReconstructionFiles write_reconstruction(const std::string& out_dir, const std::vector<std::string>& image_names,
                                         const at::Tensor& images, const Pi3Output& out, double conf_threshold,
                                         const nlohmann::json& provenance) {
  std::filesystem::create_directories(out_dir);
  ReconstructionFiles r;
  r.ply = (std::filesystem::path(out_dir) / "points.ply").string();
  r.cameras = (std::filesystem::path(out_dir) / "cameras.json").string();
  const int64_t N = out.points.size(1);
  auto pts = out.points[0].to(at::kFloat).cpu().reshape({-1, 3});
  auto keep = at::sigmoid(out.conf[0].to(at::kFloat).cpu().reshape({-1})) > conf_threshold;
  auto rgb =
      (images.to(at::kFloat).cpu().permute({0, 2, 3, 1}).reshape({-1, 3}).clamp(0, 1) * 255.0).round().to(at::kByte);
  auto idx = keep.nonzero().squeeze(1);
  auto kp = pts.index_select(0, idx).contiguous();
  auto kc = rgb.index_select(0, idx).contiguous();
  r.total = pts.size(0);
  r.kept = kp.size(0);

  AtomicFile ply(r.ply);
  auto& s = ply.stream();
  s << "ply\nformat binary_little_endian 1.0\ncomment airalign reconstruct (pi3 world points, view 0 frame)\n"
    << "element vertex " << r.kept << "\nproperty float x\nproperty float y\nproperty float z\n"
    << "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  const float* p = kp.data_ptr<float>();
  const uint8_t* c = kc.data_ptr<uint8_t>();
  for (int64_t i = 0; i < r.kept; ++i) {
    s.write(reinterpret_cast<const char*>(p + 3 * i), 12);
    s.write(reinterpret_cast<const char*>(c + 3 * i), 3);
  }
  ply.commit();

  io::json cams = io::json::array();
  auto poses = out.camera_poses[0].to(at::kDouble).cpu();
  for (int64_t v = 0; v < N; ++v) {
    std::vector<std::vector<double>> m(4, std::vector<double>(4));
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) m[i][j] = poses[v][i][j].item<double>();
    cams.push_back(
        {{"image", v < static_cast<int64_t>(image_names.size()) ? image_names[v] : ""}, {"camera_to_world", m}});
  }
  io::json doc = {{"convention", "camera-to-world 4x4 (world = R * camera + t), pi3 output, arbitrary scale"},
                  {"cameras", cams},
                  {"conf_threshold", conf_threshold},
                  {"made_with", provenance}};
  write_file_atomic(r.cameras, doc.dump(2) + "\n");
  return r;
}

}  // namespace airalign::pi3
