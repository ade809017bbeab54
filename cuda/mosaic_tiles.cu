// Mosaic tiles in device memory: a frame warped into every tile it touches
// in one launch (per 65535 tiles) and the preview rendered from the
// device's tiles, with the per-pixel functions of tile_device.h.
#include <cuda_runtime.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "aeromosaic_cuda.h"
#include "cuda_util.cuh"
#include "mosaic/tile_device.h"

namespace aeromosaic {

namespace {

using cuda::check;

// A warp job as the kernel reads it: the tile's pixels and tile px -> frame px.
struct DeviceJob {
  std::uint8_t* colour;
  float* weight;
  double m[9];
};

// One thread per tile pixel, blockIdx.z the job.
__global__ void warp_kernel(FrameView f, const DeviceJob* __restrict__ jobs, int tile, WarpParams p) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= tile || y >= tile) return;
  const DeviceJob& j = jobs[blockIdx.z];
  const std::size_t i = std::size_t(y) * tile + x;
  warp_pixel(f, j.m, x, y, j.colour + 3 * i, j.weight[i], p);
}

// One thread per pixel of the overlap grid (every kOverlapStride-th tile
// pixel each way), blockIdx.z the job; the block's sums (integers, so the
// order does not matter) added to `sums` (n, frame B G R, mosaic B G R).
__global__ void overlap_kernel(FrameView f, const DeviceJob* __restrict__ jobs, int tile, float k,
                               unsigned long long* sums) {
  __shared__ unsigned long long block[7];
  const int t = threadIdx.y * blockDim.x + threadIdx.x;
  if (t < 7) block[t] = 0;
  __syncthreads();
  const int x = (blockIdx.x * blockDim.x + threadIdx.x) * kOverlapStride;
  const int y = (blockIdx.y * blockDim.y + threadIdx.y) * kOverlapStride;
  if (x < tile && y < tile) {
    const DeviceJob& j = jobs[blockIdx.z];
    const std::size_t i = std::size_t(y) * tile + x;
    std::uint8_t frame_bgr[3];
    const std::uint8_t* c = j.colour + 3 * i;
    if (overlap_pixel(f, j.m, x, y, c, j.weight[i], k, frame_bgr)) {
      atomicAdd(&block[0], 1ULL);
      for (int ch = 0; ch < 3; ++ch) {
        atomicAdd(&block[1 + ch], (unsigned long long)frame_bgr[ch]);
        atomicAdd(&block[4 + ch], (unsigned long long)c[ch]);
      }
    }
  }
  __syncthreads();
  if (t < 7 && block[t]) atomicAdd(&sums[t], block[t]);
}

