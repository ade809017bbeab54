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

#include "host_device.h"

namespace aeromosaic::orb {

// A borrowed 8-bit plane (row pitch `stride` bytes).
struct Plane {
  const std::uint8_t* data = nullptr;
  int width = 0;
  int height = 0;
  int stride = 0;
  AEROMOSAIC_HOST_DEVICE int at(int x, int y) const { return data[y * stride + x]; }
};

// FAST-9 on the 16-pixel Bresenham circle of radius 3: the point is a corner
// at threshold t when 9 contiguous circle pixels are all brighter than the
// centre by more than t, or all darker by more than t. Returns the score, the
// largest such margin (so the point is a corner for every t below it), or 0
// when it is no corner at `threshold`. Needs 3 px of border.
AEROMOSAIC_HOST_DEVICE inline int fast_score(const Plane& p, int x, int y, int threshold) {
  const int rx[16] = {0, 1, 2, 3, 3, 3, 2, 1, 0, -1, -2, -3, -3, -3, -2, -1};
  const int ry[16] = {-3, -3, -2, -1, 0, 1, 2, 3, 3, 3, 2, 1, 0, -1, -2, -3};
  const int c = p.at(x, y);
  // Any arc of 9 holds at least 2 of the 4 compass pixels: reject early.
  int bright = 0, dark = 0;
  for (int i = 0; i < 16; i += 4) {
    const int d = p.at(x + rx[i], y + ry[i]) - c;
    bright += d > threshold;
    dark += d < -threshold;
  }
  if (bright < 2 && dark < 2) return 0;
  int d[16];
  for (int i = 0; i < 16; ++i) d[i] = p.at(x + rx[i], y + ry[i]) - c;
  int best = 0;
  for (int s = 0; s < 16; ++s) {
    int lo = 255, hi = 255;  // smallest brightening and darkening over the arc
    for (int k = 0; k < 9; ++k) {
      const int v = d[(s + k) & 15];
      lo = v < lo ? v : lo;
      hi = -v < hi ? -v : hi;
    }
    const int m = lo > hi ? lo : hi;
    best = m > best ? m : best;
  }
  return best > threshold ? best : 0;
}

// The Harris measure det(M) - k trace(M)^2 over a 7x7 block of 3x3 Sobel
// gradients, normalised as cv::ORB does so responses compare with its own.
// Needs 4 px of border.
AEROMOSAIC_HOST_DEVICE inline float harris_response(const Plane& p, int x, int y) {
  constexpr int block = 7, r = block / 2;
  constexpr float k = 0.04f;
  int a = 0, b = 0, c = 0;
  for (int dy = -r; dy <= r; ++dy) {
    for (int dx = -r; dx <= r; ++dx) {
      const int px = x + dx, py = y + dy;
      const int ix = (p.at(px + 1, py) - p.at(px - 1, py)) * 2 + (p.at(px + 1, py - 1) - p.at(px - 1, py - 1)) +
                     (p.at(px + 1, py + 1) - p.at(px - 1, py + 1));
      const int iy = (p.at(px, py + 1) - p.at(px, py - 1)) * 2 + (p.at(px - 1, py + 1) - p.at(px - 1, py - 1)) +
                     (p.at(px + 1, py + 1) - p.at(px + 1, py - 1));
      a += ix * ix;
      b += iy * iy;
      c += ix * iy;
    }
  }
  const float scale = 1.0f / (4.0f * block * 255.0f);
  const float s4 = scale * scale * scale * scale;
  const float fa = static_cast<float>(a), fb = static_cast<float>(b), fc = static_cast<float>(c);
  return (fa * fb - fc * fc - k * (fa + fb) * (fa + fb)) * s4;
}

// Half-widths of the rows of the circular patch of radius 15 (the patch of
// the orientation and of the descriptor), symmetric in x and y.
struct CircleRows {
  static constexpr int kRadius = 15;
  int u[kRadius + 1];
};

inline CircleRows make_circle_rows() {
  CircleRows c{};
  const int R = CircleRows::kRadius;
  const int vmax = static_cast<int>(std::floor(R * std::sqrt(2.0) / 2 + 1));
  const int vmin = static_cast<int>(std::ceil(R * std::sqrt(2.0) / 2));
  for (int v = 0; v <= vmax && v <= R; ++v) c.u[v] = static_cast<int>(std::lround(std::sqrt(double(R * R - v * v))));
  // The rows past 45 degrees mirror the columns below it.
  for (int v = R, v0 = 0; v >= vmin; --v) {
    while (c.u[v0] == c.u[v0 + 1]) ++v0;
    c.u[v] = v0;
    ++v0;
  }
  return c;
}

// Orientation by intensity centroid: the angle, in degrees [0, 360), of the
// vector from the keypoint to the centroid of its circular patch. Needs 15 px
// of border.
AEROMOSAIC_HOST_DEVICE inline float ic_angle(const Plane& p, int x, int y, const CircleRows& rows) {
  const int R = CircleRows::kRadius;
  int m10 = 0, m01 = 0;
  for (int u = -R; u <= R; ++u) m10 += u * p.at(x + u, y);
  for (int v = 1; v <= R; ++v) {
    int vsum = 0;
    const int d = rows.u[v];
    for (int u = -d; u <= d; ++u) {
      const int plus = p.at(x + u, y + v), minus = p.at(x + u, y - v);
      vsum += plus - minus;
      m10 += u * (plus + minus);
    }
    m01 += v * vsum;
  }
  float deg = atan2f(static_cast<float>(m01), static_cast<float>(m10)) * (180.0f / 3.14159265358979f);
  if (deg < 0) deg += 360.0f;
  return deg >= 360.0f ? 0.0f : deg;
}

// Rotated BRIEF: 256 intensity comparisons of point pairs of `pattern` (4
// numbers x1, y1, x2, y2 per pair, pair 8i + k giving bit k of byte i), the
// pattern turned by `angle_deg`, sampled at the nearest pixel of the
// smoothed plane around (x, y). Needs 19 px of border.
AEROMOSAIC_HOST_DEVICE inline void rbrief(const Plane& smooth, int x, int y, float angle_deg,
                                          const std::int8_t* pattern, std::uint8_t* out32) {
  // Radians in float, cosine and sine in double rounded to float: the
  // rounding cv::ORB makes, so rotated points land on the same pixels.
  const float a = angle_deg * static_cast<float>(3.14159265358979323846 / 180.0);
  const float ca = static_cast<float>(cos(static_cast<double>(a)));
  const float sa = static_cast<float>(sin(static_cast<double>(a)));
  for (int i = 0; i < 32; ++i) {
    int byte = 0;
    for (int k = 0; k < 8; ++k) {
      const std::int8_t* t = pattern + (i * 8 + k) * 4;
      const int x1 = static_cast<int>(rintf(t[0] * ca - t[1] * sa));
      const int y1 = static_cast<int>(rintf(t[0] * sa + t[1] * ca));
      const int x2 = static_cast<int>(rintf(t[2] * ca - t[3] * sa));
      const int y2 = static_cast<int>(rintf(t[2] * sa + t[3] * ca));
      byte |= (smooth.at(x + x1, y + y1) < smooth.at(x + x2, y + y2)) << k;
    }
    out32[i] = static_cast<std::uint8_t>(byte);
  }
}

}  // namespace aeromosaic::orb
