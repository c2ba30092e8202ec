// The CUDA devices of a CUDA libtorch, with their properties from the CUDA runtime (common/device_info.h).
#include <ATen/cuda/CUDAContext.h>
#include <c10/cuda/CUDACachingAllocator.h>
#include <c10/cuda/CUDAFunctions.h>
#include <c10/cuda/CUDAGuard.h>

#include "airalign/common/device_info.h"
#include "airalign/common/runtime.h"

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

void device_synchronize(c10::Device device) {
  if (device.is_cuda()) c10::cuda::device_synchronize();
}

int64_t device_peak_memory_bytes(c10::Device device) {
  if (!device.is_cuda()) return peak_rss_bytes();
  const auto idx = device.has_index() ? device.index() : c10::cuda::current_device();
  const auto stats = c10::cuda::CUDACachingAllocator::getDeviceStats(idx);
  return stats.allocated_bytes[static_cast<size_t>(c10::CachingAllocator::StatType::AGGREGATE)].peak;
}

int64_t device_allocated_bytes(c10::Device device) {
  if (!device.is_cuda()) return 0;
  const auto idx = device.has_index() ? device.index() : c10::cuda::current_device();
  const auto stats = c10::cuda::CUDACachingAllocator::getDeviceStats(idx);
  return stats.allocated_bytes[static_cast<size_t>(c10::CachingAllocator::StatType::AGGREGATE)].current;
}

int64_t device_free_memory_bytes(c10::Device device) {
  if (!device.is_cuda()) return available_memory_bytes();
  const auto idx = device.has_index() ? device.index() : c10::cuda::current_device();
  c10::cuda::CUDAGuard guard(static_cast<c10::DeviceIndex>(idx));
  size_t free = 0, total = 0;
  C10_CUDA_CHECK(cudaMemGetInfo(&free, &total));
  const auto stats = c10::cuda::CUDACachingAllocator::getDeviceStats(idx);
  const auto agg = static_cast<size_t>(c10::CachingAllocator::StatType::AGGREGATE);
  return static_cast<int64_t>(free) + stats.reserved_bytes[agg].current - stats.allocated_bytes[agg].current;
}

void reset_device_peak_memory(c10::Device device) {
  if (!device.is_cuda()) return;
  c10::cuda::CUDACachingAllocator::resetPeakStats(device.has_index() ? device.index() : c10::cuda::current_device());
}

}  // namespace airalign
