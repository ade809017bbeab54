// Mosaic tiles in device memory, for a Canvas with the CUDA backend. The
// Canvas keeps the bookkeeping (which tile is where, least recently used
// order, the host memory limit and the spill file); a TileDevice only holds
// pixels in numbered slots and runs the per-pixel work on them, with the
// functions below, which the kernels and the host share. No OpenCV or CUDA
// types, so both the engine and the kernels include it.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/host_device.h"
#include "core/image.h"

namespace aeromosaic {

// Rounded half to even and saturated, as cv::saturate_cast<uchar>.
AEROMOSAIC_HOST_DEVICE inline std::uint8_t saturate_u8(float v) {
  const int r = int(rintf(v));
  return std::uint8_t(r < 0 ? 0 : r > 255 ? 255 : r);
}

// How overlapping frames combine (mosaicstitch's `blend`).
enum class BlendMode : std::uint8_t {
  Overwrite,  // the newest frame wins wherever it has pixels
  Feather,    // running average weighted by distance to the frame's edge
  Nadir,      // each pixel from the frame that sees it most directly, seams blended narrowly
};

// Score units (about twice the pixels across a seam) over which two frames
// whose nadir scores are close share a pixel: seams a few pixels wide.
constexpr float kSeamBand = 32.f;
// The nadir score's fall towards a frame's edge, per pixel of the distance
// to it: a frame's margin yields to a neighbour that sees the place nearer
// its centre, so its edge (and its vignetting) is no seam.
constexpr float kSeamEdgeSlope = 4.f;
// Overlap sums sample every kOverlapStride-th tile pixel each way.
constexpr int kOverlapStride = 8;

// What a warp does with each frame sample: the blend, the frame's gain per
// channel (B, G, R) and the radial vignetting it corrects, the frame's
// brightness falling to 1 + vignetting of the centre's at its corners
// (1 + k r^2, r = 1 at the corners).
struct WarpParams {
  BlendMode blend = BlendMode::Feather;
  float gain[3] = {1.f, 1.f, 1.f};
  float vignetting = 0.f;
  AEROMOSAIC_HOST_DEVICE bool corrects() const {
    return gain[0] != 1.f || gain[1] != 1.f || gain[2] != 1.f || vignetting != 0.f;
  }
};

// One step of blending a warped pixel into a tile pixel. `colour`/`weight`
// are the tile's, `sample` the warped frame's colour and `a` its weight:
// the feather weight (bilinear, so it fades at the frame's edge: below 0.5
// the colour is mixed with the black border and is not used), or with
// Nadir its nadir_score(). Nadir keeps the highest score seen in `weight`:
// a sample scoring kSeamBand / 2 above it replaces the pixel, one as far
// below leaves it, and in between they mix in proportion.
AEROMOSAIC_HOST_DEVICE inline void blend_pixel(std::uint8_t* colour, float& weight, const std::uint8_t* sample, float a,
                                               BlendMode mode) {
  if (a < 0.5f) return;
  if (mode == BlendMode::Overwrite || weight <= 0.f) {
    colour[0] = sample[0];
    colour[1] = sample[1];
    colour[2] = sample[2];
    weight = a > 1e-3f ? a : 1e-3f;
    return;
  }
  float s;
  if (mode == BlendMode::Nadir) {
    s = 0.5f + (a - weight) / kSeamBand;
    s = s < 0.f ? 0.f : s > 1.f ? 1.f : s;
  } else {
    s = a / (a + weight);
  }
  for (int c = 0; c < 3; ++c) {
    colour[c] = saturate_u8(float(colour[c]) + s * (float(sample[c]) - float(colour[c])));
  }
  if (mode == BlendMode::Nadir) {
    weight = a > weight ? a : weight;
    return;
  }
  const float w = weight + a;
  weight = w < 1e6f ? w : 1e6f;
}

// Pixel (x, y) of the frame (inside it) as BGR. Luma alone gives grey
// (as GRAY2BGR); YUV takes the chroma of the pixel's 2x2 block (as
// cv::cvtColor does) and the standard's equations for `yuv`:
// R = Y + 2 (1 - Kr) Cr, B = Y + 2 (1 - Kb) Cb,
// G = Y - (2 Kb (1 - Kb) Cb + 2 Kr (1 - Kr) Cr) / (1 - Kr - Kb),
// Y, Cb, Cr first scaled from the studio range where it is used.
AEROMOSAIC_HOST_DEVICE inline void frame_pixel(const FrameView& f, int x, int y, std::uint8_t* bgr) {
  if (f.layout == FrameLayout::Bgr) {
    const std::uint8_t* p = f.plane[0] + std::size_t(y) * f.pitch[0] + 3 * std::size_t(x);
    bgr[0] = p[0];
    bgr[1] = p[1];
    bgr[2] = p[2];
    return;
  }
  const std::uint8_t luma = f.plane[0][std::size_t(y) * f.pitch[0] + std::size_t(x)];
  if (f.layout == FrameLayout::Gray) {
    bgr[0] = bgr[1] = bgr[2] = luma;
    return;
  }
  const std::size_t cx = std::size_t(x >> 1), cy = std::size_t(y >> 1);
  int u, v;
  if (f.layout == FrameLayout::Nv12) {
    const std::uint8_t* c = f.plane[1] + cy * f.pitch[1] + 2 * cx;
    u = c[0];
    v = c[1];
  } else {
    u = f.plane[1][cy * f.pitch[1] + cx];
    v = f.plane[2][cy * f.pitch[2] + cx];
  }
  float Y, Cb, Cr;
  if (f.yuv.full_range) {
    Y = float(luma);
    Cb = float(u - 128);
    Cr = float(v - 128);
  } else {
    Y = float(int(luma) - 16) * (255.f / 219.f);
    Cb = float(u - 128) * (255.f / 224.f);
    Cr = float(v - 128) * (255.f / 224.f);
  }
  const float kr = f.yuv.kr, kb = f.yuv.kb, kg = 1.f - kr - kb;
  const float r = Y + 2.f * (1.f - kr) * Cr;
  const float b = Y + 2.f * (1.f - kb) * Cb;
  const float g = Y - (2.f * kb * (1.f - kb) * Cb + 2.f * kr * (1.f - kr) * Cr) / kg;
  bgr[0] = saturate_u8(b);
  bgr[1] = saturate_u8(g);
  bgr[2] = saturate_u8(r);
}

// The feather weight of frame pixel (x, y): 1 + its distance to the
// nearest frame edge inside the frame, 0 outside (a constant 0 border).
AEROMOSAIC_HOST_DEVICE inline float feather_weight(int x, int y, int w, int h) {
  if (x < 0 || y < 0 || x >= w || y >= h) return 0.f;
  const int dy = y < h - 1 - y ? y : h - 1 - y, dx = x < w - 1 - x ? x : w - 1 - x;
  return 1.f + float(dx < dy ? dx : dy);
}

// Where tile pixel (x, y) samples the frame (w x h px) in a warp: the
// point `m` (tile px -> frame px, row-major) maps it to, in 1/32 px, as
// cv::warpPerspective maps it (pixel centres at integers; one division,
// 32 / Z, then rounding to nearest). False where the point is behind the
// camera or outside (-1, w) x (-1, h), where bilinear sampling with a
// constant 0 border gives no weight.
AEROMOSAIC_HOST_DEVICE inline bool warp_point(const double* m, int x, int y, int w, int h, long long& qx,
                                              long long& qy) {
  const double Z = m[6] * x + m[7] * y + m[8];
  if (!(Z > 0.0)) return false;
  const double k = 32.0 / Z;
  const double px = (m[0] * x + m[1] * y + m[2]) * k, py = (m[3] * x + m[4] * y + m[5]) * k;
  if (!(px > -32.0 && py > -32.0 && px < 32.0 * w && py < 32.0 * h)) return false;
  qx = llrint(px);
  qy = llrint(py);
  return true;
}

// The bilinear weights of the four frame pixels around the 1/32 px point
// (qx, qy): (x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1).
AEROMOSAIC_HOST_DEVICE inline void bilinear_taps(long long qx, long long qy, int& x0, int& y0, float w4[4]) {
  x0 = int(qx >> 5);
  y0 = int(qy >> 5);
  const float fx = float(qx & 31) / 32.f, fy = float(qy & 31) / 32.f;
  w4[0] = (1.f - fx) * (1.f - fy);
  w4[1] = fx * (1.f - fy);
  w4[2] = (1.f - fx) * fy;
  w4[3] = fx * fy;
}

// The feather weight sampled with those taps (0 outside the frame).
AEROMOSAIC_HOST_DEVICE inline float feather_sample(int x0, int y0, const float w4[4], int w, int h) {
  float a = 0.f;
  for (int k = 0; k < 4; ++k) a += w4[k] * feather_weight(x0 + (k & 1), y0 + (k >> 1), w, h);
  return a;
}

// The frame (w x h px) point (qx, qy) in 1/32 px against its centre:
// its offset (dx, dy) in px, and the square of the half diagonal.
AEROMOSAIC_HOST_DEVICE inline void centre_offset(long long qx, long long qy, int w, int h, float& dx, float& dy,
                                                 float& corner2) {
  const float cx = 0.5f * float(w - 1), cy = 0.5f * float(h - 1);
  dx = float(qx) * (1.f / 32.f) - cx;
  dy = float(qy) * (1.f / 32.f) - cy;
  corner2 = cx * cx + cy * cy;
}

// How directly the frame sees its point (qx, qy) (1/32 px) whose feather
// weight is `feather`: 1 + the half diagonal less the distance to the
// frame's centre (a nadir camera's view angle grows with that distance),
// at most kSeamEdgeSlope times the feather weight near the edges; 0 where
// the feather weight gives no sample. Higher wins (blend_pixel with Nadir).
AEROMOSAIC_HOST_DEVICE inline float nadir_score(long long qx, long long qy, int w, int h, float feather) {
  if (feather < 0.5f) return 0.f;
  float dx, dy, corner2;
  centre_offset(qx, qy, w, h, dx, dy, corner2);
  const float centre = 1.f + (sqrtf(corner2) - sqrtf(dx * dx + dy * dy));
  const float edge = kSeamEdgeSlope * feather;
  return centre < edge ? centre : edge;
}

// The radial vignetting of the frame at (qx, qy): 1 + k r^2, r = 1 at the
// corners.
AEROMOSAIC_HOST_DEVICE inline float vignetting_at(long long qx, long long qy, int w, int h, float k) {
  float dx, dy, corner2;
  centre_offset(qx, qy, w, h, dx, dy, corner2);
  return 1.f + k * ((dx * dx + dy * dy) / corner2);
}

// A sample of the frame at its point (qx, qy) made ready to blend: its
// colour times the gain and over the vignetting, and with Nadir its weight
// `a` (the feather weight) turned into its nadir_score().
AEROMOSAIC_HOST_DEVICE inline void prepare_sample(const WarpParams& p, long long qx, long long qy, int w, int h,
                                                  std::uint8_t* sample, float& a) {
  if (a < 0.5f) return;
  if (p.corrects()) {
    const float shade = p.vignetting != 0.f ? vignetting_at(qx, qy, w, h, p.vignetting) : 1.f;
    for (int c = 0; c < 3; ++c) sample[c] = saturate_u8(float(sample[c]) * (p.gain[c] / shade));
  }
  if (p.blend == BlendMode::Nadir) a = nadir_score(qx, qy, w, h, a);
}

// The frame's colour and feather weight at tile pixel (x, y) of a warp by
// `m`, sampled bilinearly at its warp_point() (qx, qy); false where there
// is no point.
AEROMOSAIC_HOST_DEVICE inline bool sample_frame(const FrameView& f, const double* m, int x, int y, long long& qx,
                                                long long& qy, std::uint8_t* sample, float& a) {
  if (!warp_point(m, x, y, f.width, f.height, qx, qy)) return false;
  int x0, y0;
  float w4[4];
  bilinear_taps(qx, qy, x0, y0, w4);
  float c[3] = {0.f, 0.f, 0.f};
  for (int k = 0; k < 4; ++k) {
    const int px = x0 + (k & 1), py = y0 + (k >> 1);
    if (px < 0 || py < 0 || px >= f.width || py >= f.height) continue;
    std::uint8_t p[3];
    frame_pixel(f, px, py, p);
    c[0] += w4[k] * p[0];
    c[1] += w4[k] * p[1];
    c[2] += w4[k] * p[2];
  }
  for (int k = 0; k < 3; ++k) sample[k] = saturate_u8(c[k]);
  a = feather_sample(x0, y0, w4, f.width, f.height);
  return true;
}

// Tile pixel (x, y) of one warp: the frame's colour and feather weight
// sampled bilinearly at its warp_point(), prepared (prepare_sample()), then
// blended into `colour`/`weight`.
AEROMOSAIC_HOST_DEVICE inline void warp_pixel(const FrameView& f, const double* m, int x, int y, std::uint8_t* colour,
                                              float& weight, const WarpParams& p) {
  long long qx, qy;
  std::uint8_t sample[3];
  float a;
  if (!sample_frame(f, m, x, y, qx, qy, sample, a)) return;
  prepare_sample(p, qx, qy, f.width, f.height, sample, a);
  blend_pixel(colour, weight, sample, a, p.blend);
}

// What exposure compensation measures where a frame overlaps the mosaic:
// the number of tile pixels both cover (neither dark nor saturated in any
// channel), and per channel the sums of the frame's colour there (over
// its vignetting, rounded: integers, so any order of summing gives the
// same) and of the mosaic's.
struct OverlapSums {
  unsigned long long n = 0;
  unsigned long long frame[3] = {0, 0, 0}, mosaic[3] = {0, 0, 0};
};

// Tile pixel (x, y) (a multiple of kOverlapStride each way) of a warp by
// `m` into a tile pixel `colour`/`weight`: whether it counts, and if so the
// frame's colour over its vignetting `k` into `frame_bgr`.
AEROMOSAIC_HOST_DEVICE inline bool overlap_pixel(const FrameView& f, const double* m, int x, int y,
                                                 const std::uint8_t* colour, float weight, float k,
                                                 std::uint8_t* frame_bgr) {
  if (weight <= 0.f) return false;
  long long qx, qy;
  float a;
  if (!sample_frame(f, m, x, y, qx, qy, frame_bgr, a) || a < 0.5f) return false;
  const float shade = k != 0.f ? vignetting_at(qx, qy, f.width, f.height, k) : 1.f;
  for (int c = 0; c < 3; ++c) {
    if (frame_bgr[c] < 8 || frame_bgr[c] > 247 || colour[c] < 8 || colour[c] > 247) return false;
    frame_bgr[c] = saturate_u8(float(frame_bgr[c]) / shade);
  }
  return true;
}

// A tile of a render: its tile_key() and its colour
// pixels, null for a tile that is not on the device (the host draws it).
struct PlacedTile {
  std::int64_t key;
  const std::uint8_t* colour;
};

// Rendering world pixels [x0, x1) x [y0, y1) at `scale` with the region's
// top-left at (at_x, at_y) of the output; the rectangle (out_x, out_y,
// out_w, out_h) of the output is rendered.
struct RenderJob {
  std::int64_t x0, y0, x1, y1;
  double scale, at_x, at_y;
  int out_x, out_y, out_w, out_h;
};

AEROMOSAIC_HOST_DEVICE inline std::int64_t floor_div_i64(std::int64_t a, std::int64_t b) {
  std::int64_t q = a / b;
  if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
  return q;
}

// The Canvas's key of tile (tx, ty): indices fit 32 bits (a warp refuses
// frames beyond), ty in the high word, tx in the low one, shifted as
// unsigned (a negative shift is undefined).
AEROMOSAIC_HOST_DEVICE inline std::int64_t tile_key(std::int64_t tx, std::int64_t ty) {
  return static_cast<std::int64_t>((static_cast<std::uint64_t>(ty) << 32) ^
                                   (static_cast<std::uint64_t>(tx) & 0xffffffffULL));
}

// Pixel (x, y) of a render's rectangle into `o` (BGRA): the mean of up to
// 8 x 8 samples of the pixel's world footprint over `placed` (sorted by
// key). Samples on host tiles are left out (the host draws those tiles over
// the result), samples on no tile count as black (the host's uncovered
// area); alpha 255 where a sample fell on a device tile, else 0.
AEROMOSAIC_HOST_DEVICE inline void render_pixel(const RenderJob& r, const PlacedTile* placed, int n, int tile, int x,
                                                int y, std::uint8_t* o) {
  o[3] = 0;
  const double ox = double(r.out_x + x), oy = double(r.out_y + y);
  const double ax = double(r.x0) + (ox - r.at_x) / r.scale, bx = double(r.x0) + (ox + 1.0 - r.at_x) / r.scale;
  const double ay = double(r.y0) + (oy - r.at_y) / r.scale, by = double(r.y0) + (oy + 1.0 - r.at_y) / r.scale;
  const double wx0 = ax > double(r.x0) ? ax : double(r.x0), wx1 = bx < double(r.x1) ? bx : double(r.x1);
  const double wy0 = ay > double(r.y0) ? ay : double(r.y0), wy1 = by < double(r.y1) ? by : double(r.y1);
  if (!(wx1 > wx0 && wy1 > wy0)) return;
  const int cx = int(ceil(wx1 - wx0)), cy = int(ceil(wy1 - wy0));
  const int nx = cx < 1 ? 1 : cx > 8 ? 8 : cx, ny = cy < 1 ? 1 : cy > 8 ? 8 : cy;
  unsigned sum[3] = {0, 0, 0}, counted = 0, hits = 0;
  for (int j = 0; j < ny; ++j) {
    const std::int64_t wy = std::int64_t(floor(wy0 + (j + 0.5) * (wy1 - wy0) / ny));
    const std::int64_t ty = floor_div_i64(wy, tile);
    for (int i = 0; i < nx; ++i) {
      const std::int64_t wx = std::int64_t(floor(wx0 + (i + 0.5) * (wx1 - wx0) / nx));
      const std::int64_t tx = floor_div_i64(wx, tile);
      const std::int64_t key = tile_key(tx, ty);
      int lo = 0, hi = n;  // binary search for the key
      while (lo < hi) {
        const int mid = (lo + hi) / 2;
        if (placed[mid].key < key) lo = mid + 1;
        else hi = mid;
      }
      if (lo < n && placed[lo].key == key && !placed[lo].colour) continue;  // the host's tile
      ++counted;
      if (lo == n || placed[lo].key != key) continue;  // no tile: black
      ++hits;
      const std::uint8_t* p =
          placed[lo].colour + 3 * (std::size_t(wy - ty * tile) * std::size_t(tile) + std::size_t(wx - tx * tile));
      sum[0] += p[0];
      sum[1] += p[1];
      sum[2] += p[2];
    }
  }
  if (!hits) return;
  for (int c = 0; c < 3; ++c) o[c] = std::uint8_t((sum[c] + counted / 2) / counted);
  o[3] = 255;
}

class TileDevice {
 public:
  // A tile's pixels in host memory, the Canvas layout: colour 3 bytes per
  // pixel (BGR), weight one float per pixel (0 = empty), rows unpadded.
  struct HostTile {
    std::uint8_t* colour;
    float* weight;
  };
  // One tile of a warp: its slot and the homography from tile pixels to
  // frame pixels (row-major).
  struct WarpJob {
    int slot;
    double to_frame[9];
  };
  // A tile in a render: its tile_key() and its slot, -1 for a tile not on the device.
  struct Placed {
    std::int64_t key;
    int slot;
  };
  // Milliseconds of device time of the last warp and render.
  struct Timing {
    float upload_ms = 0, warp_ms = 0, render_ms = 0;
  };

