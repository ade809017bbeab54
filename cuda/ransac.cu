// RANSAC hypotheses scored on the device: one thread per hypothesis, a warp
// reading each correspondence once for 32 of them, the errors summed in
// input order as the host sums them (msac.h), so the scores are the host's.
#include <cuda_runtime.h>

#include <algorithm>
#include <cstring>

#include "aeromosaic_cuda.h"
#include "cuda_util.cuh"
#include "geometry/msac.h"

namespace aeromosaic::cuda {

namespace {

struct alignas(32) Correspondence {
  double sx, sy, dx, dy;
};

__global__ void score_kernel(const Correspondence* points, int n, const double* hypotheses, int k, bool affine, double t2,
                             double* scores, int* inliers) {
  const int h = blockIdx.x * blockDim.x + threadIdx.x;
  if (h >= k) return;
  double m[9];
  for (int i = 0; i < 9; ++i) m[i] = hypotheses[h * 9 + i];
  double score = 0;
  int count = 0;
  for (int i = 0; i < n; ++i) {
    const Correspondence p = points[i];
    const double e = msac::squared_error(m, affine, p.sx, p.sy, p.dx, p.dy);
    score += msac::truncated(e, t2);
    count += e < t2;
  }
  scores[h] = score;
  inliers[h] = count;
}

}  // namespace

struct DeviceScorer::Impl : TimedStream<1> {
  DeviceBuffer<Correspondence> points;
  DeviceBuffer<double> hypotheses, scores;
  DeviceBuffer<int> inliers;
  PinnedBuffer<Correspondence> points_host;
  PinnedBuffer<double> hypotheses_host, scores_host;
  PinnedBuffer<int> inliers_host;
  int n = 0;
};

DeviceScorer::DeviceScorer() : impl_(std::make_unique<Impl>()) {}
DeviceScorer::~DeviceScorer() = default;

void DeviceScorer::set_points(const double* src, const double* dst, int n) {
  Impl& d = *impl_;
  d.n = std::max(0, n);
  if (d.n == 0) return;
  const std::size_t count = static_cast<std::size_t>(d.n);
  d.points.reserve(count);
  d.points_host.reserve(count);
  for (std::size_t i = 0; i < count; ++i)
    d.points_host.ptr[i] = {src[2 * i], src[2 * i + 1], dst[2 * i], dst[2 * i + 1]};
  check(cudaMemcpyAsync(d.points.ptr, d.points_host.ptr, count * sizeof(Correspondence), cudaMemcpyHostToDevice, d.stream),
        "RANSAC points");
}

void DeviceScorer::score(const double* hypotheses, int k, bool affine, double t2, double* scores, int* inliers) {
  Impl& d = *impl_;
  if (k <= 0) return;
  const std::size_t count = static_cast<std::size_t>(k);
  d.hypotheses.reserve(count * 9);
  d.hypotheses_host.reserve(count * 9);
  d.scores.reserve(count);
  d.scores_host.reserve(count);
  d.inliers.reserve(count);
  d.inliers_host.reserve(count);
  std::memcpy(d.hypotheses_host.ptr, hypotheses, count * 9 * sizeof(double));
  check(cudaMemcpyAsync(d.hypotheses.ptr, d.hypotheses_host.ptr, count * 9 * sizeof(double), cudaMemcpyHostToDevice,
                        d.stream),
        "RANSAC hypotheses");
  constexpr int T = 32;
  score_kernel<<<(k + T - 1) / T, T, 0, d.stream>>>(d.points.ptr, d.n, d.hypotheses.ptr, k, affine, t2, d.scores.ptr,
                                                    d.inliers.ptr);
  check(cudaGetLastError(), "RANSAC score kernel");
  check(cudaMemcpyAsync(d.scores_host.ptr, d.scores.ptr, count * sizeof(double), cudaMemcpyDeviceToHost, d.stream),
        "RANSAC scores");
  check(cudaMemcpyAsync(d.inliers_host.ptr, d.inliers.ptr, count * sizeof(int), cudaMemcpyDeviceToHost, d.stream),
        "RANSAC inliers");
  check(cudaStreamSynchronize(d.stream), "RANSAC scoring");
  std::memcpy(scores, d.scores_host.ptr, count * sizeof(double));
  std::memcpy(inliers, d.inliers_host.ptr, count * sizeof(int));
}

}  // namespace aeromosaic::cuda
