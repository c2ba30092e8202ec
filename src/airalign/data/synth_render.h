// The renderer behind `airalign synth` (pure C++, no OpenCV, no torch): a scene (synth_scene.h) seen through one
// camera, ray cast (synth_raycast.h) and shaded (synth_shade.h) with adaptive anti-aliasing, and the image encoder.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "airalign/data/synth.h"
#include "airalign/data/synth_raycast.h"
#include "airalign/data/synth_scene.h"

namespace airalign::data::synth_detail {

// Renders the image seen by `cam`: interleaved RGB bytes, row-major, height x width x 3.
std::vector<uint8_t> render(const Scene& s, const SynthCamera& cam, int supersample);

// Encodes interleaved RGB bytes through io::save_image (format by extension, atomic; without OpenCV .ppm only).
void save_synth_image(const std::string& path, const std::vector<uint8_t>& rgb, int width, int height, int quality);

}  // namespace airalign::data::synth_detail