  virtual ~TileDevice() = default;
  // How many tiles fit under the memory limit.
  virtual int capacity() const = 0;
  // Slots with memory behind them now (memory follows use).
  virtual int allocated() const = 0;
  virtual std::size_t bytes_per_tile() const = 0;
  // A new tile: colour 0 and weight 0.
  virtual void clear(int slot) = 0;
  virtual void upload(int slot, const HostTile& tile) = 0;
  // Waits for the slot's pending work and copies its pixels to the host.
  virtual void download(int slot, const HostTile& tile) = 0;
  // Whether warp() reads frames in CUDA device memory.
  virtual bool takes_device_memory() const = 0;
  // Warps a frame of any layout (in host memory, or device memory where
  // takes_device_memory()) into every job's tile with warp_pixel.
  virtual void warp(const FrameView& frame, const std::vector<WarpJob>& jobs, const WarpParams& params) = 0;
  // Adds the overlap_pixel() sums of the frame (vignetting k) over every
  // job's tile, on the grid of kOverlapStride, to `sums`.
  virtual void overlap(const FrameView& frame, const std::vector<WarpJob>& jobs, float k, OverlapSums& sums) = 0;
  // Renders with render_pixel (`placed` sorted by key) into BGRA pixels of
  // its own, out_w x out_h, rows unpadded, valid until the next render (the
  // CUDA tiles' are page-locked, so the copy back from the device runs at
  // full speed).
  virtual const std::uint8_t* render(const RenderJob& job, const std::vector<Placed>& placed) = 0;
  virtual const Timing& timing() const = 0;
};

// Tiles of `tile_size` px in at most `memory_limit` bytes of the CUDA
// device's memory. Throws std::runtime_error without a usable device, or
// when not even one tile fits.
std::unique_ptr<TileDevice> make_cuda_tile_device(int tile_size, std::size_t memory_limit);

}  // namespace aeromosaic
