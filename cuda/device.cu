#include <cuda.h>
#include <cudaTypedefs.h>
#include <cuda_runtime.h>

#include <algorithm>
#include <map>
#include <memory>
#include <mutex>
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

// The driver calls a copy between contexts, and a wait across them, need.
struct Driver {
  PFN_cuMemcpy3DPeer_v4000 copy = driver_entry<PFN_cuMemcpy3DPeer_v4000>("cuMemcpy3DPeer", 4000);
  PFN_cuCtxPushCurrent_v4000 push = driver_entry<PFN_cuCtxPushCurrent_v4000>("cuCtxPushCurrent", 4000);
  PFN_cuCtxPopCurrent_v4000 pop = driver_entry<PFN_cuCtxPopCurrent_v4000>("cuCtxPopCurrent", 4000);
  PFN_cuStreamSynchronize_v2000 sync = driver_entry<PFN_cuStreamSynchronize_v2000>("cuStreamSynchronize", 2000);
  PFN_cuEventCreate_v2000 event_create = driver_entry<PFN_cuEventCreate_v2000>("cuEventCreate", 2000);
  PFN_cuEventRecord_v2000 event_record = driver_entry<PFN_cuEventRecord_v2000>("cuEventRecord", 2000);
  PFN_cuEventDestroy_v4000 event_destroy = driver_entry<PFN_cuEventDestroy_v4000>("cuEventDestroy", 4000);
  PFN_cuStreamWaitEvent_v3020 wait_event = driver_entry<PFN_cuStreamWaitEvent_v3020>("cuStreamWaitEvent", 3020);
  CUcontext primary = static_cast<CUcontext>(runtime_context().context);
};

const Driver& driver() {
  static const Driver d;
  return d;
}

void check_driver(CUresult r, const char* what) {
  if (r != CUDA_SUCCESS) throw std::runtime_error(std::string("CUDA ") + what + " failed (CUresult " + std::to_string(r) + ")");
}

// Makes `stream` (null: the legacy default stream of the runtime's context)
// wait for the work queued so far on the legacy default stream of another
// context: an event recorded there, waited on here (a wait may cross
// contexts), destroyed at once (the driver keeps it until it has fired).
void wait_across_contexts(CUstream stream, CUcontext producer) {
  const Driver& d = driver();
  check_driver(d.push(producer), "making the frame's context current");
  CUevent ev = nullptr;
  CUresult r = d.event_create(&ev, CU_EVENT_DISABLE_TIMING);
  if (r == CUDA_SUCCESS) r = d.event_record(ev, CU_STREAM_LEGACY);
  CUcontext popped = nullptr;
  d.pop(&popped);
  if (r == CUDA_SUCCESS) r = d.wait_event(stream, ev, 0);
  if (ev) d.event_destroy(ev);
  check_driver(r, "waiting for the frame's producer");
}

}  // namespace

void wait_for_default_stream(cudaStream_t stream, const void* context) {
  const Driver& d = driver();
  CUcontext producer = static_cast<CUcontext>(const_cast<void*>(context));
  if (producer && producer != d.primary) {
    wait_across_contexts(reinterpret_cast<CUstream>(stream), producer);
    return;
  }
  // One event per thread of the runtime's context, recorded again each time
  // (a wait takes the work recorded when it is issued).
  thread_local struct Event {
    cudaEvent_t e = nullptr;
    Event() { check(cudaEventCreateWithFlags(&e, cudaEventDisableTiming), "event"); }
    ~Event() {
      if (e) cudaEventDestroy(e);
    }
  } ev;
  check(cudaEventRecord(ev.e, cudaStreamLegacy), "recording the default stream");
  check(cudaStreamWaitEvent(stream, ev.e, 0), "waiting for the default stream");
}

void copy_from_context(std::uint8_t* dst, std::size_t dst_pitch, const void* context, const std::uint8_t* src,
                       std::size_t src_pitch, std::size_t row_bytes, std::size_t rows) {
  const Driver& peer = driver();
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
  // The copy runs on the legacy default stream of the runtime's context,
  // after what the producer queued on its context's one (where the frame
  // was written).
  wait_across_contexts(nullptr, c.srcContext);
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

// ---- frames uploaded once ----

namespace {

// Device blocks of uploaded frames, kept for reuse by size: a pipeline has a
// few frames in flight, each of the same size, so after the first few frames
// no upload allocates. At most kKept blocks wait unused.
class FramePool {
 public:
  static constexpr std::size_t kKept = 8;

  std::uint8_t* take(std::size_t bytes) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto it = free_.find(bytes);
      if (it != free_.end()) {
        std::uint8_t* p = it->second;
        free_.erase(it);
        return p;
      }
    }
    void* p = nullptr;
    check(cudaMalloc(&p, bytes), "allocating an uploaded frame");
    return static_cast<std::uint8_t*>(p);
  }
  void give(std::uint8_t* p, std::size_t bytes) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (free_.size() < kKept) {
      free_.emplace(bytes, p);
      return;
    }
    cudaFree(p);
  }

 private:
  std::mutex mutex_;
  std::multimap<std::size_t, std::uint8_t*> free_;
};

