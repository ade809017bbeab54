// ORB features: options, the flat output type and the extractor interface.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/backend.h"
#include "core/image.h"

namespace aeromosaic {

// One keypoint. The layout (6 x 4 bytes) is the one the features meta carries.
struct Keypoint {
  float x = 0.f;         // column, in pixels of the full-resolution frame
  float y = 0.f;         // row, in pixels
  float size = 0.f;      // diameter of the described patch, in pixels
  float angle = 0.f;     // orientation in degrees [0, 360), intensity centroid
  float response = 0.f;  // corner score (Harris), higher is stronger
  std::int32_t octave = 0;  // pyramid level the keypoint was found on
};
static_assert(sizeof(Keypoint) == 24, "Keypoint must stay 6 packed 32-bit fields");

// A copy of a frame's descriptors in CUDA device memory (4 words per
// keypoint), kept alive by `owner` for as long as anyone holds it.
struct DeviceDescriptors {
  const std::uint64_t* words = nullptr;
  std::shared_ptr<const void> owner;
};

// The features of one frame: a flat keypoint array and one contiguous block of
// N x 32-byte descriptors (stored as 64-bit words, so aligned for 64-bit loads).
// The host block is always filled; `device` also holds them on the GPU when
// they were computed there (the CUDA extractor) or handed over in device
// memory (a features meta from orbextract backend=cuda).
struct Features {
  int width = 0;   // frame size the features were computed at
  int height = 0;
  std::vector<Keypoint> keypoints;
  std::vector<std::uint64_t> descriptor_words;  // 4 words per keypoint
  DeviceDescriptors device;

  std::size_t size() const { return keypoints.size(); }
  DescriptorView descriptors() const { return {descriptor_words.data(), keypoints.size(), device.words}; }
  // Sizes the arrays for `n` features; any device copy no longer applies.
  void resize(std::size_t n) {
    keypoints.resize(n);
    descriptor_words.resize(n * kDescriptorWords);
    device = {};
  }
};

struct OrbOptions {
  int max_features = 2000;     // keypoints kept per frame, [16, 100000]
  float scale_factor = 1.2f;   // pyramid decimation ratio, (1, 2]
  int n_levels = 8;            // pyramid levels, [1, 16]
  int fast_threshold = 20;     // FAST intensity threshold, [1, 255]
  int edge_threshold = 31;     // border without features, pixels, [1, 255]
  // Grid distribution: the frame is cut into grid_cols x grid_rows cells with
  // an equal quota each; cells left short are searched again with
  // min_fast_threshold, and quota a cell cannot use goes to the strongest
  // keypoints elsewhere. Off: each pyramid level's share of max_features,
  // its strongest corners (cv::ORB's rule).
  bool grid = true;
  int grid_cols = 8;           // [1, 64]
  int grid_rows = 6;           // [1, 64]
  int min_fast_threshold = 7;  // FAST threshold of the retry in short cells
  // CPU threads of the cv::ORB extractor, [0, 64]; 0: one per core. It
  // builds the pyramid once, as cv::ORB builds it, and cuts each level into
  // up to this many horizontal bands, each detected and described on its own
  // thread with edge_threshold rows more each way: a corner is found and
  // placed where one band over the level finds it, but the strongest are
  // kept per band rather than per level, so the features of several threads
  // differ a little from one thread's. They never depend on the scheduling.
  // The other extractors ignore it.
  int threads = 1;
};

// Throws std::invalid_argument with a readable message when an option is out of range.
void validate(const OrbOptions& options);

// The edge threshold to suggest for width x height frames when
// options.edge_threshold leaves too little of them to find corners in, 0
// when it leaves enough. No corner lies within edge_threshold pixels of an
// edge, so small frames lose most of their area to the border: a 240x135
// frame keeps 40 % of it at the default 31 (docs/elements.md, "Small
// frames", has what that does to registration). Too little is under half;
// the suggestion is the largest threshold, below the one set, that leaves
// at least 60 % (19 for 240x135), and at least 3 pixels (none below 3).
int suggested_edge_threshold(const OrbOptions& options, int width, int height);
// The share of a width x height frame's area farther than edge_threshold
// pixels from every edge: where corners can be found.
double detectable_fraction(int edge_threshold, int width, int height);

// Starts `out` for a frame of `image`: its size set, no features. Returns
// false when the image has no pixels (nothing to extract).
inline bool begin_features(const GrayView& image, Features& out) {
  out.width = image.width;
  out.height = image.height;
  out.resize(0);
  return image.data != nullptr && image.width > 0 && image.height > 0;
}

class FeatureExtractor {
 public:
  virtual ~FeatureExtractor() = default;
  // Detects and describes keypoints in `image`; `out` is overwritten (its
  // storage is reused from frame to frame).
  virtual void extract(const GrayView& image, Features& out) = 0;
  // The same for a frame in CUDA device memory: `image.data` is a device
  // pointer, `image.stride` its pitch, and `context` the CUcontext that owns
  // it (a GstCuda context, say), null for the CUDA runtime's own
  // (cuda_context() in backend.h, which a pipeline can share). Only the
  // CUDA extractor takes one; the others throw std::logic_error.
  virtual void extract_device(const GrayView& image, const void* context, Features& out);
  virtual Backend backend() const = 0;
};

// Backend::Cpu is cv::ORB, Backend::Cuda the CUDA extractor, Backend::Auto
// as resolve() says. Throws std::invalid_argument
// for bad options and std::runtime_error when the requested backend is not
// available.
std::unique_ptr<FeatureExtractor> make_feature_extractor(const OrbOptions& options,
                                                         Backend backend = Backend::Auto);

// ORB with every stage our own (orb_core.h: FAST-9, Harris, intensity
// centroid, rotated BRIEF) instead of cv::ORB, on the CPU: the reference for
// the CUDA extractor, which runs the same stage functions.
std::unique_ptr<FeatureExtractor> make_portable_orb_extractor(const OrbOptions& options);

// The portable extractor's stages on the GPU (cuda/orb_extractor.cu): the
// same keypoints and descriptors. Throws std::runtime_error when the build
// has no CUDA or no device is usable.
std::unique_ptr<FeatureExtractor> make_cuda_orb_extractor(const OrbOptions& options);

}  // namespace aeromosaic
