// Mosaic tiles in device memory: warping a frame into every tile it touches
// in one launch (per 65535 tiles), blending with the host's rule (blend_pixel), and rendering
// the preview from the device's tiles.
#include <cuda_runtime.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "aeromosaic_cuda.h"
#include "cuda_util.cuh"
#include "tile_device.h"

namespace aeromosaic {

namespace {

using cuda::check;

// A warp job as the kernel reads it: the tile's pixels and tile px -> frame px.
struct DeviceJob {
  std::uint8_t* colour;
  float* weight;
  double m[9];
};

// A tile of a render: the Canvas key and the tile's colour, null for a tile
// that is not on the device (the host draws it).
struct DevicePlaced {
  std::int64_t key;
  const std::uint8_t* colour;
};

struct FrameView {
  const std::uint8_t* bgr;
  std::size_t pitch;
  int width, height;
};

// The feather weight map of the host Canvas: 1 + the distance to the nearest
// frame edge inside the frame, 0 outside (the constant border of the warp).
__device__ __forceinline__ float feather(int x, int y, int w, int h) {
  if (x < 0 || y < 0 || x >= w || y >= h) return 0.f;
  return 1.f + float(min(min(y, h - 1 - y), min(x, w - 1 - x)));
}

// One thread per tile pixel, blockIdx.z the job. Coordinates are mapped as
// cv::warpPerspective maps them (pixel centres at integers, the fraction
// rounded to 1/32) and sampled bilinearly with a constant 0 border.
__global__ void warp_kernel(FrameView f, const DeviceJob* __restrict__ jobs, int tile, bool overwrite) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= tile || y >= tile) return;
  const DeviceJob& j = jobs[blockIdx.z];
  const double Z = j.m[6] * x + j.m[7] * y + j.m[8];
  if (!(Z > 0.0)) return;
  const double sx = (j.m[0] * x + j.m[1] * y + j.m[2]) / Z, sy = (j.m[3] * x + j.m[4] * y + j.m[5]) / Z;
  if (!(sx > -1.0 && sy > -1.0 && sx < double(f.width) && sy < double(f.height))) return;
  const long long qx = llrint(sx * 32.0), qy = llrint(sy * 32.0);
  const int x0 = int(qx >> 5), y0 = int(qy >> 5);
  const float fx = float(qx & 31) / 32.f, fy = float(qy & 31) / 32.f;
  const float w4[4] = {(1.f - fx) * (1.f - fy), fx * (1.f - fy), (1.f - fx) * fy, fx * fy};
  float a = 0.f, c[3] = {0.f, 0.f, 0.f};
  for (int k = 0; k < 4; ++k) {
    const int px = x0 + (k & 1), py = y0 + (k >> 1);
    if (px < 0 || py < 0 || px >= f.width || py >= f.height) continue;
    const std::uint8_t* p = f.bgr + std::size_t(py) * f.pitch + 3 * std::size_t(px);
    a += w4[k] * feather(px, py, f.width, f.height);
    c[0] += w4[k] * p[0];
    c[1] += w4[k] * p[1];
    c[2] += w4[k] * p[2];
  }
  const std::uint8_t sample[3] = {std::uint8_t(min(255, __float2int_rn(c[0]))),
                                  std::uint8_t(min(255, __float2int_rn(c[1]))),
                                  std::uint8_t(min(255, __float2int_rn(c[2])))};
  const std::size_t i = std::size_t(y) * tile + x;
  blend_pixel(j.colour + 3 * i, j.weight[i], sample, a, overwrite);
}

__device__ __forceinline__ std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  std::int64_t q = a / b;
  if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
  return q;
}

// The tile of a world pixel among `placed` (sorted by key): 1 on the device
// (colour set), 0 on the host, -1 no tile.
__device__ int find_tile(const DevicePlaced* placed, int n, std::int64_t key, const std::uint8_t*& colour) {
  int lo = 0, hi = n;
  while (lo < hi) {
    const int mid = (lo + hi) / 2;
    if (placed[mid].key < key) lo = mid + 1;
    else hi = mid;
  }
  if (lo == n || placed[lo].key != key) return -1;
  colour = placed[lo].colour;
  return colour ? 1 : 0;
}

