// What the CUDA backends share: error checks and buffers grown on demand.
#pragma once

#include <cuda_runtime.h>

#include <algorithm>
#include <cstddef>
#include <stdexcept>
#include <string>

namespace aeromosaic::cuda {

inline void check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) throw std::runtime_error(std::string("CUDA ") + what + ": " + cudaGetErrorString(e));
}

// A driver API function from the driver the runtime loaded (the library
// links no libcuda of its own), e.g.
// driver_entry<PFN_cuDeviceGet_v2000>("cuDeviceGet", 2000).
template <typename Fn>
Fn driver_entry(const char* name, unsigned version) {
  Fn fn = nullptr;
  cudaDriverEntryPointQueryResult found;
  check(cudaGetDriverEntryPointByVersion(name, reinterpret_cast<void**>(&fn), version, cudaEnableDefault, &found), name);
  if (!fn) throw std::runtime_error(std::string("CUDA driver lacks ") + name);
  return fn;
}

constexpr unsigned kAllLanes = 0xffffffffu;
__device__ __forceinline__ unsigned lanes_below(int lane) { return (1u << lane) - 1u; }

// A block's items in order, a step at a time (warp by warp, lane by lane
// within a warp; `warps` warps hold the step's items): each item's rank
// among the items of its key so far, earlier steps included, as a serial
// count would give it. Every thread of the block calls it at every step
// (`in` false where it holds no item). counts[k]: how many items of key k
// came before this step (updated; a starting offset works too); before:
// warps x keys entries, zeros before the first step and left so. Within a
// warp __match_any_sync ranks the same keys; across warps each key's
// per-warp counts are scanned (only non-zero entries written, so each
// warp's leaders reset all that were).
__device__ inline int stable_rank(bool in, int key, int* counts, int* before, int keys, int warps) {
  const int lane = static_cast<int>(threadIdx.x & 31), warp = static_cast<int>(threadIdx.x >> 5);
  const unsigned live = __ballot_sync(kAllLanes, in);
  unsigned peers = 0;
  if (in) {
    peers = __match_any_sync(live, key);
    if (lane == __ffs(peers) - 1) before[warp * keys + key] = __popc(peers);
  }
  __syncthreads();
  for (int k = static_cast<int>(threadIdx.x); k < keys; k += static_cast<int>(blockDim.x)) {
    int run = counts[k];
    for (int w = 0; w < warps; ++w) {
      const int v = before[w * keys + k];
      if (v) before[w * keys + k] = run;
      run += v;
    }
    counts[k] = run;
  }
  __syncthreads();
  int rank = 0;
  if (in) {
    rank = before[warp * keys + key] + __popc(peers & lanes_below(lane));
    __syncwarp(live);  // every lane has read its key's count
    if (lane == __ffs(peers) - 1) before[warp * keys + key] = 0;
  }
  __syncwarp();  // reset before another lane writes the next step's counts
  return rank;
}

// Device memory of at least `n` elements, reallocated only to grow.
template <typename T>
struct DeviceBuffer {
  T* ptr = nullptr;
  std::size_t cap = 0;
  DeviceBuffer() = default;
  DeviceBuffer(const DeviceBuffer&) = delete;
  DeviceBuffer& operator=(const DeviceBuffer&) = delete;
  void reserve(std::size_t n) {
    if (n <= cap) return;
    if (ptr) cudaFree(ptr);
    ptr = nullptr;
    check(cudaMalloc(&ptr, std::max<std::size_t>(n, 1) * sizeof(T)), "cudaMalloc");
    cap = n;
  }
  ~DeviceBuffer() {
    if (ptr) cudaFree(ptr);
  }
};

// Page-locked host memory for asynchronous copies.
template <typename T>
struct PinnedBuffer {
  T* ptr = nullptr;
  std::size_t cap = 0;
  PinnedBuffer() = default;
  PinnedBuffer(const PinnedBuffer&) = delete;
  PinnedBuffer& operator=(const PinnedBuffer&) = delete;
  void reserve(std::size_t n) {
    if (n <= cap) return;
    if (ptr) cudaFreeHost(ptr);
    ptr = nullptr;
    check(cudaMallocHost(&ptr, std::max<std::size_t>(n, 1) * sizeof(T)), "cudaMallocHost");
    cap = n;
  }
  ~PinnedBuffer() {
    if (ptr) cudaFreeHost(ptr);
  }
};

// Makes `stream` (of the runtime's context) wait, without the host waiting,
// for the work queued so far on the legacy default stream of `context` (a
// CUcontext; null: the runtime's own). That is where a frame in device
// memory was written by whoever handed it over: GStreamer 1.22's GstCuda
// memory carries no stream, and its elements copy and decode into it on
// their context's default stream, while the backends' streams are
// non-blocking and would not otherwise wait for it.
void wait_for_default_stream(cudaStream_t stream, const void* context);

// A non-blocking stream with N events for timing its steps.
template <int N>
struct TimedStream {
  cudaStream_t stream = nullptr;
  cudaEvent_t ev[N] = {};
  TimedStream() {
    check(cudaStreamCreateWithFlags(&stream, cudaStreamNonBlocking), "stream");
    for (auto& e : ev) check(cudaEventCreate(&e), "event");
  }
  TimedStream(const TimedStream&) = delete;
  TimedStream& operator=(const TimedStream&) = delete;
  ~TimedStream() {
    for (auto& e : ev)
      if (e) cudaEventDestroy(e);
    if (stream) cudaStreamDestroy(stream);
  }
  void record(int i) { cudaEventRecord(ev[i], stream); }
  // Milliseconds between two recorded events.
  float elapsed(int a, int b) const {
    float ms = 0;
    cudaEventElapsedTime(&ms, ev[a], ev[b]);
    return ms;
  }
};

}  // namespace aeromosaic::cuda
