// A libtorch without CUDA sees no CUDA devices (common/device_info.h).
#include "airalign/common/device_info.h"

namespace airalign {

std::vector<CudaDeviceInfo> cuda_devices() { return {}; }

}  // namespace airalign
