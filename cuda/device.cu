#include <cuda.h>
#include <cudaTypedefs.h>
#include <cuda_runtime.h>

#include <stdexcept>
#include <string>

#include "aeromosaic_cuda.h"
#include "cuda_util.cuh"

namespace aeromosaic::cuda {

int device_count() {
  int n = 0;
  if (cudaGetDeviceCount(&n) != cudaSuccess) {
    cudaGetLastError();  // clear the sticky "no device" error
    return 0;
  }
  return n;
}

std::string device_error() {
  int n = 0;
  const cudaError_t e = cudaGetDeviceCount(&n);
  cudaGetLastError();
  if (e != cudaSuccess) return cudaGetErrorString(e);
  return n > 0 ? "" : "no CUDA device found";
}

std::string device_name() {
  cudaDeviceProp p{};
  if (cudaGetDeviceProperties(&p, 0) != cudaSuccess) {
    cudaGetLastError();
    return "none";
  }
  return std::string(p.name) + " (sm_" + std::to_string(p.major) + std::to_string(p.minor) + ")";
}

std::size_t device_memory_used() {
  std::size_t free = 0, total = 0;
  if (cudaMemGetInfo(&free, &total) != cudaSuccess) {
    cudaGetLastError();
    return 0;
  }
  return total - free;
}

namespace {

RuntimeContext retain_primary() {
  int ordinal = 0;
  if (cudaGetDevice(&ordinal) != cudaSuccess) {
    cudaGetLastError();
    throw std::runtime_error("CUDA: no current device");
  }
  auto get = driver_entry<PFN_cuDeviceGet_v2000>("cuDeviceGet", 2000);
  auto retain = driver_entry<PFN_cuDevicePrimaryCtxRetain_v7000>("cuDevicePrimaryCtxRetain", 7000);
  CUdevice device = 0;
  CUcontext primary = nullptr;
  if (get(&device, ordinal) != CUDA_SUCCESS || retain(&primary, device) != CUDA_SUCCESS)
    throw std::runtime_error("CUDA: cannot reach the runtime's primary context");
  return {primary, static_cast<int>(device)};
}

}  // namespace

void* pinned_alloc(std::size_t bytes) {
  void* p = nullptr;
  check(cudaMallocHost(&p, bytes > 0 ? bytes : 1), "cudaMallocHost");
  return p;
}

void pinned_free(void* p) {
  if (p) cudaFreeHost(p);
}

bool is_pinned(const void* p) {
  cudaPointerAttributes a{};
  if (cudaPointerGetAttributes(&a, p) != cudaSuccess) {
    cudaGetLastError();
    return false;
  }
  return a.type == cudaMemoryTypeHost;
}

const RuntimeContext& runtime_context() {
  static const RuntimeContext c = retain_primary();
  return c;
}

namespace {

// The driver calls a copy between contexts needs.
struct PeerCopy {
  PFN_cuMemcpy3DPeer_v4000 copy = driver_entry<PFN_cuMemcpy3DPeer_v4000>("cuMemcpy3DPeer", 4000);
  PFN_cuCtxPushCurrent_v4000 push = driver_entry<PFN_cuCtxPushCurrent_v4000>("cuCtxPushCurrent", 4000);
  PFN_cuCtxPopCurrent_v4000 pop = driver_entry<PFN_cuCtxPopCurrent_v4000>("cuCtxPopCurrent", 4000);
  PFN_cuStreamSynchronize_v2000 sync = driver_entry<PFN_cuStreamSynchronize_v2000>("cuStreamSynchronize", 2000);
  CUcontext primary = static_cast<CUcontext>(runtime_context().context);
};

const PeerCopy& peer_copy() {
  static const PeerCopy p;
  return p;
}

}  // namespace

void copy_from_context(std::uint8_t* dst, std::size_t dst_pitch, const void* context, const std::uint8_t* src,
                       std::size_t src_pitch, std::size_t row_bytes, std::size_t rows) {
  const PeerCopy& peer = peer_copy();
  CUDA_MEMCPY3D_PEER c = {};
  c.srcMemoryType = CU_MEMORYTYPE_DEVICE;
  c.srcDevice = reinterpret_cast<CUdeviceptr>(src);
  c.srcContext = static_cast<CUcontext>(const_cast<void*>(context));
  c.srcPitch = src_pitch;
  c.srcHeight = rows;
  c.dstMemoryType = CU_MEMORYTYPE_DEVICE;
  c.dstDevice = reinterpret_cast<CUdeviceptr>(dst);
  c.dstContext = peer.primary;
  c.dstPitch = dst_pitch;
  c.dstHeight = rows;
  c.WidthInBytes = row_bytes;
  c.Height = rows;
  c.Depth = 1;
  // With the runtime's context current for the call, whatever context the
  // calling thread had (a GStreamer element's, say).
  if (peer.push(peer.primary) != CUDA_SUCCESS) throw std::runtime_error("CUDA: cannot make the primary context current");
  CUresult r = peer.copy(&c);
  // A copy between device memories may return before it ends, and the
  // kernels' streams do not wait on the default one: wait here.
  if (r == CUDA_SUCCESS) r = peer.sync(nullptr);
  CUcontext popped = nullptr;
  peer.pop(&popped);
  if (r != CUDA_SUCCESS) throw std::runtime_error("CUDA frame copy between contexts failed (CUresult " + std::to_string(r) + ")");
}

}  // namespace aeromosaic::cuda