// One thread per output pixel: the mean of up to 8 x 8 samples of the
// pixel's world footprint. Samples on host tiles are left out (the host draws
// those tiles over the result); samples on no tile count as black, as the
// host's uncovered area.
__global__ void render_kernel(TileDevice::RenderJob r, const DevicePlaced* __restrict__ placed, int n, int tile,
                              std::uint8_t* out, std::size_t pitch) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= r.out_w || y >= r.out_h) return;
  std::uint8_t* o = out + std::size_t(y) * pitch + 4 * std::size_t(x);
  o[3] = 0;
  const double ox = double(r.out_x + x), oy = double(r.out_y + y);
  const double wx0 = fmax(double(r.x0), double(r.x0) + (ox - r.at_x) / r.scale);
  const double wx1 = fmin(double(r.x1), double(r.x0) + (ox + 1.0 - r.at_x) / r.scale);
  const double wy0 = fmax(double(r.y0), double(r.y0) + (oy - r.at_y) / r.scale);
  const double wy1 = fmin(double(r.y1), double(r.y0) + (oy + 1.0 - r.at_y) / r.scale);
  if (!(wx1 > wx0 && wy1 > wy0)) return;
  const int nx = min(8, max(1, int(ceil(wx1 - wx0)))), ny = min(8, max(1, int(ceil(wy1 - wy0))));
  unsigned sum[3] = {0, 0, 0}, counted = 0, hits = 0;
  for (int j = 0; j < ny; ++j) {
    const std::int64_t wy = std::int64_t(floor(wy0 + (j + 0.5) * (wy1 - wy0) / ny));
    const std::int64_t ty = floor_div(wy, tile);
    for (int i = 0; i < nx; ++i) {
      const std::int64_t wx = std::int64_t(floor(wx0 + (i + 0.5) * (wx1 - wx0) / nx));
      const std::int64_t tx = floor_div(wx, tile);
      const std::int64_t key = static_cast<std::int64_t>((static_cast<unsigned long long>(ty) << 32) ^
                                                         (static_cast<unsigned long long>(tx) & 0xffffffffULL));
      const std::uint8_t* colour = nullptr;
      const int where = find_tile(placed, n, key, colour);
      if (where == 0) continue;
      ++counted;
      if (where < 0) continue;
      ++hits;
      const std::uint8_t* p = colour + 3 * (std::size_t(wy - ty * tile) * tile + std::size_t(wx - tx * tile));
      sum[0] += p[0];
      sum[1] += p[1];
      sum[2] += p[2];
    }
  }
  if (!hits) return;
  for (int c = 0; c < 3; ++c) o[c] = std::uint8_t((sum[c] + counted / 2) / counted);
  o[3] = 255;
}

class CudaTiles final : public TileDevice {
 public:
  CudaTiles(int tile_size, std::size_t memory_limit) : tile_(tile_size) {
    const std::size_t px = std::size_t(tile_size) * tile_size;
    colour_bytes_ = (px * 3 + 255) / 256 * 256;
    bytes_ = colour_bytes_ + px * sizeof(float);
    capacity_ = int(std::min<std::size_t>(memory_limit / bytes_, 1 << 30));
    if (capacity_ < 1)
      throw std::runtime_error("the CUDA mosaic's device memory limit (" + std::to_string(memory_limit >> 20) +
                               " MiB) holds no tile of " + std::to_string(tile_size) + " px");
  }
  ~CudaTiles() override {
    for (void* p : slots_)
      if (p) cudaFree(p);
  }

  int capacity() const override { return capacity_; }
  int allocated() const override { return allocated_; }
  std::size_t bytes_per_tile() const override { return bytes_; }

  void clear(int slot) override {
    std::uint8_t* p = base(slot);
    check(cudaMemsetAsync(p, 0, bytes_, stream_.stream), "clearing a tile");
  }
  void upload(int slot, const HostTile& t) override {
    std::uint8_t* p = base(slot);
    const std::size_t px = std::size_t(tile_) * tile_;
    check(cudaMemcpyAsync(p, t.colour, px * 3, cudaMemcpyHostToDevice, stream_.stream), "uploading a tile");
    check(cudaMemcpyAsync(p + colour_bytes_, t.weight, px * sizeof(float), cudaMemcpyHostToDevice, stream_.stream),
          "uploading a tile");
  }
  void download(int slot, const HostTile& t) override {
    std::uint8_t* p = base(slot);
    const std::size_t px = std::size_t(tile_) * tile_;
    check(cudaMemcpyAsync(t.colour, p, px * 3, cudaMemcpyDeviceToHost, stream_.stream), "downloading a tile");
    check(cudaMemcpyAsync(t.weight, p + colour_bytes_, px * sizeof(float), cudaMemcpyDeviceToHost, stream_.stream),
          "downloading a tile");
    check(cudaStreamSynchronize(stream_.stream), "downloading a tile");
  }

