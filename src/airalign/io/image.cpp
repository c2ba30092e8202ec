#include "airalign/common/error.h"
#include "airalign/io/image.h"

namespace airalign::io {

ResizeMethod parse_resize_method(const std::string& s) {
  if (s == "area") return ResizeMethod::Area;
  if (s == "bicubic-aa" || s == "bicubic") return ResizeMethod::BicubicAA;
  usage_fail("unknown resize method '{}': use area or bicubic-aa", s);
}

std::string resize_method_name(ResizeMethod m) { return m == ResizeMethod::Area ? "area" : "bicubic-aa"; }

}  // namespace airalign::io
