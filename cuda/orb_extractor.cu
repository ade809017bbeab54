// ORB on the device: the stages of orb_core.h as kernels, every pyramid
// level in one launch per stage, so a frame costs a fixed handful of
// launches whatever its level count.
#include <cuda.h>
#include <cudaTypedefs.h>
#include <cuda_runtime.h>

#include <cub/device/device_radix_sort.cuh>

#include <algorithm>
#include <cstring>
#include <mutex>
#include <string>
#include <utility>

#include "aeromosaic_cuda.h"
#include "cuda_util.cuh"
#include "orb_core.h"
#include "orb_pattern.h"

namespace aeromosaic::cuda {

namespace {

using orb::kMaxLevels;

// The levels in the pixel pools: level l at offset[l], pitch[l] elements a
// row. A flattened launch gives pixel i to the level with
// first[l] <= i < first[l + 1].
struct Levels {
  int n = 0;
  int width[kMaxLevels] = {}, height[kMaxLevels] = {}, pitch[kMaxLevels] = {};
  int offset[kMaxLevels] = {};
  int first[kMaxLevels + 1] = {};
};

__device__ __forceinline__ void locate(const Levels& L, int i, int& l, int& x, int& y) {
  l = 0;
  while (i >= L.first[l + 1]) ++l;
  const int j = i - L.first[l];
  y = j / L.width[l];
  x = j - y * L.width[l];
}

__device__ __forceinline__ orb::Plane plane_of(const Levels& L, const std::uint8_t* pool, int l) {
  return {pool + L.offset[l], L.width[l], L.height[l], L.pitch[l]};
}

#define GRID_STRIDE(i, begin, end) \
  for (int i = (begin) + blockIdx.x * blockDim.x + threadIdx.x; i < (end); i += gridDim.x * blockDim.x)

// Levels 1.. resampled from level 0.
__global__ void resize_kernel(Levels L, std::uint8_t* pix) {
  const orb::Plane base = plane_of(L, pix, 0);
  GRID_STRIDE(i, L.first[1], L.first[L.n]) {
    int l, x, y;
    locate(L, i, l, x, y);
    pix[L.offset[l] + y * L.pitch[l] + x] = orb::resize_pixel(base, L.width[l], L.height[l], x, y);
  }
}

__global__ void blur_rows_kernel(Levels L, const std::uint8_t* pix, std::uint16_t* rows) {
  GRID_STRIDE(i, 0, L.first[L.n]) {
    int l, x, y;
    locate(L, i, l, x, y);
    rows[L.offset[l] + y * L.pitch[l] + x] = orb::blur_row_pixel(plane_of(L, pix, l), x, y);
  }
}

__global__ void blur_columns_kernel(Levels L, const std::uint16_t* rows, std::uint8_t* smooth) {
  GRID_STRIDE(i, 0, L.first[L.n]) {
    int l, x, y;
    locate(L, i, l, x, y);
    smooth[L.offset[l] + y * L.pitch[l] + x] =
        orb::blur_column_pixel(rows + L.offset[l], L.pitch[l], L.height[l], x, y);
  }
}

// FAST scores, 0 in the border.
__global__ void fast_kernel(Levels L, const std::uint8_t* pix, std::uint8_t* score, int threshold, int border) {
  GRID_STRIDE(i, 0, L.first[L.n]) {
    int l, x, y;
    locate(L, i, l, x, y);
    const bool inside = x >= border && y >= border && x < L.width[l] - border && y < L.height[l] - border;
    score[L.offset[l] + y * L.pitch[l] + x] =
        inside ? static_cast<std::uint8_t>(orb::fast_score(plane_of(L, pix, l), x, y, threshold)) : 0;
  }
}

// Local maxima of the score with their Harris measure, appended in any
// order as keys (level, strength, row, column) that sort by level first,
// then as `stronger` orders candidates.
__global__ void corners_kernel(Levels L, const std::uint8_t* pix, const std::uint8_t* score, int border,
                               unsigned long long* keys, std::uint8_t* fast, int* counts, int* total, int capacity) {
  GRID_STRIDE(i, 0, L.first[L.n]) {
    int l, x, y;
    locate(L, i, l, x, y);
    if (x < border || y < border || x >= L.width[l] - border || y >= L.height[l] - border) continue;
    const std::uint8_t* s = score + L.offset[l];
    if (!orb::local_maximum(s, L.pitch[l], x, y)) continue;
    const float r = orb::harris_response(plane_of(L, pix, l), x, y);
    const int slot = atomicAdd(total, 1);
    if (slot >= capacity) continue;
    keys[slot] = orb::level_key(l, __float_as_uint(r), x, y);
    fast[slot] = s[y * L.pitch[l] + x];
    atomicAdd(&counts[l], 1);
  }
}

// The first kept[l] of each level's sorted run, rekeyed so that one more sort
// orders them all as `stronger` does: strength, level, row, column.
struct Runs {
  int n = 0;
  int start[kMaxLevels] = {};      // level l's run in the level-sorted keys
  int out[kMaxLevels + 1] = {};    // level l's kept candidates at out[l]..out[l + 1]
};

__global__ void keep_kernel(Runs R, const unsigned long long* keys, const std::uint8_t* fast, unsigned long long* kept,
                            std::uint8_t* kept_fast) {
  GRID_STRIDE(i, 0, R.out[R.n]) {
    int l = 0;
    while (i >= R.out[l + 1]) ++l;
    const int src = R.start[l] + (i - R.out[l]);
    kept[i] = orb::rank_key(keys[src]);
    kept_fast[i] = fast[src];
  }
}

// One warp per keypoint: lanes 0..15 add the moment rows, the warp reduces
// them, each lane then computes one descriptor byte.
__global__ void describe_kernel(Levels L, const std::uint8_t* pix, const std::uint8_t* smooth, const int4* at, int n,
                                orb::CircleRows rows, const std::int8_t* pattern, float* angles,
                                std::uint8_t* descriptors) {
  const int k = (blockIdx.x * blockDim.x + threadIdx.x) >> 5;
  const int lane = threadIdx.x & 31;
  if (k >= n) return;
  const int4 c = at[k];
  int m10 = 0, m01 = 0;
  if (lane <= orb::CircleRows::kRadius) orb::ic_moments_row(plane_of(L, pix, c.z), c.x, c.y, rows, lane, m10, m01);
  for (int d = 16; d > 0; d >>= 1) {
    m10 += __shfl_xor_sync(0xffffffffu, m10, d);
    m01 += __shfl_xor_sync(0xffffffffu, m01, d);
  }
  const float angle = orb::ic_angle_from_moments(m10, m01);
  descriptors[static_cast<size_t>(k) * 32 + lane] =
      orb::rbrief_byte(plane_of(L, smooth, c.z), c.x, c.y, orb::brief_rotation(angle), pattern, lane);
  if (lane == 0) angles[k] = angle;
}

int blocks_for(int n, int threads) { return std::max(1, std::min((n + threads - 1) / threads, 132 * 16)); }

}  // namespace

// ---- DeviceFrame ----

DeviceFrame::~DeviceFrame() {
  if (data_) cudaFree(data_);
}

void DeviceFrame::allocate(int width, int height) {
  if (width == width_ && height == height_) return;
  if (data_) cudaFree(data_);
  data_ = nullptr;
  width_ = height_ = 0;
  void* p = nullptr;
  check(cudaMallocPitch(&p, &pitch_, static_cast<std::size_t>(width), static_cast<std::size_t>(height)), "cudaMallocPitch");
  data_ = static_cast<std::uint8_t*>(p);
  width_ = width;
  height_ = height;
}

void DeviceFrame::upload(const std::uint8_t* host, int width, int height, std::size_t stride) {
  allocate(width, height);
  check(cudaMemcpy2D(data_, pitch_, host, stride, static_cast<std::size_t>(width), static_cast<std::size_t>(height),
                     cudaMemcpyHostToDevice),
        "frame upload");
  // A copy from pageable memory may return before its DMA ends; the
  // extractor's stream does not wait on the default one.
  check(cudaStreamSynchronize(nullptr), "frame upload");
}

void DeviceFrame::copy_from(const void* context, const std::uint8_t* device, std::size_t pitch, int width, int height) {
  allocate(width, height);
  copy_from_context(data_, pitch_, context, device, pitch, static_cast<std::size_t>(width),
                    static_cast<std::size_t>(height));
}

// ---- DeviceOrb ----

namespace {

// Device blocks for descriptors, one per frame while anyone holds it, then
// back on the free list: frames in flight in a pipeline (a queue between
// orbextract and hashmatch) each keep their own, and a long run reuses the
// same few blocks. Released from whatever thread drops the last reference.
struct DescriptorPool : std::enable_shared_from_this<DescriptorPool> {
  std::mutex mutex;
  std::vector<std::pair<std::size_t, std::uint64_t*>> free;  // (capacity in descriptors, block)

