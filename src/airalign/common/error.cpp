#include "airalign/common/error.h"

#include <c10/util/Exception.h>

namespace airalign {

std::string describe_exception(const std::exception& e) {
  if (auto* c10 = dynamic_cast<const c10::Error*>(&e)) return c10->what_without_backtrace();
  return e.what();
}

}  // namespace airalign