  void warp(const std::uint8_t* bgr, std::size_t stride, int width, int height, const std::vector<WarpJob>& jobs,
            bool overwrite) override {
    timing_.upload_ms = timing_.warp_ms = 0;
    if (jobs.empty() || width <= 0 || height <= 0) return;
    const std::size_t row = std::size_t(width) * 3;
    frame_.reserve(row * height);
    host_jobs_.resize(jobs.size());
    for (std::size_t i = 0; i < jobs.size(); ++i) {
      std::uint8_t* p = base(jobs[i].slot);
      host_jobs_[i].colour = p;
      host_jobs_[i].weight = reinterpret_cast<float*>(p + colour_bytes_);
      std::copy(jobs[i].to_frame, jobs[i].to_frame + 9, host_jobs_[i].m);
    }
    jobs_.reserve(jobs.size());
    stream_.record(0);
    check(cudaMemcpy2DAsync(frame_.ptr, row, bgr, stride, row, height, cudaMemcpyHostToDevice, stream_.stream),
          "uploading a frame to stitch");
    check(cudaMemcpyAsync(jobs_.ptr, host_jobs_.data(), jobs.size() * sizeof(DeviceJob), cudaMemcpyHostToDevice,
                          stream_.stream),
          "uploading warp jobs");
    stream_.record(1);
    const dim3 block(32, 8);
    // The grid's third dimension is the tile (at most 65535 a launch).
    for (std::size_t first = 0; first < jobs.size(); first += 65535) {
      const dim3 grid((tile_ + 31) / 32, (tile_ + 7) / 8, unsigned(std::min<std::size_t>(jobs.size() - first, 65535)));
      warp_kernel<<<grid, block, 0, stream_.stream>>>(FrameView{frame_.ptr, row, width, height}, jobs_.ptr + first,
                                                      tile_, overwrite);
      check(cudaGetLastError(), "warp kernel");
    }
    stream_.record(2);
    // The frame buffer and jobs are reused by the next call: finish here.
    check(cudaStreamSynchronize(stream_.stream), "warping a frame");
    timing_.upload_ms = stream_.elapsed(0, 1);
    timing_.warp_ms = stream_.elapsed(1, 2);
  }

  void render(const RenderJob& job, const std::vector<Placed>& placed, std::uint8_t* bgra,
              std::size_t stride) override {
    timing_.render_ms = 0;
    if (job.out_w <= 0 || job.out_h <= 0) return;
    host_placed_.resize(placed.size());
    for (std::size_t i = 0; i < placed.size(); ++i)
      host_placed_[i] = {placed[i].key, placed[i].slot >= 0 ? base(placed[i].slot) : nullptr};
    placed_.reserve(placed.size());
    const std::size_t row = std::size_t(job.out_w) * 4;
    out_.reserve(row * job.out_h);
    stream_.record(0);
    if (!placed.empty())
      check(cudaMemcpyAsync(placed_.ptr, host_placed_.data(), placed.size() * sizeof(DevicePlaced),
                            cudaMemcpyHostToDevice, stream_.stream),
            "uploading the tile list");
    const dim3 block(32, 8);
    const dim3 grid((job.out_w + 31) / 32, (job.out_h + 7) / 8);
    render_kernel<<<grid, block, 0, stream_.stream>>>(job, placed_.ptr, int(placed.size()), tile_, out_.ptr, row);
    check(cudaGetLastError(), "render kernel");
    check(cudaMemcpy2DAsync(bgra, stride, out_.ptr, row, row, job.out_h, cudaMemcpyDeviceToHost, stream_.stream),
          "downloading the preview");
    stream_.record(1);
    check(cudaStreamSynchronize(stream_.stream), "rendering the preview");
    timing_.render_ms = stream_.elapsed(0, 1);
  }

  const Timing& timing() const override { return timing_; }

 private:
  // The slot's device memory: colour, then (256-byte aligned) weight.
  std::uint8_t* base(int slot) {
    if (slot < 0 || slot >= capacity_) throw std::logic_error("tile slot out of range");
    if (std::size_t(slot) >= slots_.size()) slots_.resize(std::size_t(slot) + 1, nullptr);
    if (!slots_[slot]) {
      check(cudaMalloc(&slots_[slot], bytes_), "allocating a mosaic tile");
      ++allocated_;
    }
    return static_cast<std::uint8_t*>(slots_[slot]);
  }

  int tile_;
  std::size_t colour_bytes_ = 0, bytes_ = 0;
  int capacity_ = 0, allocated_ = 0;
  std::vector<void*> slots_;
  cuda::TimedStream<3> stream_;
  cuda::DeviceBuffer<std::uint8_t> frame_, out_;
  cuda::DeviceBuffer<DeviceJob> jobs_;
  cuda::DeviceBuffer<DevicePlaced> placed_;
  std::vector<DeviceJob> host_jobs_;
  std::vector<DevicePlaced> host_placed_;
  Timing timing_;
};

}  // namespace

std::unique_ptr<TileDevice> make_cuda_tile_device(int tile_size, std::size_t memory_limit) {
  if (cuda::device_count() <= 0)
    throw std::runtime_error("CUDA mosaic unavailable: no usable CUDA device: " + cuda::device_error());
  return std::make_unique<CudaTiles>(tile_size, memory_limit);
}

}  // namespace aeromosaic