  ~DescriptorPool() {
    for (auto& b : free) cudaFree(b.second);
  }
  std::shared_ptr<std::uint64_t> acquire(std::size_t n) {
    std::pair<std::size_t, std::uint64_t*> block{0, nullptr};
    {
      std::lock_guard<std::mutex> lock(mutex);
      const auto fits = std::find_if(free.begin(), free.end(), [n](const auto& b) { return b.first >= n; });
      if (fits != free.end()) {
        block = *fits;
        free.erase(fits);
      }
    }
    if (!block.second) {
      // Capacities are powers of two, so a run whose feature count varies
      // keeps a few size classes, not a block per count seen.
      block.first = 1024;
      while (block.first < n) block.first *= 2;
      void* p = nullptr;
      check(cudaMalloc(&p, block.first * 32), "cudaMalloc descriptors");
      block.second = static_cast<std::uint64_t*>(p);
    }
    auto self = shared_from_this();
    const std::size_t cap = block.first;
    return std::shared_ptr<std::uint64_t>(block.second, [self, cap](std::uint64_t* p) {
      std::lock_guard<std::mutex> lock(self->mutex);
      self->free.emplace_back(cap, p);
    });
  }
};

}  // namespace

struct DeviceOrb::Impl : TimedStream<6> {
  std::shared_ptr<DescriptorPool> pool = std::make_shared<DescriptorPool>();
  std::shared_ptr<std::uint64_t> descriptors;  // the last describe's block
  Levels levels;
  orb::CircleRows rows = orb::make_circle_rows();
  DeviceBuffer<std::uint8_t> pix, smooth, score, fast, fast_sorted, kept_fast;
  DeviceBuffer<std::uint16_t> blur_rows;
  DeviceBuffer<unsigned long long> keys, keys_sorted, kept, kept_sorted;
  DeviceBuffer<std::int8_t> pattern;
  DeviceBuffer<int> counters;  // kMaxLevels counts, then the total
  DeviceBuffer<int4> at;
  DeviceBuffer<float> angles;
  DeviceBuffer<unsigned char> sort_temp;
  PinnedBuffer<int> counters_host;
  PinnedBuffer<unsigned long long> kept_host;
  PinnedBuffer<std::uint8_t> kept_fast_host, descriptors_host;
  PinnedBuffer<int4> at_host;
  PinnedBuffer<float> angles_host;
  int capacity = 0;