// One thread per output pixel.
__global__ void render_kernel(RenderJob r, const PlacedTile* __restrict__ placed, int n, int tile, std::uint8_t* out,
                              std::size_t pitch) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= r.out_w || y >= r.out_h) return;
  render_pixel(r, placed, n, tile, x, y, out + std::size_t(y) * pitch + 4 * std::size_t(x));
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

  void warp(const FrameView& frame, const std::vector<WarpJob>& jobs, const WarpParams& params) override {
    timing_.upload_ms = timing_.warp_ms = 0;
    FrameView on_device;
    if (!stage(frame, jobs, on_device)) return;
    const dim3 block(32, 8);
    // The grid's third dimension is the tile (at most 65535 a launch).
    for (std::size_t first = 0; first < jobs.size(); first += 65535) {
      const dim3 grid((tile_ + 31) / 32, (tile_ + 7) / 8, unsigned(std::min<std::size_t>(jobs.size() - first, 65535)));
      warp_kernel<<<grid, block, 0, stream_.stream>>>(on_device, jobs_.ptr + first, tile_, params);
      check(cudaGetLastError(), "warp kernel");
    }
    stream_.record(2);
    // The frame buffer and jobs are reused by the next call: finish here.
    check(cudaStreamSynchronize(stream_.stream), "warping a frame");
    timing_.upload_ms = stream_.elapsed(0, 1);
    timing_.warp_ms = stream_.elapsed(1, 2);
  }

  void overlap(const FrameView& frame, const std::vector<WarpJob>& jobs, float k, OverlapSums& sums) override {
    FrameView on_device;
    if (!stage(frame, jobs, on_device)) return;
    sums_.reserve(7);
    check(cudaMemsetAsync(sums_.ptr, 0, 7 * sizeof(unsigned long long), stream_.stream), "clearing overlap sums");
    const int grid_side = (tile_ + kOverlapStride - 1) / kOverlapStride;
    const dim3 block(16, 16);
    for (std::size_t first = 0; first < jobs.size(); first += 65535) {
      const dim3 grid((grid_side + 15) / 16, (grid_side + 15) / 16,
                      unsigned(std::min<std::size_t>(jobs.size() - first, 65535)));
      overlap_kernel<<<grid, block, 0, stream_.stream>>>(on_device, jobs_.ptr + first, tile_, k, sums_.ptr);
      check(cudaGetLastError(), "overlap kernel");
    }
    unsigned long long host[7];
    check(cudaMemcpyAsync(host, sums_.ptr, sizeof host, cudaMemcpyDeviceToHost, stream_.stream),
          "downloading overlap sums");
    check(cudaStreamSynchronize(stream_.stream), "measuring an overlap");
    sums.n += host[0];
    for (int c = 0; c < 3; ++c) {
      sums.frame[c] += host[1 + c];
      sums.mosaic[c] += host[4 + c];
    }
  }

  const std::uint8_t* render(const RenderJob& job, const std::vector<Placed>& placed) override {
    timing_.render_ms = 0;
    if (job.out_w <= 0 || job.out_h <= 0) return nullptr;
    host_placed_.resize(placed.size());
    for (std::size_t i = 0; i < placed.size(); ++i)
      host_placed_[i] = {placed[i].key, placed[i].slot >= 0 ? base(placed[i].slot) : nullptr};
    placed_.reserve(placed.size());
    const std::size_t row = std::size_t(job.out_w) * 4;
    out_.reserve(row * job.out_h);
    stream_.record(0);
    if (!placed.empty())
      check(cudaMemcpyAsync(placed_.ptr, host_placed_.data(), placed.size() * sizeof(PlacedTile),
                            cudaMemcpyHostToDevice, stream_.stream),
            "uploading the tile list");
    const dim3 block(32, 8);
    const dim3 grid((job.out_w + 31) / 32, (job.out_h + 7) / 8);
    render_kernel<<<grid, block, 0, stream_.stream>>>(job, placed_.ptr, int(placed.size()), tile_, out_.ptr, row);
    check(cudaGetLastError(), "render kernel");
    out_host_.reserve(row * job.out_h);
    check(cudaMemcpyAsync(out_host_.ptr, out_.ptr, row * job.out_h, cudaMemcpyDeviceToHost, stream_.stream),
          "downloading the preview");
    stream_.record(1);
    check(cudaStreamSynchronize(stream_.stream), "rendering the preview");
    timing_.render_ms = stream_.elapsed(0, 1);
    return out_host_.ptr;
  }

  const Timing& timing() const override { return timing_; }
  bool takes_device_memory() const override { return true; }

 private:
  // The frame and the jobs to the device (events 0 and 1 around it):
  // `on_device` the frame there; false when there is nothing to do.
  bool stage(const FrameView& frame, const std::vector<WarpJob>& jobs, FrameView& on_device) {
    const int width = frame.width, height = frame.height;
    if (jobs.empty() || width <= 0 || height <= 0) return false;
    // The frame's planes go up as they are, one after another (each row
    // 256-byte aligned), so a grey frame costs a third of its BGR bytes and
    // an NV12 or I420 one half; the kernel converts each sample. A frame in
    // device memory is copied on the device (between contexts where it is
    // another's), so the buffer it came in can go back at once.
    on_device = frame;
    std::size_t offset[3] = {}, row[3] = {}, total = 0;
    int rows[3] = {};
    const int planes = frame_planes(frame.layout);
    for (int i = 0; i < planes; ++i) {
      frame_plane_size(frame.layout, width, height, i, row[i], rows[i]);
      on_device.pitch[i] = (row[i] + 255) / 256 * 256;
      offset[i] = total;
      total += on_device.pitch[i] * std::size_t(rows[i]);
    }
    frame_.reserve(total);
    host_jobs_.resize(jobs.size());
    for (std::size_t i = 0; i < jobs.size(); ++i) {
      std::uint8_t* p = base(jobs[i].slot);
      host_jobs_[i].colour = p;
      host_jobs_[i].weight = reinterpret_cast<float*>(p + colour_bytes_);
      std::copy(jobs[i].to_frame, jobs[i].to_frame + 9, host_jobs_[i].m);
    }
    jobs_.reserve(jobs.size());
    stream_.record(0);
    // A frame handed over in device memory of the runtime's context may
    // still be being written on its default stream: read it after that (one
    // of another context: copy_from_context waits for that one's).
    const bool ours = frame.on_device && !(frame.device_context && frame.device_context != cuda::runtime_context().context);
    if (ours) cuda::wait_for_default_stream(stream_.stream, nullptr);
    for (int i = 0; i < planes; ++i) {
      on_device.plane[i] = frame_.ptr + offset[i];
      if (frame.on_device && frame.device_context && frame.device_context != cuda::runtime_context().context)
        cuda::copy_from_context(frame_.ptr + offset[i], on_device.pitch[i], frame.device_context, frame.plane[i],
                                frame.pitch[i], row[i], std::size_t(rows[i]));
      else
        check(cudaMemcpy2DAsync(frame_.ptr + offset[i], on_device.pitch[i], frame.plane[i], frame.pitch[i], row[i],
                                std::size_t(rows[i]),
                                frame.on_device ? cudaMemcpyDeviceToDevice : cudaMemcpyHostToDevice, stream_.stream),
              "uploading a frame to stitch");
    }
    check(cudaMemcpyAsync(jobs_.ptr, host_jobs_.data(), jobs.size() * sizeof(DeviceJob), cudaMemcpyHostToDevice,
                          stream_.stream),
          "uploading warp jobs");
    stream_.record(1);
    return true;
  }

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
  cuda::PinnedBuffer<std::uint8_t> out_host_;
  cuda::DeviceBuffer<DeviceJob> jobs_;
  cuda::DeviceBuffer<PlacedTile> placed_;
  cuda::DeviceBuffer<unsigned long long> sums_;
  std::vector<DeviceJob> host_jobs_;
  std::vector<PlacedTile> host_placed_;
  Timing timing_;
};

}  // namespace

std::unique_ptr<TileDevice> make_cuda_tile_device(int tile_size, std::size_t memory_limit) {
  if (cuda::device_count() <= 0)
    throw std::runtime_error("CUDA mosaic unavailable: no usable CUDA device: " + cuda::device_error());
  return std::make_unique<CudaTiles>(tile_size, memory_limit);
}

}  // namespace aeromosaic
