// The CUDA devices of a CUDA libtorch, with their properties from the CUDA runtime (common/device_info.h).
#include <ATen/cuda/CUDAContext.h>
#include <c10/cuda/CUDAFunctions.h>

#include "airalign/common/device_info.h"

namespace airalign {

std::vector<CudaDeviceInfo> cuda_devices() {
  std::vector<CudaDeviceInfo> out;
  // device_count() is 0 without a driver or a GPU (it does not throw).
  const int n = static_cast<int>(c10::cuda::device_count());
  for (int i = 0; i < n; ++i) {
    const cudaDeviceProp* p = at::cuda::getDeviceProperties(i);
    CudaDeviceInfo d;
    d.index = i;
    d.name = p->name;
    d.total_memory_bytes = static_cast<int64_t>(p->totalGlobalMem);
    d.major = p->major;
    d.minor = p->minor;
    d.multiprocessors = p->multiProcessorCount;
    out.push_back(d);
  }
  return out;
}

}  // namespace airalign
