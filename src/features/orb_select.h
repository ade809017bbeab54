// The parts of the ORB extractors that are the same whatever computes the
// pixels: the pyramid's geometry, each level's share of candidates, where a
// level pixel lies in the frame, and the grid selection. The portable
// extractor (orb_portable.cpp) and the CUDA one (cuda_orb.cpp) both use
// them, so they differ only in where the stages of orb_core.h run.
#pragma once

#include <cstdint>
#include <vector>

#include "core/host_device.h"
#include "features/orb.h"

namespace aeromosaic::orb {

constexpr int kMaxLevels = 16;

// The levels of a frame: level l is the frame at 1 / scale_factor^l, as long
// as it keeps more than 2 edge_threshold + 1 pixels each way.
struct Pyramid {
  int levels = 0;
  int width[kMaxLevels] = {};
  int height[kMaxLevels] = {};
  float scale[kMaxLevels] = {};  // frame pixels per level pixel
  // Candidates kept per level before the selection: its geometric share of
  // max_features (three times that with the grid on, for spares).
  int cap[kMaxLevels] = {};
  // Corners keep this far from a level's edges: edge_threshold, and never
  // less than the 19 px that rotated BRIEF's pattern reaches.
  int border = 0;
};
Pyramid plan_pyramid(const OrbOptions& options, int width, int height);

// The lower of the two FAST thresholds: detection runs at it, the selection
// tells weak corners from strong ones.
int detection_threshold(const OrbOptions& options);

// Where level pixel `p` of a level `level_size` pixels across lies in a
// frame `frame_size` pixels across, in frame pixels (the pixels' centres, as
// the resampling maps them).
AEROMOSAIC_HOST_DEVICE inline float frame_coordinate(int p, int frame_size, int level_size) {
  const float s = static_cast<float>(frame_size) / static_cast<float>(level_size);
  return (static_cast<float>(p) + 0.5f) * s - 0.5f;
}

// The grid selection's settings for a frame: `cols` x `rows` cells of
// `cell_width` x `cell_height` frame pixels, `quota` keypoints each, at most
// `limit` in all; a FAST score above `fast_threshold` makes a corner strong.
// With the grid off there is one cell and no quota: the strong corners by
// strength, at most `limit`.
struct GridPlan {
  int cols = 1, rows = 1, quota = 0, limit = 0, fast_threshold = 0;
  float cell_width = 0, cell_height = 0;
};
GridPlan plan_grid(const OrbOptions& options, int width, int height);

// The cell of a point in frame pixels (points outside go to the edge cells).
AEROMOSAIC_HOST_DEVICE inline int grid_cell(const GridPlan& g, float x, float y) {
  int cx = static_cast<int>(x / g.cell_width), cy = static_cast<int>(y / g.cell_height);
  cx = cx < 0 ? 0 : (cx >= g.cols ? g.cols - 1 : cx);
  cy = cy < 0 ? 0 : (cy >= g.rows ? g.rows - 1 : cy);
  return cy * g.cols + cx;
}

// A corner found on a level.
struct Candidate {
  float x, y;      // frame pixels
  int lx, ly;      // level pixels
  int level;
  int fast;        // FAST score
  float response;  // Harris
};
Candidate make_candidate(const Pyramid& pyramid, int level, int lx, int ly, int fast, float response);

// Stronger first: Harris response, then lower level, row, column.
bool stronger(const Candidate& a, const Candidate& b);

// The grid selection on candidates in `stronger` order: weak corners (FAST
// score between the low and the normal threshold) only in cells short of a
// quarter of their quota; then up to the quota per cell by strength, the rest
// by strength, at most max_features; `chosen` comes out in `stronger` order.
// The portable extractor runs it here; the CUDA one runs the same rule on the
// device (cuda::select_on_device), to the same candidates.
void select_candidates(const OrbOptions& options, int width, int height, const std::vector<Candidate>& sorted,
                       std::vector<Candidate>& chosen);

// ---- Candidates as 64-bit sort keys (the CUDA extractor's radix sorts) ----
// Harris responses as unsigned numbers that sort strongest first: the
// float's bits made monotonic, then inverted.
AEROMOSAIC_HOST_DEVICE inline std::uint32_t strongest_first(std::uint32_t float_bits) {
  const std::uint32_t ascending = (float_bits & 0x80000000u) ? ~float_bits : (float_bits | 0x80000000u);
  return ~ascending;
}
AEROMOSAIC_HOST_DEVICE inline std::uint32_t float_bits_of(std::uint32_t strongest_first_key) {
  const std::uint32_t ascending = ~strongest_first_key;
  return (ascending & 0x80000000u) ? (ascending & 0x7fffffffu) : ~ascending;
}
// Rows and columns take 14 bits: frames under 16384 pixels each way.
constexpr int kMaxKeySide = 1 << 14;
// (level, strength, row, column): sorted, each level's run in `stronger` order.
AEROMOSAIC_HOST_DEVICE inline std::uint64_t level_key(int level, std::uint32_t response_bits, int x, int y) {
  return (static_cast<std::uint64_t>(level) << 60) | (static_cast<std::uint64_t>(strongest_first(response_bits)) << 28) |
         (static_cast<std::uint64_t>(y) << 14) | static_cast<std::uint64_t>(x);
}
// The same candidate as (strength, level, row, column): sorted, `stronger` order.
AEROMOSAIC_HOST_DEVICE inline std::uint64_t rank_key(std::uint64_t level_key) {
  return (((level_key >> 28) & 0xffffffffull) << 32) | ((level_key >> 60) << 28) | (level_key & 0xfffffffull);
}
struct KeyFields {
  int level, x, y;
  std::uint32_t response_bits;
};
AEROMOSAIC_HOST_DEVICE inline KeyFields decode_rank_key(std::uint64_t k) {
  return {static_cast<int>((k >> 28) & 0xf), static_cast<int>(k & 0x3fff), static_cast<int>((k >> 14) & 0x3fff),
          float_bits_of(static_cast<std::uint32_t>(k >> 32))};
}

// The keypoint of a chosen candidate with its orientation.
inline Keypoint to_keypoint(const Pyramid& pyramid, const Candidate& c, float angle) {
  return Keypoint{c.x, c.y, 31.0f * pyramid.scale[c.level], angle, c.response, c.level};
}

}  // namespace aeromosaic::orb