// Never destroyed: frames may be let go of while the process exits.
FramePool& frame_pool() {
  static FramePool* const p = new FramePool;
  return *p;
}

struct UploadedFrame {
  FrameView view;
  std::uint8_t* block = nullptr;
  std::size_t bytes = 0;
  ~UploadedFrame() {
    if (block) frame_pool().give(block, bytes);
  }
};

}  // namespace

std::shared_ptr<const FrameView> upload_frame(const FrameView& host) {
  if (host.on_device) throw std::invalid_argument("upload_frame takes a frame in host memory");
  const int planes = frame_planes(host.layout);
  std::size_t row[3] = {}, offset[3] = {}, total = 0;
  int rows[3] = {};
  auto up = std::make_shared<UploadedFrame>();
  up->view = host;
  for (int i = 0; i < planes; ++i) {
    frame_plane_size(host.layout, host.width, host.height, i, row[i], rows[i]);
    up->view.pitch[i] = (row[i] + 255) / 256 * 256;
    offset[i] = total;
    total += up->view.pitch[i] * std::size_t(rows[i]);
  }
  up->bytes = std::max<std::size_t>(total, 1);
  up->block = frame_pool().take(up->bytes);
  for (int i = 0; i < planes; ++i) {
    up->view.plane[i] = up->block + offset[i];
    check(cudaMemcpy2DAsync(up->block + offset[i], up->view.pitch[i], host.plane[i], host.pitch[i], row[i],
                            std::size_t(rows[i]), cudaMemcpyHostToDevice, cudaStreamLegacy),
          "uploading a frame");
  }
  up->view.on_device = true;
  up->view.device_context = nullptr;  // the runtime's
  // Returns once the copy has read `host`, so the caller may let the host
  // frame go (back to upstream's pool) whatever reads the copy later, and
  // when: a copy from page-locked memory would otherwise still be reading.
  thread_local struct Event {
    cudaEvent_t e = nullptr;
    Event() { check(cudaEventCreateWithFlags(&e, cudaEventDisableTiming), "event"); }
    ~Event() {
      if (e) cudaEventDestroy(e);
    }
  } done;
  check(cudaEventRecord(done.e, cudaStreamLegacy), "recording the upload");
  check(cudaEventSynchronize(done.e), "waiting for the upload");
  return std::shared_ptr<const FrameView>(up, &up->view);
}

// ---- for tests ----

namespace {

__global__ void spin_kernel(long long cycles) {
  const long long start = clock64();
  while (clock64() - start < cycles) {
  }
}

}  // namespace

void write_behind_a_long_kernel(std::uint8_t* device_dst, const std::uint8_t* host_src, std::size_t bytes,
                                float delay_ms, const void* context) {
  int khz = 0;  // the SM clock: cycles per millisecond
  check(cudaDeviceGetAttribute(&khz, cudaDevAttrClockRate, 0), "clock rate");
  const Driver& d = driver();
  CUcontext target = context ? static_cast<CUcontext>(const_cast<void*>(context)) : d.primary;
  check_driver(d.push(target), "making the frame's context current");
  spin_kernel<<<1, 1, 0, cudaStreamLegacy>>>(static_cast<long long>(delay_ms * static_cast<float>(khz)));
  cudaError_t e = cudaGetLastError();
  if (e == cudaSuccess) e = cudaMemcpyAsync(device_dst, host_src, bytes, cudaMemcpyHostToDevice, cudaStreamLegacy);
  CUcontext popped = nullptr;
  d.pop(&popped);
  check(e, "writing behind a long kernel");
}

void read_without_waiting(std::uint8_t* host_dst, const std::uint8_t* device_src, std::size_t bytes) {
  cudaStream_t s = nullptr;
  check(cudaStreamCreateWithFlags(&s, cudaStreamNonBlocking), "stream");
  cudaError_t e = cudaMemcpyAsync(host_dst, device_src, bytes, cudaMemcpyDeviceToHost, s);
  if (e == cudaSuccess) e = cudaStreamSynchronize(s);
  cudaStreamDestroy(s);
  check(e, "reading without waiting");
}

}  // namespace aeromosaic::cuda
