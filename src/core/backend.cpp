#include "core/backend.h"

#include <memory>
#include <stdexcept>

#include "geometry/estimate.h"
#include "matching/matcher.h"
#include "features/orb.h"
#include "mosaic/tile_device.h"

#ifdef AEROMOSAIC_HAVE_CUDA
#include "aeromosaic_cuda.h"
#endif

namespace aeromosaic {

const char* to_string(Backend backend) {
  switch (backend) {
    case Backend::Auto: return "auto";
    case Backend::Cpu: return "cpu";
    case Backend::Cuda: return "cuda";
  }
  return "?";
}

Backend resolve(Backend backend) {
  if (backend != Backend::Auto) return backend;
  return cuda_available() ? Backend::Cuda : Backend::Cpu;
}

#ifdef AEROMOSAIC_HAVE_CUDA

bool cuda_available() { return cuda::device_count() > 0; }

std::size_t cuda_memory_used() { return cuda_available() ? cuda::device_memory_used() : 0; }

void* cuda_pinned_alloc(std::size_t bytes) {
  if (!cuda_available()) throw std::runtime_error("no pinned memory: " + cuda_unavailable_reason());
  return cuda::pinned_alloc(bytes);
}

void cuda_pinned_free(void* p) { cuda::pinned_free(p); }

bool cuda_is_pinned(const void* p) { return cuda_available() && cuda::is_pinned(p); }

std::shared_ptr<const FrameView> cuda_upload_frame(const FrameView& host) {
  if (!cuda_available()) throw std::runtime_error("no device to upload a frame to: " + cuda_unavailable_reason());
  if (host.layout == FrameLayout::Bgr || host.on_device)
    throw std::invalid_argument("cuda_upload_frame takes a grey, NV12 or I420 frame in host memory");
  return cuda::upload_frame(host);
}

CudaContext cuda_context() {
  if (!cuda_available()) return {};
  const cuda::RuntimeContext& c = cuda::runtime_context();
  return {c.context, c.device};
}

std::string cuda_unavailable_reason() {
  if (cuda_available()) return "";
  return "no usable CUDA device: " + cuda::device_error();
}

#else

bool cuda_available() { return false; }

std::size_t cuda_memory_used() { return 0; }

CudaContext cuda_context() { return {}; }

void* cuda_pinned_alloc(std::size_t) {
  throw std::runtime_error("no pinned memory: " + cuda_unavailable_reason());
}

void cuda_pinned_free(void*) {}

bool cuda_is_pinned(const void*) { return false; }

std::shared_ptr<const FrameView> cuda_upload_frame(const FrameView&) {
  throw std::runtime_error("no device to upload a frame to: " + cuda_unavailable_reason());
}

std::string cuda_unavailable_reason() {
  return "this build has no CUDA backends (configure with -Dcuda=enabled where nvcc is installed)";
}

std::unique_ptr<Matcher> make_cuda_matcher(MatcherKind, const MatcherOptions&) {
  throw std::runtime_error("CUDA matcher unavailable: " + cuda_unavailable_reason());
}

std::unique_ptr<FeatureExtractor> make_cuda_orb_extractor(const OrbOptions&) {
  throw std::runtime_error("CUDA ORB extractor unavailable: " + cuda_unavailable_reason());
}

std::unique_ptr<TileDevice> make_cuda_tile_device(int, std::size_t) {
  throw std::runtime_error("CUDA mosaic unavailable: " + cuda_unavailable_reason());
}

std::unique_ptr<HypothesisScorer> make_cuda_hypothesis_scorer() {
  throw std::runtime_error("CUDA RANSAC scoring unavailable: " + cuda_unavailable_reason());
}

#endif

}  // namespace aeromosaic