  Impl() {
    pattern.reserve(sizeof(orb::kBriefPattern));
    check(cudaMemcpy(pattern.ptr, orb::kBriefPattern, sizeof(orb::kBriefPattern), cudaMemcpyHostToDevice), "pattern");
    counters.reserve(kMaxLevels + 1);
    counters_host.reserve(kMaxLevels + 1);
  }
  void layout(const orb::Pyramid& p) {
    Levels L;
    L.n = p.levels;
    int offset = 0, first = 0;
    capacity = 0;
    for (int l = 0; l < p.levels; ++l) {
      L.width[l] = p.width[l];
      L.height[l] = p.height[l];
      L.pitch[l] = (p.width[l] + 63) / 64 * 64;
      L.offset[l] = offset;
      L.first[l] = first;
      offset += L.pitch[l] * p.height[l];
      first += p.width[l] * p.height[l];
      // Local maxima of a 3x3 suppression are at least 2 px apart.
      capacity += ((p.width[l] + 1) / 2) * ((p.height[l] + 1) / 2);
    }
    for (int l = p.levels; l <= kMaxLevels; ++l) L.first[l] = first;
    levels = L;
    const std::size_t pool = static_cast<std::size_t>(offset);
    pix.reserve(pool);
    smooth.reserve(pool);
    score.reserve(pool);
    blur_rows.reserve(pool);
    const std::size_t cap = static_cast<std::size_t>(capacity);
    keys.reserve(cap);
    keys_sorted.reserve(cap);
    fast.reserve(cap);
    fast_sorted.reserve(cap);
  }
  template <typename Sort>
  void radix_sort(Sort sort) {
    std::size_t bytes = 0;
    check(sort(nullptr, bytes), "sort size");
    sort_temp.reserve(bytes);
    check(sort(sort_temp.ptr, bytes), "sort");
  }
};

DeviceOrb::DeviceOrb() : impl_(std::make_unique<Impl>()) {}
DeviceOrb::~DeviceOrb() = default;

std::shared_ptr<const std::uint64_t> DeviceOrb::device_descriptors() const { return impl_->descriptors; }

void DeviceOrb::detect(const std::uint8_t* frame, std::size_t stride, bool on_device, const orb::Pyramid& pyramid,
                       int fast_threshold, std::vector<orb::Candidate>& sorted) {
  Impl& d = *impl_;
  const int border = pyramid.border;
  sorted.clear();
  timing_ = OrbTiming{};
  if (pyramid.levels == 0) return;
  if (pyramid.width[0] >= orb::kMaxKeySide || pyramid.height[0] >= orb::kMaxKeySide)
    throw std::runtime_error("CUDA ORB takes frames under 16384 pixels each way");
  d.layout(pyramid);
  const Levels& L = d.levels;
  const int pixels = L.first[L.n];
  constexpr int T = 256;

  d.record(0);
  check(cudaMemcpy2DAsync(d.pix.ptr, static_cast<std::size_t>(L.pitch[0]), frame, stride,
                          static_cast<std::size_t>(L.width[0]), static_cast<std::size_t>(L.height[0]),
                          on_device ? cudaMemcpyDeviceToDevice : cudaMemcpyHostToDevice, d.stream),
        "frame upload");
  d.record(1);
  if (L.n > 1) resize_kernel<<<blocks_for(pixels - L.first[1], T), T, 0, d.stream>>>(L, d.pix.ptr);
  blur_rows_kernel<<<blocks_for(pixels, T), T, 0, d.stream>>>(L, d.pix.ptr, d.blur_rows.ptr);
  blur_columns_kernel<<<blocks_for(pixels, T), T, 0, d.stream>>>(L, d.blur_rows.ptr, d.smooth.ptr);
  check(cudaGetLastError(), "pyramid kernels");
  d.record(2);
  check(cudaMemsetAsync(d.counters.ptr, 0, (kMaxLevels + 1) * sizeof(int), d.stream), "memset");
  fast_kernel<<<blocks_for(pixels, T), T, 0, d.stream>>>(L, d.pix.ptr, d.score.ptr, fast_threshold, border);
  corners_kernel<<<blocks_for(pixels, T), T, 0, d.stream>>>(L, d.pix.ptr, d.score.ptr, border, d.keys.ptr, d.fast.ptr,
                                                            d.counters.ptr, d.counters.ptr + kMaxLevels, d.capacity);
  check(cudaGetLastError(), "corner kernels");
  check(cudaMemcpyAsync(d.counters_host.ptr, d.counters.ptr, (kMaxLevels + 1) * sizeof(int), cudaMemcpyDeviceToHost,
                        d.stream),
        "counts");
  check(cudaStreamSynchronize(d.stream), "corners");

  // Each level's run in the level-sorted keys, and how much of it is kept.
  Runs R;
  R.n = L.n;
  int found = 0;
  for (int l = 0; l < L.n; ++l) {
    const int count = d.counters_host.ptr[l];
    R.start[l] = found;
    R.out[l + 1] = R.out[l] + std::min(count, pyramid.cap[l]);
    found += count;
  }
  for (int l = L.n + 1; l <= kMaxLevels; ++l) R.out[l] = R.out[L.n];
  const int n_kept = R.out[L.n];
  if (found > 0) {
    d.radix_sort([&](void* temp, std::size_t& bytes) {
      return cub::DeviceRadixSort::SortPairs(temp, bytes, d.keys.ptr, d.keys_sorted.ptr, d.fast.ptr, d.fast_sorted.ptr,
                                             found, 0, 64, d.stream);
    });
    d.kept.reserve(static_cast<std::size_t>(n_kept));
    d.kept_sorted.reserve(static_cast<std::size_t>(n_kept));
    d.kept_fast.reserve(static_cast<std::size_t>(n_kept));
    keep_kernel<<<blocks_for(n_kept, T), T, 0, d.stream>>>(R, d.keys_sorted.ptr, d.fast_sorted.ptr, d.kept.ptr,
                                                           d.kept_fast.ptr);
    check(cudaGetLastError(), "keep kernel");
    // The kept candidates' FAST scores follow their keys into `fast`.
    d.radix_sort([&](void* temp, std::size_t& bytes) {
      return cub::DeviceRadixSort::SortPairs(temp, bytes, d.kept.ptr, d.kept_sorted.ptr, d.kept_fast.ptr, d.fast.ptr,
                                             n_kept, 0, 64, d.stream);
    });
    d.kept_host.reserve(static_cast<std::size_t>(n_kept));
    d.kept_fast_host.reserve(static_cast<std::size_t>(n_kept));
    check(cudaMemcpyAsync(d.kept_host.ptr, d.kept_sorted.ptr, n_kept * sizeof(unsigned long long),
                          cudaMemcpyDeviceToHost, d.stream),
          "candidates");
    check(cudaMemcpyAsync(d.kept_fast_host.ptr, d.fast.ptr, static_cast<std::size_t>(n_kept), cudaMemcpyDeviceToHost,
                          d.stream),
          "candidate scores");
  }
  d.record(3);
  check(cudaEventSynchronize(d.ev[3]), "candidates");
  sorted.reserve(static_cast<std::size_t>(n_kept));
  for (int i = 0; i < n_kept; ++i) {
    const orb::KeyFields k = orb::decode_rank_key(d.kept_host.ptr[i]);
    float response;
    std::memcpy(&response, &k.response_bits, 4);
    sorted.push_back(orb::make_candidate(pyramid, k.level, k.x, k.y, d.kept_fast_host.ptr[i], response));
  }
  timing_.upload_ms = d.elapsed(0, 1);
  timing_.pyramid_ms = d.elapsed(1, 2);
  timing_.detect_ms = d.elapsed(2, 3);
}

void DeviceOrb::describe(const std::vector<orb::Candidate>& chosen, std::vector<float>& angles, std::uint64_t* words) {
  Impl& d = *impl_;
  const std::size_t n = chosen.size();
  angles.resize(n);
  d.descriptors = d.pool->acquire(n);
  if (n == 0) return;
  d.at_host.reserve(n);
  for (std::size_t i = 0; i < n; ++i) d.at_host.ptr[i] = make_int4(chosen[i].lx, chosen[i].ly, chosen[i].level, 0);
  d.at.reserve(n);
  d.angles.reserve(n);
  d.angles_host.reserve(n);
  d.descriptors_host.reserve(n * 32);
  d.record(4);
  check(cudaMemcpyAsync(d.at.ptr, d.at_host.ptr, n * sizeof(int4), cudaMemcpyHostToDevice, d.stream), "keypoints");
  constexpr int T = 256;
  describe_kernel<<<static_cast<int>((n * 32 + T - 1) / T), T, 0, d.stream>>>(
      d.levels, d.pix.ptr, d.smooth.ptr, d.at.ptr, static_cast<int>(n), d.rows, d.pattern.ptr, d.angles.ptr,
      reinterpret_cast<std::uint8_t*>(d.descriptors.get()));
  check(cudaGetLastError(), "describe kernel");
  check(cudaMemcpyAsync(d.angles_host.ptr, d.angles.ptr, n * sizeof(float), cudaMemcpyDeviceToHost, d.stream), "angles");
  check(cudaMemcpyAsync(d.descriptors_host.ptr, d.descriptors.get(), n * 32, cudaMemcpyDeviceToHost, d.stream),
        "descriptors");
  d.record(5);
  check(cudaEventSynchronize(d.ev[5]), "describe");
  std::memcpy(angles.data(), d.angles_host.ptr, n * sizeof(float));
  std::memcpy(words, d.descriptors_host.ptr, n * 32);
  timing_.describe_ms = d.elapsed(4, 5);
}

}  // namespace aeromosaic::cuda
