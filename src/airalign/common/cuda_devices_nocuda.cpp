// A libtorch without CUDA sees no CUDA devices (common/device_info.h).
#include "airalign/common/device_info.h"
#include "airalign/common/runtime.h"

namespace airalign {

std::vector<CudaDeviceInfo> cuda_devices() {
  return {};
}

void device_synchronize(c10::Device) {}

int64_t device_peak_memory_bytes(c10::Device) {
  return peak_rss_bytes();
}

void reset_device_peak_memory(c10::Device) {}

int64_t device_free_memory_bytes(c10::Device) {
  return available_memory_bytes();
}

int64_t device_allocated_bytes(c10::Device) {
  return 0;
}

}  // namespace airalign
