#include "airalign/common/error.h"

namespace airalign {

std::string describe_exception(const std::exception& e) {
  // libtorch's c10::Error appends its C++ stack to the message: "\nException raised from <function> at <file>
  // (most recent call first):\nframe #0: ...". Cut there by text, so that this file (and every command that only
  // reads files) needs no libtorch.
  std::string what = e.what();
  const auto at = what.find("\nException raised from ");
  if (at != std::string::npos) what.resize(at);
  return what;
}

}  // namespace airalign
