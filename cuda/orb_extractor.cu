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

// Level l resampled from level l - 1, a thread per pixel on a grid of rows
// (one launch per level: each reads the one before it). qx and qy: the
// level's resampling positions per column and per row.
constexpr int kResizeThreads = 128;
__global__ void resize_kernel(Levels L, std::uint8_t* pix, int l, const int* qx, const int* qy) {
  const int x = static_cast<int>(blockIdx.x * blockDim.x + threadIdx.x), y = static_cast<int>(blockIdx.y);
  if (x >= L.width[l]) return;
  pix[L.offset[l] + y * L.pitch[l] + x] = orb::resample(plane_of(L, pix, l - 1), qx[x], qy[y]);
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

// Corners, one block per tile of a level: the tile's pixels with a margin of
// kHalo (Harris reaches 4 px: its 7x7 window and the Sobel taps; a FAST score
// next to the tile reaches 3 + 1) into shared memory as words, FAST scores of
// the tile and a 1-pixel ring around it (0 in the border), then the 3x3
// local maxima with their Harris measure, appended in any order as keys
// (level, strength, row, column) that sort by level first, then as
// `stronger` orders candidates. A block counts its corners in shared memory
// and takes their slots with one global atomic for the total and one for its
// level.
constexpr int kTileW = 32, kTileH = 16, kHalo = 4;
constexpr int kDetectThreads = 256;
constexpr int kPixW = kTileW + 2 * kHalo, kPixH = kTileH + 2 * kHalo;  // 40 x 24: 10 words a row
constexpr int kScoreW = kTileW + 2, kScoreH = kTileH + 2;
constexpr int kPerThread = kTileW * kTileH / kDetectThreads;
static_assert(kPixW % 4 == 0 && kTileW % 4 == 0 && kHalo % 4 == 0, "tile rows load as whole words");
static_assert(kPixW / 4 * kPixH <= kDetectThreads, "one word per thread");
static_assert(kTileW * kTileH % kDetectThreads == 0, "whole pixels per thread");

// The tiles of each level, level l's tiles numbered first[l] ..
// first[l + 1], `cols[l]` a row.
struct Tiles {
  int cols[kMaxLevels] = {};
  int first[kMaxLevels + 1] = {};
};

__global__ void __launch_bounds__(kDetectThreads)
    detect_kernel(Levels L, Tiles T, const std::uint8_t* pix, int threshold, int border, unsigned long long* keys,
                  std::uint8_t* fast, int* counts, int* total, int capacity) {
  __shared__ std::uint32_t words[kPixH][kPixW / 4];
  __shared__ std::uint8_t score[kScoreH][kScoreW];
  __shared__ int found, base;
  int l = 0;
  while (static_cast<int>(blockIdx.x) >= T.first[l + 1]) ++l;
  const int t = static_cast<int>(blockIdx.x) - T.first[l];
  const int ty = t / T.cols[l];
  const int x0 = (t - ty * T.cols[l]) * kTileW, y0 = ty * kTileH;
  const int w = L.width[l], h = L.height[l], pitch = L.pitch[l];
  // A tile with no pixel inside the border finds nothing.
  if (x0 + kTileW <= border || y0 + kTileH <= border || x0 >= w - border || y0 >= h - border) return;
  const int tid = static_cast<int>(threadIdx.x);
  if (tid == 0) found = 0;
  if (tid < kPixW / 4 * kPixH) {
    // Rows are clamped and words off the row's pitch are zeros: neither is
    // ever read for a point inside the border (19 px or more).
    const int r = tid / (kPixW / 4), c = tid - r * (kPixW / 4);
    const int gx = x0 - kHalo + 4 * c;
    const int gy = min(max(y0 - kHalo + r, 0), h - 1);
    words[r][c] = gx < 0 || gx >= pitch
                      ? 0u
                      : *reinterpret_cast<const std::uint32_t*>(pix + L.offset[l] + static_cast<size_t>(gy) * pitch + gx);
  }
  __syncthreads();
  const orb::Plane tile{reinterpret_cast<const std::uint8_t*>(words), kPixW, kPixH, kPixW};
  for (int k = tid; k < kScoreW * kScoreH; k += kDetectThreads) {
    const int r = k / kScoreW, c = k - r * kScoreW;
    const int gx = x0 - 1 + c, gy = y0 - 1 + r;
    const bool inside = gx >= border && gy >= border && gx < w - border && gy < h - border;
    score[r][c] = inside ? static_cast<std::uint8_t>(orb::fast_score(tile, c - 1 + kHalo, r - 1 + kHalo, threshold)) : 0;
  }
  __syncthreads();
  unsigned long long key[kPerThread];
  std::uint8_t strength[kPerThread];
  int slot[kPerThread];
#pragma unroll
  for (int j = 0; j < kPerThread; ++j) {
    slot[j] = -1;
    const int p = tid + j * kDetectThreads;
    const int r = p / kTileW, c = p - r * kTileW;
    const int gx = x0 + c, gy = y0 + r;
    if (gx < border || gy < border || gx >= w - border || gy >= h - border) continue;
    if (!orb::local_maximum(&score[0][0], kScoreW, c + 1, r + 1)) continue;
    const float response = orb::harris_response(tile, c + kHalo, r + kHalo);
    key[j] = orb::level_key(l, __float_as_uint(response), gx, gy);
    strength[j] = score[r + 1][c + 1];
    slot[j] = atomicAdd(&found, 1);
  }
  __syncthreads();
  if (tid == 0 && found > 0) {
    base = atomicAdd(total, found);
    const int stored = min(found, capacity - base);
    if (stored > 0) atomicAdd(&counts[l], stored);
  }
  __syncthreads();
#pragma unroll
  for (int j = 0; j < kPerThread; ++j) {
    if (slot[j] < 0 || base + slot[j] >= capacity) continue;
    keys[base + slot[j]] = key[j];
    fast[base + slot[j]] = strength[j];
  }
}

// The first kept[l] of each level's sorted run, merged into one run in
// `stronger` order as rank keys: a kept candidate's place is its place in its
// own run plus, for every other level, how many of that level's kept ones
// are stronger (a binary search: within a level, level keys and rank keys
// sort alike). Keys are unique, so the places are too.
struct Runs {
  int n = 0;
  int start[kMaxLevels] = {};      // level l's run in the level-sorted keys
  int out[kMaxLevels + 1] = {};    // level l's kept candidates at out[l]..out[l + 1]
};

__global__ void merge_kernel(Runs R, const unsigned long long* keys, const std::uint8_t* fast, unsigned long long* ranked,
                             std::uint8_t* ranked_fast) {
  GRID_STRIDE(i, 0, R.out[R.n]) {
    int l = 0;
    while (i >= R.out[l + 1]) ++l;
    const int src = R.start[l] + (i - R.out[l]);
    const unsigned long long me = orb::rank_key(keys[src]);
    int place = i - R.out[l];
    for (int m = 0; m < R.n; ++m) {
      if (m == l) continue;
      const unsigned long long* run = keys + R.start[m];
      int lo = 0, hi = R.out[m + 1] - R.out[m];
      while (lo < hi) {
        const int mid = (lo + hi) >> 1;
        if (orb::rank_key(run[mid]) < me) lo = mid + 1;
        else hi = mid;
      }
      place += lo;
    }
    ranked[place] = me;
    ranked_fast[place] = fast[src];
  }
}

// The grid selection of orb_select.cpp on the device, one block of
// kSelectThreads over a frame's candidates (rank keys in `stronger` order,
// their FAST scores). The candidates go in chunks of 32, one bit per
// candidate in a chunk's masks: which are admitted, which the first pass
// takes, which are chosen. Counting and admitting run over all the block;
// the two passes that depend on what came before run in warp 0, 32
// candidates a step (the cells of a step by __match_any_sync, ranks by
// ballot counts); the chosen ones are then written out in parallel, in
// order, with their count.
constexpr int kSelectThreads = 1024;
constexpr unsigned kAllLanes = 0xffffffffu;

__device__ __forceinline__ unsigned lanes_below(int lane) { return (1u << lane) - 1u; }

__global__ void select_kernel(Levels L, orb::GridPlan g, const unsigned long long* keys, const std::uint8_t* fast,
                              int n, std::uint16_t* cell_of, unsigned* admitted, unsigned* chosen_mask,
                              int* chosen_base, unsigned long long* chosen_keys, std::uint8_t* chosen_fast,
                              int* chosen_count) {
  extern __shared__ int counts[];  // per cell
  __shared__ std::uint16_t window_cells[32 * 32];
  const int cells = g.cols * g.rows, chunks = (n + 31) / 32;
  const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5, warps = blockDim.x >> 5;
  for (int c = threadIdx.x; c < cells; c += blockDim.x) counts[c] = 0;
  __syncthreads();
  // Strong corners per cell.
  for (int i = threadIdx.x; i < n; i += blockDim.x) {
    const orb::KeyFields k = orb::decode_rank_key(keys[i]);
    const int cell = orb::grid_cell(g, orb::frame_coordinate(k.x, L.width[0], L.width[k.level]),
                                    orb::frame_coordinate(k.y, L.height[0], L.height[k.level]));
    cell_of[i] = static_cast<std::uint16_t>(cell);
    if (fast[i] > g.fast_threshold) atomicAdd(&counts[cell], 1);
  }
  __syncthreads();
  // Admitted: strong, or in a cell short of a quarter of its quota.
  for (int c = warp; c < chunks; c += warps) {
    const int i = c * 32 + lane;
    const bool in = i < n;
    const bool admit = in && (fast[i] > g.fast_threshold || counts[cell_of[i]] * 4 < g.quota);
    const unsigned mask = __ballot_sync(kAllLanes, admit);
    if (lane == 0) {
      admitted[c] = mask;
      chosen_mask[c] = 0;
    }
  }
  __syncthreads();
  for (int c = threadIdx.x; c < cells; c += blockDim.x) counts[c] = 0;
  __syncthreads();
  if (warp == 0) {
    // Both passes go through windows of 32 chunks, loaded together so a
    // step waits on no global memory: lane k holds chunk k's masks, the
    // window's cells are in shared memory, lane k keeps chunk k's results.
    // First pass: up to the quota per cell, at most `limit` in all.
    int taken = 0;
    for (int c0 = 0; c0 < chunks && g.quota > 0 && taken < g.limit; c0 += 32) {
      const int in_window = min(32, chunks - c0);
      const unsigned adm_window = lane < in_window ? admitted[c0 + lane] : 0u;
      for (int k = 0; k < in_window; ++k) {
        const int i = (c0 + k) * 32 + lane;
        window_cells[k * 32 + lane] = i < n ? cell_of[i] : 0;
      }
      __syncwarp();
      unsigned took_window = 0;
      for (int k = 0; k < in_window && taken < g.limit; ++k) {
        const unsigned adm = __shfl_sync(kAllLanes, adm_window, k);
        const bool mine = (adm >> lane) & 1u;
        bool take = false;
        int cell = 0, before = 0;
        unsigned peers = 0;
        if (mine) {
          cell = window_cells[k * 32 + lane];
          peers = __match_any_sync(adm, cell);
          before = counts[cell];
          take = before + __popc(peers & lanes_below(lane)) < g.quota;
        }
        const unsigned wanted = __ballot_sync(kAllLanes, take);
        take = take && taken + __popc(wanted & lanes_below(lane)) < g.limit;
        const unsigned took = __ballot_sync(kAllLanes, take);
        __syncwarp();  // every lane has read its cell's count
        if (mine && lane == __ffs(peers) - 1) counts[cell] = min(g.quota, before + __popc(peers));
        if (lane == k) took_window = took;
        taken += __popc(took);
        __syncwarp();
      }
      if (lane < in_window) chosen_mask[c0 + lane] = took_window;
      __syncwarp();  // the window's cells are read before the next load
    }
    // Second pass: the admitted ones left, by strength, up to `limit`; and
    // where each chunk's chosen ones go in the output. A lane reads back
    // only the masks it wrote.
    int out = 0;
    for (int c0 = 0; c0 < chunks; c0 += 32) {
      const int in_window = min(32, chunks - c0);
      const unsigned first_window = lane < in_window ? chosen_mask[c0 + lane] : 0u;
      const unsigned adm_window = lane < in_window ? admitted[c0 + lane] : 0u;
      unsigned mask_window = 0;
      int base_window = 0;
      for (int k = 0; k < in_window; ++k) {
        const unsigned first = __shfl_sync(kAllLanes, first_window, k);
        const unsigned rest = __shfl_sync(kAllLanes, adm_window, k) & ~first;
        const bool take = ((rest >> lane) & 1u) && taken + __popc(rest & lanes_below(lane)) < g.limit;
        const unsigned second = __ballot_sync(kAllLanes, take);
        taken += __popc(second);
        if (lane == k) {
          mask_window = first | second;
          base_window = out;
        }
        out += __popc(first | second);
      }
      if (lane < in_window) {
        chosen_mask[c0 + lane] = mask_window;
        chosen_base[c0 + lane] = base_window;
      }
    }
    if (lane == 0) *chosen_count = out;
  }
  __syncthreads();
  for (int i = threadIdx.x; i < n; i += blockDim.x) {
    const int c = i >> 5, bit = i & 31;
    const unsigned mask = chosen_mask[c];
    if (!((mask >> bit) & 1u)) continue;
    const int slot = chosen_base[c] + __popc(mask & lanes_below(bit));
    chosen_keys[slot] = keys[i];
    chosen_fast[slot] = fast[i];
  }
}

// One warp per keypoint: lanes 0..15 add the moment rows, the warp reduces
// them, each lane then computes one descriptor byte.
// The keypoints are the chosen rank keys, *count of them.
__global__ void describe_kernel(Levels L, const std::uint8_t* pix, const std::uint8_t* smooth,
                                const unsigned long long* chosen, const int* count, orb::CircleRows rows,
                                const std::int8_t* pattern, float* angles, std::uint8_t* descriptors) {
  const int k = (blockIdx.x * blockDim.x + threadIdx.x) >> 5;
  const int lane = threadIdx.x & 31;
  if (k >= *count) return;
  const orb::KeyFields c = orb::decode_rank_key(chosen[k]);
  int m10 = 0, m01 = 0;
  if (lane <= orb::CircleRows::kRadius) orb::ic_moments_row(plane_of(L, pix, c.level), c.x, c.y, rows, lane, m10, m01);
  for (int d = 16; d > 0; d >>= 1) {
    m10 += __shfl_xor_sync(0xffffffffu, m10, d);
    m01 += __shfl_xor_sync(0xffffffffu, m01, d);
  }
  const float angle = orb::ic_angle_from_moments(m10, m01);
  descriptors[static_cast<size_t>(k) * 32 + lane] =
      orb::rbrief_byte(plane_of(L, smooth, c.level), c.x, c.y, orb::brief_rotation(angle), pattern, lane);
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

struct DeviceOrb::Impl : TimedStream<10> {
  std::shared_ptr<DescriptorPool> pool = std::make_shared<DescriptorPool>();
  std::shared_ptr<std::uint64_t> descriptors;  // the last describe's block
  Levels levels;
  Tiles tiles;
  // Every level's resampling positions (orb::resample_position), level l's
  // columns from column_positions[l], its rows from row_positions[l].
  std::vector<int> positions_host;
  DeviceBuffer<int> positions;
  int column_positions[kMaxLevels] = {}, row_positions[kMaxLevels] = {};
  // The descriptors' smoothing runs here, beside the corners and the caps.
  SideStream side;
  orb::CircleRows rows = orb::make_circle_rows();
  DeviceBuffer<std::uint8_t> pix, smooth, fast, fast_sorted, ranked_fast;
  DeviceBuffer<std::uint16_t> blur_rows;
  // Candidates as found, sorted by level, and the kept ones in `stronger` order.
  DeviceBuffer<unsigned long long> keys, keys_sorted, ranked;
  DeviceBuffer<std::int8_t> pattern;
  DeviceBuffer<int> counters;  // kMaxLevels counts, then the total
  // The selection's scratch (a cell per candidate, masks and bases per chunk
  // of 32) and its output.
  DeviceBuffer<std::uint16_t> cell_of;
  DeviceBuffer<unsigned> admitted, chosen_mask;
  DeviceBuffer<int> chosen_base, chosen_count;
  DeviceBuffer<unsigned long long> chosen_keys;
  DeviceBuffer<std::uint8_t> chosen_fast;
  DeviceBuffer<float> angles;
  DeviceBuffer<unsigned char> sort_temp;
  PinnedBuffer<int> counters_host, chosen_count_host;
  PinnedBuffer<unsigned long long> chosen_keys_host;
  PinnedBuffer<std::uint8_t> chosen_fast_host, descriptors_host;
  PinnedBuffer<float> angles_host;
  int capacity = 0;

  Impl() {
    pattern.reserve(sizeof(orb::kBriefPattern));
    check(cudaMemcpy(pattern.ptr, orb::kBriefPattern, sizeof(orb::kBriefPattern), cudaMemcpyHostToDevice), "pattern");
    counters.reserve(kMaxLevels + 1);
    counters_host.reserve(kMaxLevels + 1);
    chosen_count.reserve(1);
    chosen_count_host.reserve(1);
  }
  // The grid selection of n candidates (rank keys in `stronger` order and
  // their scores) into chosen_keys / chosen_fast (`most` slots, at least
  // min(n, limit)) and chosen_count.
  void select(const Levels& L, const orb::GridPlan& grid, const unsigned long long* keys, const std::uint8_t* scores,
              int n, int most) {
    const std::size_t chunks = static_cast<std::size_t>((n + 31) / 32);
    cell_of.reserve(static_cast<std::size_t>(n));
    admitted.reserve(chunks);
    chosen_mask.reserve(chunks);
    chosen_base.reserve(chunks);
    chosen_keys.reserve(static_cast<std::size_t>(most));
    chosen_fast.reserve(static_cast<std::size_t>(most));
    const std::size_t shared = static_cast<std::size_t>(grid.cols * grid.rows) * sizeof(int);
    select_kernel<<<1, kSelectThreads, shared, stream>>>(L, grid, keys, scores, n, cell_of.ptr, admitted.ptr,
                                                         chosen_mask.ptr, chosen_base.ptr, chosen_keys.ptr,
                                                         chosen_fast.ptr, chosen_count.ptr);
    check(cudaGetLastError(), "select kernel");
  }
  void download_keys(int most) {
    chosen_keys_host.reserve(static_cast<std::size_t>(most));
    chosen_fast_host.reserve(static_cast<std::size_t>(most));
    check(cudaMemcpyAsync(chosen_count_host.ptr, chosen_count.ptr, sizeof(int), cudaMemcpyDeviceToHost, stream),
          "keypoint count");
    check(cudaMemcpyAsync(chosen_keys_host.ptr, chosen_keys.ptr, static_cast<std::size_t>(most) * 8,
                          cudaMemcpyDeviceToHost, stream),
          "keypoints");
    check(cudaMemcpyAsync(chosen_fast_host.ptr, chosen_fast.ptr, static_cast<std::size_t>(most),
                          cudaMemcpyDeviceToHost, stream),
          "keypoint scores");
  }
  void download(int most) {
    download_keys(most);
    check(cudaMemcpyAsync(angles_host.ptr, angles.ptr, static_cast<std::size_t>(most) * sizeof(float),
                          cudaMemcpyDeviceToHost, stream),
          "angles");
    check(cudaMemcpyAsync(descriptors_host.ptr, descriptors.get(), static_cast<std::size_t>(most) * 32,
                          cudaMemcpyDeviceToHost, stream),
          "descriptors");
  }
  // The level table of a pyramid (sizes, pitches, where each level starts
  // in the pixel pools and in the flat pixel index), the pools' size and
  // the most local maxima it can hold.
  static Levels level_table(const orb::Pyramid& p, std::size_t& pool, int& most_maxima) {
    Levels L;
    L.n = p.levels;
    int offset = 0, first = 0;
    most_maxima = 0;
    for (int l = 0; l < p.levels; ++l) {
      L.width[l] = p.width[l];
      L.height[l] = p.height[l];
      L.pitch[l] = (p.width[l] + 63) / 64 * 64;
      L.offset[l] = offset;
      L.first[l] = first;
      offset += L.pitch[l] * p.height[l];
      first += p.width[l] * p.height[l];
      // Local maxima of a 3x3 suppression are at least 2 px apart.
      most_maxima += ((p.width[l] + 1) / 2) * ((p.height[l] + 1) / 2);
    }
    for (int l = p.levels; l <= kMaxLevels; ++l) L.first[l] = first;
    pool = static_cast<std::size_t>(offset);
    return L;
  }
  static Tiles tile_table(const Levels& L) {
    Tiles T;
    for (int l = 0; l < L.n; ++l) {
      T.cols[l] = (L.width[l] + kTileW - 1) / kTileW;
      T.first[l + 1] = T.first[l] + T.cols[l] * ((L.height[l] + kTileH - 1) / kTileH);
    }
    for (int l = L.n + 1; l <= kMaxLevels; ++l) T.first[l] = T.first[L.n];
    return T;
  }
  // The level table, and the pixel pools and candidate buffers it needs;
  // the tiles and the resampling positions when the levels' sizes change.
  void layout(const orb::Pyramid& p) {
    std::size_t pool = 0;
    const Levels next = level_table(p, pool, capacity);
    const bool resized = next.n != levels.n || std::memcmp(next.width, levels.width, sizeof next.width) != 0 ||
                         std::memcmp(next.height, levels.height, sizeof next.height) != 0;
    levels = next;
    if (resized) {
      tiles = tile_table(levels);
      positions_host.clear();
      for (int l = 1; l < levels.n; ++l) {
        column_positions[l] = static_cast<int>(positions_host.size());
        for (int x = 0; x < levels.width[l]; ++x)
          positions_host.push_back(orb::resample_position(x, levels.width[l - 1], levels.width[l]));
        row_positions[l] = static_cast<int>(positions_host.size());
        for (int y = 0; y < levels.height[l]; ++y)
          positions_host.push_back(orb::resample_position(y, levels.height[l - 1], levels.height[l]));
      }
      positions.reserve(positions_host.size());
      // In stream order, from memory that stays: the resampling after it reads them.
      if (!positions_host.empty())
        check(cudaMemcpyAsync(positions.ptr, positions_host.data(), positions_host.size() * sizeof(int),
                              cudaMemcpyHostToDevice, stream),
              "resampling positions");
    }
    pix.reserve(pool);
    smooth.reserve(pool);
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

void DeviceOrb::extract(const std::uint8_t* frame, std::size_t stride, bool on_device, const orb::Pyramid& pyramid,
                        int fast_threshold, const orb::GridPlan& grid, Features& out) {
  Impl& d = *impl_;
  const int border = pyramid.border;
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
  for (int l = 1; l < L.n; ++l)
    resize_kernel<<<dim3((L.width[l] + kResizeThreads - 1) / kResizeThreads, L.height[l]), kResizeThreads, 0,
                    d.stream>>>(L, d.pix.ptr, l, d.positions.ptr + d.column_positions[l],
                                d.positions.ptr + d.row_positions[l]);
  check(cudaGetLastError(), "resampling kernels");
  d.record(2);
  // The smoothing on the side stream; describe waits for it.
  d.side.fork(d.stream);
  d.record(8, d.side.stream);
  blur_rows_kernel<<<blocks_for(pixels, T), T, 0, d.side.stream>>>(L, d.pix.ptr, d.blur_rows.ptr);
  blur_columns_kernel<<<blocks_for(pixels, T), T, 0, d.side.stream>>>(L, d.blur_rows.ptr, d.smooth.ptr);
  check(cudaGetLastError(), "smoothing kernels");
  d.record(9, d.side.stream);
  check(cudaMemsetAsync(d.counters.ptr, 0, (kMaxLevels + 1) * sizeof(int), d.stream), "memset");
  detect_kernel<<<d.tiles.first[L.n], kDetectThreads, 0, d.stream>>>(L, d.tiles, d.pix.ptr, fast_threshold, border,
                                                                     d.keys.ptr, d.fast.ptr, d.counters.ptr,
                                                                     d.counters.ptr + kMaxLevels, d.capacity);
  check(cudaGetLastError(), "corner kernel");
  d.record(3);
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
  // The features take the descriptors' block with them; the stages up to
  // the corners ran on every path.
  const auto hand_over = [&] {
    out.device.words = d.descriptors.get();
    out.device.owner = d.descriptors;
    timing_.upload_ms = d.elapsed(0, 1);
    timing_.pyramid_ms = d.elapsed(1, 2);
    timing_.corners_ms = d.elapsed(2, 3);
  };
  if (n_kept == 0) {
    // The next frame's upload must not overwrite pixels the smoothing reads.
    d.side.join(d.stream);
    d.descriptors = d.pool->acquire(0);
    hand_over();
    return;
  }
  d.record(4);
  d.radix_sort([&](void* temp, std::size_t& bytes) {
    return cub::DeviceRadixSort::SortPairs(temp, bytes, d.keys.ptr, d.keys_sorted.ptr, d.fast.ptr, d.fast_sorted.ptr,
                                           found, 0, 64, d.stream);
  });
  d.ranked.reserve(static_cast<std::size_t>(n_kept));
  d.ranked_fast.reserve(static_cast<std::size_t>(n_kept));
  merge_kernel<<<blocks_for(n_kept, T), T, 0, d.stream>>>(R, d.keys_sorted.ptr, d.fast_sorted.ptr, d.ranked.ptr,
                                                          d.ranked_fast.ptr);
  check(cudaGetLastError(), "merge kernel");
  d.record(5);
  // At most `limit` are chosen: that many slots for the keypoints.
  const int most = std::min(n_kept, grid.limit);
  d.select(L, grid, d.ranked.ptr, d.ranked_fast.ptr, n_kept, most);
  d.record(6);
  d.side.join(d.stream);
  d.descriptors = d.pool->acquire(static_cast<std::size_t>(most));
  d.angles.reserve(static_cast<std::size_t>(most));
  d.angles_host.reserve(static_cast<std::size_t>(most));
  d.descriptors_host.reserve(static_cast<std::size_t>(most) * 32);
  describe_kernel<<<static_cast<int>((most * 32LL + T - 1) / T), T, 0, d.stream>>>(
      L, d.pix.ptr, d.smooth.ptr, d.chosen_keys.ptr, d.chosen_count.ptr, d.rows, d.pattern.ptr, d.angles.ptr,
      reinterpret_cast<std::uint8_t*>(d.descriptors.get()));
  check(cudaGetLastError(), "describe kernel");
  // Everything the host needs in one wait: the count, the chosen keys and
  // scores, the angles and the descriptors, each for every slot (the
  // count tells how many hold keypoints).
  d.download(most);
  d.record(7);
  check(cudaEventSynchronize(d.ev[7]), "describe");
  const int n = *d.chosen_count_host.ptr;
  out.resize(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    const orb::KeyFields k = orb::decode_rank_key(d.chosen_keys_host.ptr[i]);
    float response;
    std::memcpy(&response, &k.response_bits, 4);
    const orb::Candidate c = orb::make_candidate(pyramid, k.level, k.x, k.y, d.chosen_fast_host.ptr[i], response);
    out.keypoints[static_cast<std::size_t>(i)] = orb::to_keypoint(pyramid, c, d.angles_host.ptr[i]);
  }
  std::memcpy(out.descriptor_words.data(), d.descriptors_host.ptr, static_cast<std::size_t>(n) * 32);
  hand_over();
  timing_.counts_ms = d.elapsed(3, 4);
  timing_.caps_ms = d.elapsed(4, 5);
  timing_.select_ms = d.elapsed(5, 6);
  timing_.describe_ms = d.elapsed(6, 7);
  timing_.smoothing_ms = d.elapsed(8, 9);
}

void select_on_device(const orb::Pyramid& pyramid, const orb::GridPlan& grid,
                      const std::vector<std::uint64_t>& rank_keys, const std::vector<std::uint8_t>& fast,
                      std::vector<std::uint64_t>& chosen) {
  chosen.clear();
  if (rank_keys.size() != fast.size()) throw std::invalid_argument("select_on_device: a FAST score per key");
  const int n = static_cast<int>(rank_keys.size());
  if (n == 0) return;
  DeviceOrb::Impl d;
  std::size_t pool = 0;
  int most_maxima = 0;
  const Levels L = DeviceOrb::Impl::level_table(pyramid, pool, most_maxima);
  d.ranked.reserve(rank_keys.size());
  d.ranked_fast.reserve(rank_keys.size());
  check(cudaMemcpyAsync(d.ranked.ptr, rank_keys.data(), rank_keys.size() * 8, cudaMemcpyHostToDevice, d.stream),
        "keys");
  check(cudaMemcpyAsync(d.ranked_fast.ptr, fast.data(), fast.size(), cudaMemcpyHostToDevice, d.stream), "scores");
  const int most = std::min(n, grid.limit);
  d.select(L, grid, d.ranked.ptr, d.ranked_fast.ptr, n, most);
  d.download_keys(most);
  check(cudaStreamSynchronize(d.stream), "select");
  chosen.assign(d.chosen_keys_host.ptr, d.chosen_keys_host.ptr + *d.chosen_count_host.ptr);
}

}  // namespace aeromosaic::cuda
