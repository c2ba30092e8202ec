// The image path that needs no OpenCV: binary PNM files (io/pnm.h) decoded to RGB float, resized by the same methods
// the OpenCV path offers. Builds without OpenCV read images through it; builds with OpenCV use it only in tests,
// which hold it to OpenCV's results (tests/io/image_test.cpp). Also the pieces both backends share.
#pragma once

#include <ATen/core/Tensor.h>

#include <string>

#include "airalign/io/image.h"

namespace airalign::io {

// The bytes of an image file, after the checks every decoder needs first: the file exists, is a regular file, is
// not empty, and its header (PNG, JPEG, WebP, PNM) declares no more than kMaxImagePixels pixels.
std::string read_image_file(const std::string& path);

// The extension of `path`, lower-cased (".ppm", ".jpg", ...): what picks the format save_image writes.
std::string image_file_extension(const std::string& path);

// [3, H, W] RGB, float in [0, 1] (clamped, rounded) or uint8, as a contiguous [H, W, 3] uint8 tensor on the CPU:
// the pixels save_image encodes.
at::Tensor rgb_to_hwc_u8(const at::Tensor& rgb);

// Fails naming `what` when `pixels` cannot be read as the PixelView contract says (null, empty, short stride, more than
// kMaxImagePixels).
void check_pixels(const PixelView& pixels, const std::string& what);

// OpenCV's INTER_AREA for shrinking, exactly: each output pixel is the mean of the source area it covers, partial
// source pixels weighted by the fraction covered (a separable pair of weight matrices). chw: [C, h, w] float32;
// H <= h and W <= w (enlarging with "area" needs OpenCV's interpolation: an Error naming `what`).
at::Tensor resize_area(const at::Tensor& chw, int64_t H, int64_t W, const std::string& what);

// The area resize of resize_image, clamped to [0, 1]: with OpenCV, OpenCV's INTER_AREA itself on a float32 image
// (enlarging too, and bit for bit what load_image does to a decoded file of the same values); without it,
// resize_area above (shrinking only). chw: [3, h, w] float32 on the CPU.
at::Tensor resize_area_image(const at::Tensor& chw, int64_t H, int64_t W, const std::string& what);

// A PNM file's bytes decoded and resized like io::load_image: [3, H, W] float32 RGB in [0, 1] (grey repeated to
// three channels; samples divided by maxval).
at::Tensor load_pnm_image(const std::string& path, const std::string& bytes, ImageSize size, ResizeMethod method);

}  // namespace airalign::io
