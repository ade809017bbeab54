// ORB on the device: the stages of orb_core.h as kernels. Past the
// resampling (a launch per level, each reading the last) every stage covers
// all levels in one launch, so a frame costs a fixed handful of launches
// whatever its level count.
#include <cuda.h>
#include <cudaTypedefs.h>
#include <cuda_runtime.h>

#include <cub/block/block_scan.cuh>
#include <cub/device/device_radix_sort.cuh>

#include <algorithm>
#include <cstring>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>

#include "aeromosaic_cuda.h"
#include "cuda_util.cuh"
#include "features/orb_core.h"
#include "features/orb_pattern.h"

namespace aeromosaic::cuda {

namespace {

using orb::kMaxLevels;

// The levels in the pixel pool: level l at offset[l], pitch[l] elements a
// row.
struct Levels {
  int n = 0;
  int width[kMaxLevels] = {}, height[kMaxLevels] = {}, pitch[kMaxLevels] = {};
  int offset[kMaxLevels] = {};
};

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

// Corners, one block per tile of a level: the tile's pixels with a margin of
// kHalo (Harris reaches 4 px: its 7x7 window and the Sobel taps; a FAST score
// next to the tile reaches 3 + 1) into shared memory as words, FAST scores of
// the tile and a 1-pixel ring around it (0 in the border), then the 3x3
// local maxima with their Harris measure, appended in any order as keys
// (level, strength, row, column) that sort by level first, then as
// `stronger` orders candidates. A block lists its maxima in shared memory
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

// Strength bins of the caps' pre-selection (cutoff_kernel).
constexpr int kStrengthBits = 14, kStrengthBins = 1 << kStrengthBits;
constexpr int kCutoffThreads = 1024;
static_assert(kStrengthBins % kCutoffThreads == 0, "whole bins per thread");
__device__ __forceinline__ unsigned strength_bin(unsigned long long level_key) {
  return static_cast<unsigned>(level_key >> 28) >> (32 - kStrengthBits);
}
struct Caps {
  int cap[kMaxLevels] = {};
};

// A frame's counters in one device buffer: candidates found per level,
// their total, those of each level that go to the sort, their total, each
// level's cutoff bin, how many the caps keep in all; then the strength
// bins, kStrengthBins a level.
enum Counter : int {
  kFound = 0,
  kFoundTotal = kMaxLevels,
  kSorted = kMaxLevels + 1,
  kSortedTotal = 2 * kMaxLevels + 1,
  kCutoff = 2 * kMaxLevels + 2,
  kKept = 3 * kMaxLevels + 2,
  kCounts = 3 * kMaxLevels + 3,
  kBins = kCounts,
  kCounters = kBins + kMaxLevels * kStrengthBins
};

// The tiles of each level, level l's tiles numbered first[l] ..
// first[l + 1], `cols[l]` a row.
struct Tiles {
  int cols[kMaxLevels] = {};
  int first[kMaxLevels + 1] = {};
};

__global__ void __launch_bounds__(kDetectThreads)
    detect_kernel(Levels L, Tiles T, const std::uint8_t* pix, int threshold, int border, unsigned long long* keys,
                  std::uint8_t* fast, int* counts, int* total, int* bins, int capacity) {
  __shared__ std::uint32_t words[kPixH][kPixW / 4];
  __shared__ std::uint8_t score[kScoreH][kScoreW];
  // At most one local maximum in any 2x2 pixels: a quarter of the tile.
  constexpr int kMostMaxima = kTileW * kTileH / 4;
  __shared__ std::uint16_t at[kMostMaxima];  // row * kTileW + column
  __shared__ int sums[kMostMaxima][3];       // Harris: Ix^2, Iy^2, Ix Iy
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
  // The tile's local maxima, listed; then their Harris sums a window row
  // per thread, so every lane works however few maxima a warp holds.
  for (int j = 0; j < kPerThread; ++j) {
    const int p = tid + j * kDetectThreads;
    const int r = p / kTileW, c = p - r * kTileW;
    const int gx = x0 + c, gy = y0 + r;
    if (gx < border || gy < border || gx >= w - border || gy >= h - border) continue;
    if (!orb::local_maximum(&score[0][0], kScoreW, c + 1, r + 1)) continue;
    const int m = atomicAdd(&found, 1);
    at[m] = static_cast<std::uint16_t>(r * kTileW + c);
    sums[m][0] = sums[m][1] = sums[m][2] = 0;
  }
  __syncthreads();
  const int n = found;
  if (n == 0) return;
  if (tid == 0) {
    base = atomicAdd(total, n);
    const int stored = min(n, capacity - base);
    if (stored > 0) atomicAdd(&counts[l], stored);
  }
  constexpr int kRows = 2 * orb::kHarrisRadius + 1;
  for (int k = tid; k < n * kRows; k += kDetectThreads) {
    const int m = k / kRows, dy = k - m * kRows - orb::kHarrisRadius;
    const int r = at[m] / kTileW, c = at[m] - r * kTileW;
    int a = 0, b = 0, ab = 0;
    orb::harris_row(tile, c + kHalo, r + kHalo, dy, a, b, ab);
    atomicAdd(&sums[m][0], a);
    atomicAdd(&sums[m][1], b);
    atomicAdd(&sums[m][2], ab);
  }
  __syncthreads();
  for (int m = tid; m < n && base + m < capacity; m += kDetectThreads) {
    const int r = at[m] / kTileW, c = at[m] - r * kTileW;
    const float response = orb::harris_measure(sums[m][0], sums[m][1], sums[m][2]);
    const unsigned long long key = orb::level_key(l, __float_as_uint(response), x0 + c, y0 + r);
    keys[base + m] = key;
    fast[base + m] = score[r + 1][c + 1];
    atomicAdd(&bins[l * kStrengthBins + strength_bin(key)], 1);
  }
}

// Each level's cap, before the sort: candidates counted by strength bin
// (the top kStrengthBits of a level key's strength field, so a stronger bin
// holds only stronger candidates), then per level the bin where the count
// reaches the cap. Only the candidates in it and the bins before go to the
// sort (a few more than the caps, against every corner found): the sort's
// first cap[l] of a level are the same.
__global__ void __launch_bounds__(kCutoffThreads) cutoff_kernel(Caps caps, const int* bins, int* cutoff, int* survivors) {
  using Scan = cub::BlockScan<int, kCutoffThreads>;
  __shared__ typename Scan::TempStorage scan;
  constexpr int kPer = kStrengthBins / kCutoffThreads;
  const int l = static_cast<int>(blockIdx.x), tid = static_cast<int>(threadIdx.x);
  const int* h = bins + l * kStrengthBins + tid * kPer;
  int sum = 0;
  for (int j = 0; j < kPer; ++j) sum += h[j];
  int ahead, total;
  Scan(scan).ExclusiveSum(sum, ahead, total);
  const int cap = caps.cap[l];
  if (total <= cap) {
    if (tid == 0) {
      cutoff[l] = kStrengthBins - 1;
      survivors[l] = total;
    }
  } else if (ahead < cap && ahead + sum >= cap) {
    int run = ahead, j = 0;
    while (run + h[j] < cap) run += h[j++];
    cutoff[l] = tid * kPer + j;
    survivors[l] = run + h[j];
  }
}

// The candidates in each level's bins up to its cutoff, in any order (a
// warp's ones take their slots with one atomic), into at most `slots`;
// kept_total counts them all.
__global__ void compact_kernel(const unsigned long long* keys, const std::uint8_t* fast, const int* total,
                               const int* cutoff, unsigned long long* kept_keys, std::uint8_t* kept_fast,
                               int* kept_total, int slots) {
  const int n = *total, lane = static_cast<int>(threadIdx.x & 31);
  for (int i0 = static_cast<int>(blockIdx.x * blockDim.x); i0 < n; i0 += static_cast<int>(gridDim.x * blockDim.x)) {
    const int i = i0 + static_cast<int>(threadIdx.x);
    unsigned long long key = 0;
    bool keep = false;
    if (i < n) {
      key = keys[i];
      keep = static_cast<int>(strength_bin(key)) <= cutoff[key >> 60];
    }
    const unsigned want = __ballot_sync(kAllLanes, keep);
    int slot = 0;
    if (lane == 0 && want) slot = atomicAdd(kept_total, __popc(want));
    slot = __shfl_sync(kAllLanes, slot, 0) + __popc(want & lanes_below(lane));
    if (keep && slot < slots) {
      kept_keys[slot] = key;
      kept_fast[slot] = fast[i];
    }
  }
}

// The first kept[l] of each level's sorted run, merged into one run in
// `stronger` order as rank keys: a kept candidate's place is its place in its
// own run plus, for every other level, how many of that level's kept ones
// are stronger (a binary search: within a level, level keys and rank keys
// sort alike). Keys are unique, so the places are too. The runs come from
// the frame's counters on the device (a block's first thread reads them),
// so the host need not see them; when more candidates reached the sort than
// its `slots` (the sort missed some), nothing is kept and the host sorts
// again.
__global__ void merge_kernel(Caps caps, int levels, int slots, int* counters, const unsigned long long* keys,
                             const std::uint8_t* fast, unsigned long long* ranked, std::uint8_t* ranked_fast) {
  // Level l's run in the level-sorted keys starts at start[l]; its kept
  // candidates go to out[l]..out[l + 1].
  __shared__ int start[kMaxLevels], out[kMaxLevels + 1], kept;
  if (threadIdx.x == 0) {
    int sorted = 0;
    out[0] = 0;
    for (int l = 0; l < levels; ++l) {
      start[l] = sorted;
      out[l + 1] = out[l] + min(counters[kFound + l], caps.cap[l]);
      sorted += counters[kSorted + l];
    }
    kept = counters[kSortedTotal] > slots ? 0 : out[levels];
    if (blockIdx.x == 0) counters[kKept] = kept;
  }
  __syncthreads();
  GRID_STRIDE(i, 0, kept) {
    int l = 0;
    while (i >= out[l + 1]) ++l;
    const int src = start[l] + (i - out[l]);
    const unsigned long long me = orb::rank_key(keys[src]);
    int place = i - out[l];
    for (int m = 0; m < levels; ++m) {
      if (m == l) continue;
      const unsigned long long* run = keys + start[m];
      int lo = 0, hi = out[m + 1] - out[m];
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
// their FAST scores), in chunks of 32 with one bit per candidate in a
// chunk's masks. The host's first pass takes, in order and up to `limit`,
// the admitted candidates with fewer than `quota` admitted ones before them
// in their cell; the second the admitted ones left, up to `limit` in all.
// So a candidate's rank in its cell decides the first pass: the block ranks
// a window of chunks a step, a warp a chunk (stable_rank; its per-warp cell
// counts take kRankSlots of shared memory, so windows narrow as cells
// grow). Both passes' limits, and where each chunk's chosen ones go, are
// then block scans over the chunks' bit counts; the chosen ones are written
// out in parallel, in order, with their count. *count candidates, read on
// the device.
constexpr int kSelectThreads = 1024;
constexpr int kRankSlots = 6144;

// Chunks (warps) per rank step for a grid of `cells`.
__host__ __device__ constexpr int rank_window(int cells) {
  return cells * (kSelectThreads / 32) <= kRankSlots ? kSelectThreads / 32
                                                     : (kRankSlots / cells > 1 ? kRankSlots / cells : 1);
}

// The lowest `k` set bits of `mask` (none when k <= 0).
__device__ __forceinline__ unsigned first_bits(unsigned mask, int k) {
  if (k <= 0) return 0u;
  while (__popc(mask) > k) mask &= ~(0x80000000u >> __clz(mask));
  return mask;
}

__global__ void __launch_bounds__(kSelectThreads)
    select_kernel(Levels L, orb::GridPlan g, const unsigned long long* keys, const std::uint8_t* fast,
                  const int* count, std::uint16_t* cell_of, unsigned* admitted, unsigned* chosen_mask, int* chosen_base,
                  unsigned long long* chosen_keys, std::uint8_t* chosen_fast, int* chosen_count) {
  using Scan = cub::BlockScan<int, kSelectThreads>;
  __shared__ typename Scan::TempStorage scan;
  extern __shared__ int shared[];
  const int n = *count, cells = g.cols * g.rows, chunks = (n + 31) / 32, window = rank_window(cells);
  int* counts = shared;          // per cell
  int* before = shared + cells;  // per warp of a window and cell
  const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5, warps = blockDim.x >> 5;
  for (int c = threadIdx.x; c < cells * (window + 1); c += blockDim.x) shared[c] = 0;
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
    const bool admit = i < n && (fast[i] > g.fast_threshold || counts[cell_of[i]] * 4 < g.quota);
    const unsigned mask = __ballot_sync(kAllLanes, admit);
    if (lane == 0) admitted[c] = mask;
  }
  __syncthreads();
  for (int c = threadIdx.x; c < cells; c += blockDim.x) counts[c] = 0;  // now: admitted ones so far
  __syncthreads();
  // Ranks in cells; chosen_mask first holds the candidates under the quota.
  for (int c0 = 0; c0 < chunks; c0 += window) {
    const int c = c0 + warp;
    const bool active = warp < window && c < chunks;  // the same in a warp
    const unsigned adm = active ? admitted[c] : 0u;
    const bool mine = (adm >> lane) & 1u;
    const int cell = mine ? cell_of[c * 32 + lane] : 0;
    const int rank = stable_rank(mine, cell, counts, before, cells, window);
    const unsigned under = __ballot_sync(kAllLanes, mine && rank < g.quota);
    if (active && lane == 0) chosen_mask[c] = under;
  }
  __syncthreads();
  // First pass: the first `limit` of those, a thread a chunk.
  int taken = 0;
  for (int c0 = 0; c0 < chunks; c0 += blockDim.x) {
    const int c = c0 + threadIdx.x;
    const unsigned under = c < chunks ? chosen_mask[c] : 0u;
    int ahead, total;
    Scan(scan).ExclusiveSum(__popc(under), ahead, total);
    if (c < chunks) chosen_mask[c] = first_bits(under, g.limit - taken - ahead);
    taken += total;
    __syncthreads();  // the scan's storage is used again
  }
  taken = min(taken, g.limit);
  // Second pass, and where each chunk's chosen ones go.
  int rest_taken = 0, out = 0;
  for (int c0 = 0; c0 < chunks; c0 += blockDim.x) {
    const int c = c0 + threadIdx.x;
    const unsigned first = c < chunks ? chosen_mask[c] : 0u;
    const unsigned rest = c < chunks ? admitted[c] & ~first : 0u;
    int ahead, total;
    Scan(scan).ExclusiveSum(__popc(rest), ahead, total);
    const unsigned mask = first | first_bits(rest, g.limit - taken - rest_taken - ahead);
    rest_taken += total;
    __syncthreads();
    Scan(scan).ExclusiveSum(__popc(mask), ahead, total);
    if (c < chunks) {
      chosen_mask[c] = mask;
      chosen_base[c] = out + ahead;
    }
    out += total;
    __syncthreads();
  }
  if (threadIdx.x == 0) *chosen_count = out;
  for (int i = threadIdx.x; i < n; i += blockDim.x) {
    const int c = i >> 5, bit = i & 31;
    const unsigned mask = chosen_mask[c];
    if (!((mask >> bit) & 1u)) continue;
    const int slot = chosen_base[c] + __popc(mask & lanes_below(bit));
    chosen_keys[slot] = keys[i];
    chosen_fast[slot] = fast[i];
  }
}

// One warp per keypoint, kDescribeWarps a block. Lanes 0..15 add the
// moment rows, the warp reduces them; the warp smooths the patch rotated
// BRIEF samples (kPatchRadius each way) into its shared memory, as the
// whole level would be smoothed there (rows reflected at the level's edges:
// the row passes of the rows the column passes read, then the column
// passes); each lane then computes one descriptor byte. The keypoints are
// the chosen rank keys, *count of them.
constexpr int kDescribeWarps = 8;
// The pattern's coordinates are within 13 of the keypoint, so turned they
// reach rint(13 sqrt 2) = 18 pixels.
constexpr int kPatchRadius = 18;
constexpr int kPatch = 2 * kPatchRadius + 1;
constexpr int kPatchRows = kPatch + 2 * orb::kBlurRadius;  // the row passes the column passes read

__global__ void __launch_bounds__(kDescribeWarps * 32)
    describe_kernel(Levels L, const std::uint8_t* pix, const unsigned long long* chosen, const int* count,
                    orb::CircleRows rows, const std::int8_t* pattern, float* angles, std::uint8_t* descriptors) {
  __shared__ std::uint16_t row_pass[kDescribeWarps][kPatchRows][kPatch];
  __shared__ std::uint8_t smooth[kDescribeWarps][kPatch][kPatch];
  const int warp = static_cast<int>(threadIdx.x) >> 5;
  const int k = static_cast<int>(blockIdx.x) * kDescribeWarps + warp;
  const int lane = threadIdx.x & 31;
  if (k >= *count) return;
  const orb::KeyFields c = orb::decode_rank_key(chosen[k]);
  const orb::Plane level = plane_of(L, pix, c.level);
  int m10 = 0, m01 = 0;
  if (lane <= orb::CircleRows::kRadius) orb::ic_moments_row(level, c.x, c.y, rows, lane, m10, m01);
  for (int d = 16; d > 0; d >>= 1) {
    m10 += __shfl_xor_sync(kAllLanes, m10, d);
    m01 += __shfl_xor_sync(kAllLanes, m01, d);
  }
  const float angle = orb::ic_angle_from_moments(m10, m01);
  const int top = c.y - kPatchRadius - orb::kBlurRadius;
  for (int i = lane; i < kPatchRows * kPatch; i += 32) {
    const int r = i / kPatch, x = i - r * kPatch;
    row_pass[warp][r][x] = orb::blur_row_pixel(level, c.x - kPatchRadius + x, orb::reflect101(top + r, level.height));
  }
  __syncwarp();
  // Rows kBlurRadius .. of the row passes are the patch's; the column pass
  // of the local buffer reflects nothing.
  for (int i = lane; i < kPatch * kPatch; i += 32) {
    const int r = i / kPatch, x = i - r * kPatch;
    smooth[warp][r][x] = orb::blur_column_pixel(&row_pass[warp][0][0], kPatch, kPatchRows, x, r + orb::kBlurRadius);
  }
  __syncwarp();
  const orb::Plane patch{&smooth[warp][0][0], kPatch, kPatch, kPatch};
  descriptors[static_cast<size_t>(k) * 32 + lane] =
      orb::rbrief_byte(patch, kPatchRadius, kPatchRadius, orb::brief_rotation(angle), pattern, lane);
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

struct DeviceOrb::Impl : TimedStream<7> {
  std::shared_ptr<DescriptorPool> pool = std::make_shared<DescriptorPool>();
  std::shared_ptr<std::uint64_t> descriptors;  // the last describe's block
  Levels levels;
  Tiles tiles;
  // Every level's resampling positions (orb::resample_position), level l's
  // columns from column_positions[l], its rows from row_positions[l].
  std::vector<int> positions_host;
  DeviceBuffer<int> positions;
  int column_positions[kMaxLevels] = {}, row_positions[kMaxLevels] = {};
  orb::CircleRows rows = orb::make_circle_rows();
  DeviceBuffer<std::uint8_t> pix, fast, fast_presorted, fast_sorted, ranked_fast;
  // Candidates as found, those of the caps' strongest bins, sorted by level,
  // and the kept ones in `stronger` order.
  DeviceBuffer<unsigned long long> keys, keys_presorted, keys_sorted, ranked;
  DeviceBuffer<std::int8_t> pattern;
  DeviceBuffer<int> counters;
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
  // Places in the caps' sort: a frame's candidates of the strongest bins go
  // there, the rest padded with keys that sort last; grown when a frame has
  // more (it is then sorted again).
  int sort_slots = 0;

  Impl() {
    pattern.reserve(sizeof(orb::kBriefPattern));
    check(cudaMemcpy(pattern.ptr, orb::kBriefPattern, sizeof(orb::kBriefPattern), cudaMemcpyHostToDevice), "pattern");
    counters.reserve(kCounters);
    counters_host.reserve(kCounts);
    chosen_count.reserve(1);
    chosen_count_host.reserve(1);
  }
  // The grid selection of *count candidates (rank keys in `stronger`
  // order and their scores; at most n) into chosen_keys / chosen_fast
  // (`most` slots, at least min(n, limit)) and chosen_count.
  void select(const Levels& L, const orb::GridPlan& grid, const unsigned long long* keys, const std::uint8_t* scores,
              const int* count, int n, int most) {
    const std::size_t chunks = static_cast<std::size_t>((n + 31) / 32);
    cell_of.reserve(static_cast<std::size_t>(n));
    admitted.reserve(chunks);
    chosen_mask.reserve(chunks);
    chosen_base.reserve(chunks);
    chosen_keys.reserve(static_cast<std::size_t>(most));
    chosen_fast.reserve(static_cast<std::size_t>(most));
    const int cells = grid.cols * grid.rows;
    const std::size_t shared = static_cast<std::size_t>(cells * (rank_window(cells) + 1)) * sizeof(int);
    select_kernel<<<1, kSelectThreads, shared, stream>>>(L, grid, keys, scores, count, cell_of.ptr, admitted.ptr,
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
  // in the pixel pool), the pool's size and the most local maxima it can
  // hold.
  static Levels level_table(const orb::Pyramid& p, std::size_t& pool, int& most_maxima) {
    Levels L;
    L.n = p.levels;
    int offset = 0;
    most_maxima = 0;
    for (int l = 0; l < p.levels; ++l) {
      L.width[l] = p.width[l];
      L.height[l] = p.height[l];
      L.pitch[l] = (p.width[l] + 63) / 64 * 64;
      L.offset[l] = offset;
      offset += L.pitch[l] * p.height[l];
      // Local maxima of a 3x3 suppression are at least 2 px apart.
      most_maxima += ((p.width[l] + 1) / 2) * ((p.height[l] + 1) / 2);
    }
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
    const std::size_t cap = static_cast<std::size_t>(capacity);
    keys.reserve(cap);
    keys_presorted.reserve(cap);
    keys_sorted.reserve(cap);
    fast.reserve(cap);
    fast_presorted.reserve(cap);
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
int DeviceOrb::sort_places() const { return impl_->sort_slots; }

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
  constexpr int T = 256;

  d.record(0);
  // A frame handed over in device memory may still be being written on the
  // default stream (a GstCuda element's): read it after that.
  if (on_device) wait_for_default_stream(d.stream, nullptr);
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
  int* counters = d.counters.ptr;
  check(cudaMemsetAsync(counters, 0, static_cast<std::size_t>(kCounts + L.n * kStrengthBins) * sizeof(int), d.stream),
        "memset");
  detect_kernel<<<d.tiles.first[L.n], kDetectThreads, 0, d.stream>>>(
      L, d.tiles, d.pix.ptr, fast_threshold, border, d.keys.ptr, d.fast.ptr, counters + kFound,
      counters + kFoundTotal, counters + kBins, d.capacity);
  check(cudaGetLastError(), "corner kernel");
  d.record(3);
  // The caps keep at most their sum, and the selection at most `limit` of
  // those: the buffers' and launches' sizes, so nothing waits for the
  // counts; the kernels read how many there are on the device.
  Caps caps;
  int kept_most = 0;
  for (int l = 0; l < L.n; ++l) {
    caps.cap[l] = pyramid.cap[l];
    kept_most += pyramid.cap[l];
  }
  kept_most = std::min(kept_most, d.capacity);
  const int most = std::min(kept_most, grid.limit);
  const auto round_up = [](int n) { return (n + 1023) / 1024 * 1024; };
  if (d.sort_slots == 0) d.sort_slots = round_up(kept_most + kept_most / 2 + 1024);
  d.sort_slots = std::min(d.sort_slots, d.capacity);
  d.ranked.reserve(static_cast<std::size_t>(kept_most));
  d.ranked_fast.reserve(static_cast<std::size_t>(kept_most));
  d.descriptors = d.pool->acquire(static_cast<std::size_t>(most));
  d.angles.reserve(static_cast<std::size_t>(most));
  d.angles_host.reserve(static_cast<std::size_t>(most));
  d.descriptors_host.reserve(static_cast<std::size_t>(most) * 32);
  cutoff_kernel<<<L.n, kCutoffThreads, 0, d.stream>>>(caps, counters + kBins, counters + kCutoff,
                                                       counters + kSorted);
  check(cudaGetLastError(), "cutoff kernel");
  // From the caps to the results: the strongest bins' candidates into the
  // sort's slots (the rest keys of all ones, which sort last), sorted by
  // level, the kept ones merged, selected, described, and everything the
  // host needs (the counters too) downloaded, for one wait.
  const auto finish = [&] {
    const int slots = d.sort_slots;
    check(cudaMemsetAsync(d.keys_presorted.ptr, 0xff, static_cast<std::size_t>(slots) * 8, d.stream), "padding");
    compact_kernel<<<blocks_for(d.capacity / 4, T), T, 0, d.stream>>>(
        d.keys.ptr, d.fast.ptr, counters + kFoundTotal, counters + kCutoff, d.keys_presorted.ptr, d.fast_presorted.ptr,
        counters + kSortedTotal, slots);
    check(cudaGetLastError(), "compact kernel");
    d.radix_sort([&](void* temp, std::size_t& bytes) {
      return cub::DeviceRadixSort::SortPairs(temp, bytes, d.keys_presorted.ptr, d.keys_sorted.ptr,
                                             d.fast_presorted.ptr, d.fast_sorted.ptr, slots, 0, 64, d.stream);
    });
    merge_kernel<<<blocks_for(kept_most, T), T, 0, d.stream>>>(caps, L.n, slots, counters, d.keys_sorted.ptr,
                                                               d.fast_sorted.ptr, d.ranked.ptr, d.ranked_fast.ptr);
    check(cudaGetLastError(), "merge kernel");
    d.record(4);
    d.select(L, grid, d.ranked.ptr, d.ranked_fast.ptr, counters + kKept, kept_most, most);
    d.record(5);
    describe_kernel<<<(most + kDescribeWarps - 1) / kDescribeWarps, kDescribeWarps * 32, 0, d.stream>>>(
        L, d.pix.ptr, d.chosen_keys.ptr, d.chosen_count.ptr, d.rows, d.pattern.ptr, d.angles.ptr,
        reinterpret_cast<std::uint8_t*>(d.descriptors.get()));
    check(cudaGetLastError(), "describe kernel");
    // The count, the chosen keys and scores, the angles and the descriptors,
    // each for every slot (the count tells how many hold keypoints).
    d.download(most);
    check(cudaMemcpyAsync(d.counters_host.ptr, counters, kCounts * sizeof(int), cudaMemcpyDeviceToHost, d.stream),
          "counts");
    d.record(6);
    check(cudaEventSynchronize(d.ev[6]), "describe");
  };
  finish();
  const int* counted = d.counters_host.ptr;
  if (counted[kSortedTotal] > d.sort_slots) {
    // More candidates in the strongest bins than the sort had places for
    // (many equal responses): room for them and a quarter more, and the
    // frame from the caps on again.
    d.sort_slots = std::min(d.capacity, round_up(counted[kSortedTotal] + counted[kSortedTotal] / 4));
    check(cudaMemsetAsync(counters + kSortedTotal, 0, sizeof(int), d.stream), "memset");
    d.record(3);
    finish();
  }
  int sorted = 0;
  for (int l = 0; l < L.n; ++l) sorted += counted[kSorted + l];
  if (sorted != counted[kSortedTotal] || counted[kSortedTotal] > d.sort_slots)
    throw std::logic_error("CUDA ORB: the caps' bins disagree");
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
  // The features take the descriptors' block with them.
  out.device.words = d.descriptors.get();
  out.device.owner = d.descriptors;
  timing_.upload_ms = d.elapsed(0, 1);
  timing_.pyramid_ms = d.elapsed(1, 2);
  timing_.corners_ms = d.elapsed(2, 3);
  timing_.caps_ms = d.elapsed(3, 4);
  timing_.select_ms = d.elapsed(4, 5);
  timing_.describe_ms = d.elapsed(5, 6);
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
  check(cudaMemcpyAsync(d.counters.ptr + kKept, &n, sizeof(int), cudaMemcpyHostToDevice, d.stream), "count");
  const int most = std::min(n, grid.limit);
  d.select(L, grid, d.ranked.ptr, d.ranked_fast.ptr, d.counters.ptr + kKept, n, most);
  d.download_keys(most);
  check(cudaStreamSynchronize(d.stream), "select");
  chosen.assign(d.chosen_keys_host.ptr, d.chosen_keys_host.ptr + *d.chosen_count_host.ptr);
}

}  // namespace aeromosaic::cuda
