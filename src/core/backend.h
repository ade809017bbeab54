// Which implementation of a stage runs.
#pragma once

#include <cstddef>
#include <memory>
#include <string>

#include "core/image.h"

namespace aeromosaic {

enum class Backend {
  Auto,  // the default: see resolve()
  Cpu,
  Cuda,
};

// True when the CUDA backends were compiled in and a CUDA device is usable.
bool cuda_available();
// Human-readable reason why CUDA is not available ("" when it is).
std::string cuda_unavailable_reason();

// Bytes of the CUDA device's memory in use (by every process on it), for
// soak runs to watch; 0 without CUDA.
std::size_t cuda_memory_used();

// The CUDA context the backends run in (a CUcontext: the runtime's primary
// context) and its device ordinal, for a host framework to allocate frames
// in: device frames of this context reach the CUDA extractor with no copy
// between contexts. {nullptr, -1} when CUDA is not available.
struct CudaContext {
  void* context = nullptr;
  int device = -1;
};
CudaContext cuda_context();

// Page-locked host memory, from which the CUDA backends' upload of a frame
// is a direct, asynchronous DMA (orbextract and mosaicstitch offer it to
// upstream elements as their buffers' memory). cuda_pinned_alloc throws std::runtime_error
// where CUDA is not available; cuda_is_pinned is false there.
void* cuda_pinned_alloc(std::size_t bytes);
void cuda_pinned_free(void* p);
bool cuda_is_pinned(const void* p);

// A grey, NV12 or I420 frame in host memory uploaded once to the CUDA
// backends' device memory, for all their stages to read (the extractor its
// luma through extract_device, the device canvas its planes); it returns
// once the copy has read `host`, which may then go. The memory is reused
// once the last holder lets go. Throws std::runtime_error where CUDA is not
// available, std::invalid_argument for a BGR frame or one in device memory.
std::shared_ptr<const FrameView> cuda_upload_frame(const FrameView& host);

const char* to_string(Backend backend);

// The backend a request runs on: Auto is CUDA where cuda_available(), else
// the CPU; Cpu and Cuda are themselves.
Backend resolve(Backend backend);

}  // namespace aeromosaic
