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
  // Event i on this stream, or on `on` (a side stream's step).
  void record(int i, cudaStream_t on = nullptr) { cudaEventRecord(ev[i], on ? on : stream); }
  // Milliseconds between two recorded events.
  float elapsed(int a, int b) const {
    float ms = 0;
    cudaEventElapsedTime(&ms, ev[a], ev[b]);
    return ms;
  }
};

// A second non-blocking stream for work beside another stream's: fork()
// starts it after what the other stream has queued so far, join() holds the
// other stream's next work until it is done.
struct SideStream {
  cudaStream_t stream = nullptr;
  cudaEvent_t forked = nullptr, joined = nullptr;
  SideStream() {
    check(cudaStreamCreateWithFlags(&stream, cudaStreamNonBlocking), "stream");
    check(cudaEventCreateWithFlags(&forked, cudaEventDisableTiming), "event");
    check(cudaEventCreateWithFlags(&joined, cudaEventDisableTiming), "event");
  }
  SideStream(const SideStream&) = delete;
  SideStream& operator=(const SideStream&) = delete;
  ~SideStream() {
    if (joined) cudaEventDestroy(joined);
    if (forked) cudaEventDestroy(forked);
    if (stream) cudaStreamDestroy(stream);
  }
  void fork(cudaStream_t from) {
    check(cudaEventRecord(forked, from), "fork");
    check(cudaStreamWaitEvent(stream, forked, 0), "fork");
  }
  void join(cudaStream_t into) {
    check(cudaEventRecord(joined, stream), "join");
    check(cudaStreamWaitEvent(into, joined, 0), "join");
  }
};

}  // namespace aeromosaic::cuda
