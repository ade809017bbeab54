// Mosaic tiles in device memory, for a Canvas with the CUDA backend. The
// Canvas keeps the bookkeeping (which tile is where, least recently used
// order, the host memory limit and the spill file); a TileDevice only holds
// pixels in numbered slots and runs the per-pixel work on them. No OpenCV or
// CUDA types, so both the engine and the kernels include it.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "host_device.h"

namespace aeromosaic {

// One step of blending a warped pixel into a tile pixel, the same on the host
// and the device. `colour`/`weight` are the tile's, `sample` the warped
// frame's colour and `a` its feather weight (bilinear, so it fades at the
// frame's edge: below 0.5 the colour is mixed with the black border and is
// not used).
AEROMOSAIC_HOST_DEVICE inline void blend_pixel(std::uint8_t* colour, float& weight, const std::uint8_t* sample, float a,
                                               bool overwrite) {
  if (a < 0.5f) return;
  if (overwrite || weight <= 0.f) {
    colour[0] = sample[0];
    colour[1] = sample[1];
    colour[2] = sample[2];
    weight = a > 1e-3f ? a : 1e-3f;
    return;
  }
  const float s = a / (a + weight);
  for (int c = 0; c < 3; ++c) {
    const float v = float(colour[c]) + s * (float(sample[c]) - float(colour[c]));
    // Round half to even and saturate, as cv::saturate_cast<uchar>.
    const int r = int(rintf(v));
    colour[c] = std::uint8_t(r < 0 ? 0 : r > 255 ? 255 : r);
  }
  const float w = weight + a;
  weight = w < 1e6f ? w : 1e6f;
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
  // A tile on the device, for rendering: its world tile index and slot.
  struct Placed {
    std::int64_t key;  // the Canvas's tile key (ty << 32 | tx)
    int slot;
  };
  // Rendering world pixels [x0, x1) x [y0, y1) at `scale` with the region's
  // top-left at (at_x, at_y) of the output; the rectangle (out_x, out_y,
  // out_w, out_h) of the output is rendered.
  struct RenderJob {
    std::int64_t x0, y0, x1, y1;
    double scale, at_x, at_y;
    int out_x, out_y, out_w, out_h;
  };
  // Milliseconds of device time of the last warp and render.
  struct Timing {
    float upload_ms = 0, warp_ms = 0, render_ms = 0;
  };

  virtual ~TileDevice() = default;
  // How many tiles fit under the device memory limit.
  virtual int capacity() const = 0;
  // Slots with device memory behind them now (memory follows use).
  virtual int allocated() const = 0;
  virtual std::size_t bytes_per_tile() const = 0;
  // A new tile: colour 0 and weight 0.
  virtual void clear(int slot) = 0;
  virtual void upload(int slot, const HostTile& tile) = 0;
  // Waits for the slot's pending work and copies its pixels to the host.
  virtual void download(int slot, const HostTile& tile) = 0;
  // Warps a BGR frame (host memory) into every job's tile in one launch,
  // blending with blend_pixel.
  virtual void warp(const std::uint8_t* bgr, std::size_t stride, int width, int height,
                    const std::vector<WarpJob>& jobs, bool overwrite) = 0;
  // Renders the device's tiles (`placed`, sorted by key) into `bgra`
  // (out_w x out_h, `stride` bytes a row): each output pixel is the mean of
  // up to 8 x 8 world samples of its footprint, alpha 255 where a sample fell
  // on a tile of `placed`, 0 elsewhere (left to the host).
  virtual void render(const RenderJob& job, const std::vector<Placed>& placed, std::uint8_t* bgra,
                      std::size_t stride) = 0;
  virtual const Timing& timing() const = 0;
};

// Tiles of `tile_size` px in at most `memory_limit` bytes of the CUDA
// device's memory. Throws std::runtime_error without a usable device, or
// when not even one tile fits.
std::unique_ptr<TileDevice> make_cuda_tile_device(int tile_size, std::size_t memory_limit);

}  // namespace aeromosaic
