// ORB's stages as plain functions on 8-bit image planes, one pixel or one
// keypoint at a time: the portable extractor (orb_portable.cpp) runs them on
// the CPU, and CUDA kernels can run the same code one thread per pixel or
// keypoint. No OpenCV here.
//
// The stages follow Rublee et al., "ORB: an efficient alternative to SIFT or
// SURF" (ICCV 2011): FAST-9 corners (Rosten and Drummond, 2006) ranked by the
// Harris measure, orientation by intensity centroid, and rotated BRIEF with
// the paper's learned 256 test pairs (orb_pattern.h).
#pragma once

#include <cmath>
#include <cstdint>

#include "core/host_device.h"

namespace aeromosaic::orb {

// A borrowed 8-bit plane (row pitch `stride` bytes).
struct Plane {
  const std::uint8_t* data = nullptr;
  int width = 0;
  int height = 0;
  int stride = 0;
  AEROMOSAIC_HOST_DEVICE int at(int x, int y) const { return data[y * stride + x]; }
};

// Whether a 16-bit circle mask has 9 contiguous set bits, wrapping around:
// bit s of `run` ends up set when bits s .. s + 8 of the doubled mask are.
AEROMOSAIC_HOST_DEVICE inline bool has_arc_of_9(unsigned mask16) {
  const unsigned m = mask16 | (mask16 << 16);
  unsigned run = m & (m >> 1);  // 2 in a row
  run &= run >> 2;              // 4
  run &= run >> 4;              // 8
  run &= m >> 8;                // 9
  return (run & 0xffffu) != 0;
}

// FAST-9 on the 16-pixel Bresenham circle of radius 3: the point is a corner
// at threshold t when 9 contiguous circle pixels are all brighter than the
// centre by more than t, or all darker by more than t. Returns the score, the
// largest such margin (so the point is a corner for every t below it), or 0
// when it is no corner at `threshold`. Needs 3 px of border.
//
// An arc's margins come from its darkest and brightest pixel (min - centre,
// centre - max), never from negated differences: ptxas (CUDA 12.8 to 13.x)
// fuses a negation feeding a chain of integer min/max into one 3-input
// instruction and drops the negation, and on a Hopper GPU every darker-arc
// corner then went missing (pytorch/pytorch#190973 reports the same fusion).
AEROMOSAIC_HOST_DEVICE inline int fast_score(const Plane& p, int x, int y, int threshold) {
  const int rx[16] = {0, 1, 2, 3, 3, 3, 2, 1, 0, -1, -2, -3, -3, -3, -2, -1};
  const int ry[16] = {-3, -3, -2, -1, 0, 1, 2, 3, 3, 3, 2, 1, 0, -1, -2, -3};
  const int c = p.at(x, y);
  // Any arc of 9 holds at least 2 of the 4 compass pixels: reject early.
  int bright = 0, dark = 0;
  for (int i = 0; i < 16; i += 4) {
    const int v = p.at(x + rx[i], y + ry[i]);
    bright += v > c + threshold;
    dark += v < c - threshold;
  }
  if (bright < 2 && dark < 2) return 0;
  // Which circle pixels are brighter or darker past the threshold; without 9
  // contiguous ones of either kind the score below cannot pass it.
  int ring[16];
  unsigned brighter_mask = 0, darker_mask = 0;
  for (int i = 0; i < 16; ++i) {
    ring[i] = p.at(x + rx[i], y + ry[i]);
    brighter_mask |= static_cast<unsigned>(ring[i] > c + threshold) << i;
    darker_mask |= static_cast<unsigned>(ring[i] < c - threshold) << i;
  }
  if (!has_arc_of_9(brighter_mask) && !has_arc_of_9(darker_mask)) return 0;
  // Over all arcs: the brightest darkest pixel, and the darkest brightest one.
  int lo_best = 0, hi_best = 255;
  for (int s = 0; s < 16; ++s) {
    int lo = 255, hi = 0;
    for (int k = 0; k < 9; ++k) {
      const int v = ring[(s + k) & 15];
      lo = v < lo ? v : lo;
      hi = v > hi ? v : hi;
    }
    lo_best = lo > lo_best ? lo : lo_best;
    hi_best = hi < hi_best ? hi : hi_best;
  }
  const int brighter = lo_best - c, darker = c - hi_best;
  const int best = brighter > darker ? brighter : darker;
  return best > threshold ? best : 0;
}

// The Harris measure det(M) - k trace(M)^2 over a 7x7 block of 3x3 Sobel
// gradients, normalised as cv::ORB does so responses compare with its own.
// Needs 4 px of border. In parts, so the block's rows can be summed apart:
// row dy (-3..3) adds its sums of Ix^2, Iy^2 and Ix Iy (integers, in any
// order), and harris_measure turns the block's sums into the response.
constexpr int kHarrisRadius = 3;
AEROMOSAIC_HOST_DEVICE inline void harris_row(const Plane& p, int x, int y, int dy, int& a, int& b, int& c) {
  const int py = y + dy;
  for (int dx = -kHarrisRadius; dx <= kHarrisRadius; ++dx) {
    const int px = x + dx;
    const int ix = (p.at(px + 1, py) - p.at(px - 1, py)) * 2 + (p.at(px + 1, py - 1) - p.at(px - 1, py - 1)) +
                   (p.at(px + 1, py + 1) - p.at(px - 1, py + 1));
    const int iy = (p.at(px, py + 1) - p.at(px, py - 1)) * 2 + (p.at(px - 1, py + 1) - p.at(px - 1, py - 1)) +
                   (p.at(px + 1, py + 1) - p.at(px + 1, py - 1));
    a += ix * ix;
    b += iy * iy;
    c += ix * iy;
  }
}

AEROMOSAIC_HOST_DEVICE inline float harris_measure(int a, int b, int c) {
  constexpr int block = 2 * kHarrisRadius + 1;
  constexpr float k = 0.04f;
  const float scale = 1.0f / (4.0f * block * 255.0f);
  const float s4 = scale * scale * scale * scale;
  const float fa = static_cast<float>(a), fb = static_cast<float>(b), fc = static_cast<float>(c);
  return (fa * fb - fc * fc - k * (fa + fb) * (fa + fb)) * s4;
}

AEROMOSAIC_HOST_DEVICE inline float harris_response(const Plane& p, int x, int y) {
  int a = 0, b = 0, c = 0;
  for (int dy = -kHarrisRadius; dy <= kHarrisRadius; ++dy) harris_row(p, x, y, dy, a, b, c);
  return harris_measure(a, b, c);
}

// Half-widths of the rows of the circular patch of radius 15 (the patch of
// the orientation and of the descriptor), symmetric in x and y.
struct CircleRows {
  static constexpr int kRadius = 15;
  int u[kRadius + 1];
};

// The half-widths u[0..radius] of the rows of a circular patch of `radius`,
// symmetric in x and y (cv::ORB's rule for its patch of radius patchSize / 2).
inline void circle_half_widths(int radius, int* u) {
  const int R = radius;
  const int vmax = static_cast<int>(std::floor(R * std::sqrt(2.0) / 2 + 1));
  const int vmin = static_cast<int>(std::ceil(R * std::sqrt(2.0) / 2));
  for (int v = 0; v <= vmax && v <= R; ++v) u[v] = static_cast<int>(std::lround(std::sqrt(double(R * R - v * v))));
  // The rows past 45 degrees mirror the columns below it.
  for (int v = R, v0 = 0; v >= vmin; --v) {
    while (u[v0] == u[v0 + 1]) ++v0;
    u[v] = v0;
    ++v0;
  }
}

inline CircleRows make_circle_rows() {
  CircleRows c{};
  circle_half_widths(CircleRows::kRadius, c.u);
  return c;
}

// One row of the intensity-centroid moments over the patch of half-widths
// u: row v (0 the centre row, else rows +v and -v together) adds to m10
// (sum of u I) and m01 (sum of v I). Integer sums, so rows may be added in
// any order.
AEROMOSAIC_HOST_DEVICE inline void ic_moments_row(const Plane& p, int x, int y, const int* half_widths, int v,
                                                  int& m10, int& m01) {
  const int d = half_widths[v];
  if (v == 0) {
    for (int u = -d; u <= d; ++u) m10 += u * p.at(x + u, y);
    return;
  }
  int vsum = 0;
  for (int u = -d; u <= d; ++u) {
    const int plus = p.at(x + u, y + v), minus = p.at(x + u, y - v);
    vsum += plus - minus;
    m10 += u * (plus + minus);
  }
  m01 += v * vsum;
}
AEROMOSAIC_HOST_DEVICE inline void ic_moments_row(const Plane& p, int x, int y, const CircleRows& rows, int v,
                                                  int& m10, int& m01) {
  ic_moments_row(p, x, y, rows.u, v, m10, m01);
}

// The centroid's direction in degrees [0, 360).
AEROMOSAIC_HOST_DEVICE inline float ic_angle_from_moments(int m10, int m01) {
  float deg = atan2f(static_cast<float>(m01), static_cast<float>(m10)) * (180.0f / 3.14159265358979f);
  if (deg < 0) deg += 360.0f;
  return deg >= 360.0f ? 0.0f : deg;
}

// Orientation by intensity centroid: the angle, in degrees [0, 360), of the
// vector from the keypoint to the centroid of its circular patch (radius 15,
// rows.u[0] == 15). Needs 15 px of border.
AEROMOSAIC_HOST_DEVICE inline float ic_angle(const Plane& p, int x, int y, const CircleRows& rows) {
  int m10 = 0, m01 = 0;
  for (int v = 0; v <= CircleRows::kRadius; ++v) ic_moments_row(p, x, y, rows, v, m10, m01);
  return ic_angle_from_moments(m10, m01);
}

// Cosine and sine of the pattern's rotation: radians in float, cosine and
// sine in double rounded to float, the rounding cv::ORB makes, so rotated
// points land on the same pixels.
struct Rotation {
  float c, s;
};
AEROMOSAIC_HOST_DEVICE inline Rotation brief_rotation(float angle_deg) {
  const float a = angle_deg * static_cast<float>(3.14159265358979323846 / 180.0);
  return {static_cast<float>(cos(static_cast<double>(a))), static_cast<float>(sin(static_cast<double>(a)))};
}

// Byte i of the rotated BRIEF descriptor: pairs 8i .. 8i + 7 of `pattern`.
AEROMOSAIC_HOST_DEVICE inline std::uint8_t rbrief_byte(const Plane& smooth, int x, int y, Rotation r,
                                                       const std::int8_t* pattern, int i) {
  int byte = 0;
  for (int k = 0; k < 8; ++k) {
    const std::int8_t* t = pattern + (i * 8 + k) * 4;
    const int x1 = static_cast<int>(rintf(t[0] * r.c - t[1] * r.s));
    const int y1 = static_cast<int>(rintf(t[0] * r.s + t[1] * r.c));
    const int x2 = static_cast<int>(rintf(t[2] * r.c - t[3] * r.s));
    const int y2 = static_cast<int>(rintf(t[2] * r.s + t[3] * r.c));
    byte |= (smooth.at(x + x1, y + y1) < smooth.at(x + x2, y + y2)) << k;
  }
  return static_cast<std::uint8_t>(byte);
}

// Rotated BRIEF: 256 intensity comparisons of point pairs of `pattern` (4
// numbers x1, y1, x2, y2 per pair, pair 8i + k giving bit k of byte i), the
// pattern turned by `angle_deg`, sampled at the nearest pixel of the
// smoothed plane around (x, y). Needs 19 px of border.
AEROMOSAIC_HOST_DEVICE inline void rbrief(const Plane& smooth, int x, int y, float angle_deg,
                                          const std::int8_t* pattern, std::uint8_t* out32) {
  const Rotation r = brief_rotation(angle_deg);
  for (int i = 0; i < 32; ++i) out32[i] = rbrief_byte(smooth, x, y, r, pattern, i);
}

// ---- The pyramid, in integers so every device computes the same pixels ----

// Each level is resampled bilinearly from the one above it (as cv::ORB
// builds its pyramid, so every step smooths a little and the coarse levels
// do not alias). Column (or row) i of a level `dst` pixels across samples
// the level above, `src` across, at its centre mapped there: (i + 0.5) src /
// dst - 0.5, clamped at 0, in 1/2048ths of a pixel as an exact integer
// quotient. A level's columns and rows each take one such position, so it
// is computed once per column and once per row. Centre-to-centre maps
// compose, so a level pixel lies in the frame where frame_coordinate() says.
AEROMOSAIC_HOST_DEVICE inline int resample_position(int i, int src, int dst) {
  const long long q = ((2LL * i + 1) * src - dst) * 1024 / dst;
  return q < 0 ? 0 : static_cast<int>(q);
}

// The level pixel whose column and row sample `src` at (qx, qy)
// (resample_position), weights in 1/2048ths, clamped at the far edges.
AEROMOSAIC_HOST_DEVICE inline std::uint8_t resample(const Plane& src, int qx, int qy) {
  const int x0 = qx >> 11, y0 = qy >> 11;
  const int wx = qx & 2047, wy = qy & 2047;
  const int x1 = x0 + 1 < src.width ? x0 + 1 : src.width - 1;
  const int y1 = y0 + 1 < src.height ? y0 + 1 : src.height - 1;
  const int top = src.at(x0, y0) * (2048 - wx) + src.at(x1, y0) * wx;
  const int bottom = src.at(x0, y1) * (2048 - wx) + src.at(x1, y1) * wx;
  return static_cast<std::uint8_t>((top * (2048 - wy) + bottom * wy + (1 << 21)) >> 22);
}

// The descriptor's smoothing: a 7-tap Gaussian of sigma 2 (exp(-t^2 / 8)
// for t = 0..3 normalised, in 1/256ths: 54, 49, 34, 18), separable, borders
// reflected without repeating the edge pixel. A row pass to 16 bits, then a
// column pass rounding back to 8 bits: exact integers.
constexpr int kBlurRadius = 3;
AEROMOSAIC_HOST_DEVICE inline int blur_tap(int t) { return t == 0 ? 54 : t == 1 ? 49 : t == 2 ? 34 : 18; }
AEROMOSAIC_HOST_DEVICE inline int reflect101(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

AEROMOSAIC_HOST_DEVICE inline std::uint16_t blur_row_pixel(const Plane& p, int x, int y) {
  int sum = 0;
  for (int t = -kBlurRadius; t <= kBlurRadius; ++t) sum += blur_tap(t < 0 ? -t : t) * p.at(reflect101(x + t, p.width), y);
  return static_cast<std::uint16_t>(sum);
}

// `rows`: the row pass, `pitch` elements per row, `height` rows.
AEROMOSAIC_HOST_DEVICE inline std::uint8_t blur_column_pixel(const std::uint16_t* rows, int pitch, int height, int x,
                                                             int y) {
  int sum = 0;
  for (int t = -kBlurRadius; t <= kBlurRadius; ++t)
    sum += blur_tap(t < 0 ? -t : t) * rows[reflect101(y + t, height) * pitch + x];
  return static_cast<std::uint8_t>((sum + (1 << 15)) >> 16);
}

// 3x3 non-maximum suppression on a score map (0: no corner): a local maximum,
// and of equal neighbours the first in raster order.
AEROMOSAIC_HOST_DEVICE inline bool local_maximum(const std::uint8_t* score, int pitch, int x, int y) {
  const int s = score[y * pitch + x];
  if (s == 0) return false;
  for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx) {
      if (!dx && !dy) continue;
      const int n = score[(y + dy) * pitch + (x + dx)];
      if ((dy < 0 || (dy == 0 && dx < 0)) ? !(s > n) : !(s >= n)) return false;
    }
  return true;
}

}  // namespace aeromosaic::orb
