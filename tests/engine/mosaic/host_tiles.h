// The device's per-pixel code (tile_device.h) run on the host: a TileDevice
// that lets the tests drive the Canvas's CUDA bookkeeping (tiles moving
// between device, host and disk; renders split between device and host) and
// the per-pixel functions on any machine, and that the CUDA kernels must
// match bit for bit.
#pragma once

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <vector>

#include "mosaic/tile_device.h"

namespace aeromosaic::testing {

class HostTiles final : public TileDevice {
 public:
  HostTiles(int tile_size, std::size_t memory_limit)
      : tile_(tile_size), capacity_(int(memory_limit / bytes_per_tile())) {}

  int capacity() const override { return capacity_; }
  int allocated() const override {
    return int(std::count_if(slots_.begin(), slots_.end(), [](const Slot& s) { return !s.colour.empty(); }));
  }
  std::size_t bytes_per_tile() const override { return pixels() * 7; }

  void clear(int slot) override {
    Slot& s = at(slot);
    std::fill(s.colour.begin(), s.colour.end(), 0);
    std::fill(s.weight.begin(), s.weight.end(), 0.f);
  }
  void upload(int slot, const HostTile& t) override {
    Slot& s = at(slot);
    std::memcpy(s.colour.data(), t.colour, s.colour.size());
    std::memcpy(s.weight.data(), t.weight, s.weight.size() * sizeof(float));
  }
  void download(int slot, const HostTile& t) override {
    Slot& s = at(slot);
    std::memcpy(t.colour, s.colour.data(), s.colour.size());
    std::memcpy(t.weight, s.weight.data(), s.weight.size() * sizeof(float));
  }
  bool takes_device_memory() const override { return false; }
  void warp(const FrameView& frame, const std::vector<WarpJob>& jobs, const WarpParams& params) override {
    for (const WarpJob& j : jobs) {
      Slot& s = at(j.slot);
      for (int y = 0; y < tile_; ++y)
        for (int x = 0; x < tile_; ++x) {
          const std::size_t i = std::size_t(y) * tile_ + x;
          warp_pixel(frame, j.to_frame, x, y, &s.colour[3 * i], s.weight[i], params);
        }
    }
  }
  // As the overlap kernel: every kOverlapStride-th pixel each way.
  void overlap(const FrameView& frame, const std::vector<WarpJob>& jobs, float k, OverlapSums& sums) override {
    for (const WarpJob& j : jobs) {
      Slot& s = at(j.slot);
      for (int y = 0; y < tile_; y += kOverlapStride)
        for (int x = 0; x < tile_; x += kOverlapStride) {
          const std::size_t i = std::size_t(y) * tile_ + x;
          std::uint8_t f[3];
          if (!overlap_pixel(frame, j.to_frame, x, y, &s.colour[3 * i], s.weight[i], k, f)) continue;
          ++sums.n;
          for (int c = 0; c < 3; ++c) {
            sums.frame[c] += f[c];
            sums.mosaic[c] += s.colour[3 * i + c];
          }
        }
    }
  }
  const std::uint8_t* render(const RenderJob& job, const std::vector<Placed>& placed) override {
    std::vector<PlacedTile> tiles;
    for (const Placed& p : placed) tiles.push_back({p.key, p.slot >= 0 ? at(p.slot).colour.data() : nullptr});
    const std::size_t stride = 4 * std::size_t(std::max(job.out_w, 0));
    rendered_.resize(stride * std::size_t(std::max(job.out_h, 0)));
    for (int y = 0; y < job.out_h; ++y)
      for (int x = 0; x < job.out_w; ++x)
        render_pixel(job, tiles.data(), int(tiles.size()), tile_, x, y,
                     rendered_.data() + std::size_t(y) * stride + 4 * std::size_t(x));
    return rendered_.data();
  }
  const Timing& timing() const override { return timing_; }

 private:
  struct Slot {
    std::vector<std::uint8_t> colour;
    std::vector<float> weight;
  };
  std::size_t pixels() const { return std::size_t(tile_) * std::size_t(tile_); }
  Slot& at(int slot) {
    if (slot < 0 || slot >= capacity_) throw std::logic_error("tile slot out of range");
    if (std::size_t(slot) >= slots_.size()) slots_.resize(std::size_t(slot) + 1);
    Slot& s = slots_[std::size_t(slot)];
    if (s.colour.empty()) {
      s.colour.assign(pixels() * 3, 0);
      s.weight.assign(pixels(), 0.f);
    }
    return s;
  }

  int tile_, capacity_;
  std::vector<Slot> slots_;
  std::vector<std::uint8_t> rendered_;
  Timing timing_;
};

}  // namespace aeromosaic::testing
