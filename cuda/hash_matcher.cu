// FillHashTables and SearchHashingMatching (seed paper, section 4.2), and a
// brute-force search, bit-identical to the CPU matchers.
#include <cuda_runtime.h>

#include <cub/block/block_scan.cuh>

#include <algorithm>
#include <stdexcept>
#include <string>

#include "aeromosaic_cuda.h"
#include "cuda_util.cuh"
#include "matching/hamming.h"

namespace aeromosaic::cuda {

namespace {

constexpr int kKeys = 256;
constexpr int kOffsets = 257;
constexpr int kMaxTables = 32;

// The CPU's Nearest2, so candidates are kept and ordered exactly alike.
using Best2 = aeromosaic::Nearest2;

__device__ __forceinline__ int key_of(const ulonglong2 lo, const ulonglong2 hi, int t) {
  const unsigned long long w = t < 8 ? lo.x : t < 16 ? lo.y : t < 24 ? hi.x : hi.y;
  return static_cast<int>((w >> ((t & 7) * 8)) & 0xffu);
}

__device__ __forceinline__ int hamming(const unsigned long long* a, const ulonglong2 lo, const ulonglong2 hi) {
  return __popcll(a[0] ^ lo.x) + __popcll(a[1] ^ lo.y) + __popcll(a[2] ^ hi.x) + __popcll(a[3] ^ hi.y);
}

// FillHashTables, one block per table: the table's key histogram (shared
// atomics), its exclusive prefix sum (the bucket offsets), then every
// descriptor index into its bucket in ascending order, the CPU layout
// exactly. The scatter takes kFillThreads descriptors a step: a
// descriptor's place is its bucket's offset plus its rank among the
// descriptors of its key (stable_rank).
constexpr int kFillThreads = 1024, kFillWarps = kFillThreads / 32;

__global__ void __launch_bounds__(kFillThreads)
    fill_kernel(const ulonglong2* __restrict__ desc, int n, unsigned* __restrict__ offsets,
                unsigned* __restrict__ indices) {
  using Scan = cub::BlockScan<int, kFillThreads>;
  __shared__ typename Scan::TempStorage scan;
  __shared__ int fill[kKeys];                // the histogram, then each bucket's fill
  __shared__ int before[kFillWarps][kKeys];  // per warp of a step and key (stable_rank)
  const int t = static_cast<int>(blockIdx.x), tid = static_cast<int>(threadIdx.x);
  for (int k = tid; k < kKeys; k += kFillThreads) fill[k] = 0;
  for (int k = tid; k < kFillWarps * kKeys; k += kFillThreads) before[k / kKeys][k % kKeys] = 0;
  __syncthreads();
  for (int i = tid; i < n; i += kFillThreads) atomicAdd(&fill[key_of(desc[2 * i], desc[2 * i + 1], t)], 1);
  __syncthreads();
  const int count = tid < kKeys ? fill[tid] : 0;
  int start, total;
  Scan(scan).ExclusiveSum(count, start, total);
  if (tid < kKeys) {
    offsets[t * kOffsets + tid] = static_cast<unsigned>(start);
    fill[tid] = start;
  }
  if (tid == 0) offsets[t * kOffsets + kKeys] = static_cast<unsigned>(total);
  unsigned* out = indices + static_cast<size_t>(t) * n;
  for (int i0 = 0; i0 < n; i0 += kFillThreads) {
    const int i = i0 + tid;
    const bool in = i < n;
    const int key = in ? key_of(desc[2 * i], desc[2 * i + 1], t) : 0;
    const int slot = stable_rank(in, key, fill, &before[0][0], kKeys, kFillWarps);
    if (in) out[slot] = static_cast<unsigned>(i);
  }
}

// SearchHashingMatching: blockDim = (Q queries, M tables). Thread (q, t)
// scans query q's bucket in table t; then thread (q, 0) merges the M partial
// results of its query. Query descriptors are staged in shared memory.
// A bucket is scanned kInFlight candidates at a time: their indices, then
// their descriptors, loaded before the first is compared, so a thread waits
// on memory once per group rather than twice per candidate; they are
// offered in bucket order, so the result is the serial scan's.
constexpr int kInFlight = 4;

__global__ void search_hash_kernel(const ulonglong2* __restrict__ train, int n_train, const unsigned* __restrict__ offsets,
                                   const unsigned* __restrict__ indices, int m, const ulonglong2* __restrict__ query,
                                   int n_query, int4* __restrict__ out) {
  extern __shared__ unsigned long long smem[];
  const int Q = blockDim.x;
  unsigned long long* qd = smem;                              // Q x 4 words
  int4* partial = reinterpret_cast<int4*>(smem + 4 * Q);       // Q x M
  const int lq = threadIdx.x, t = threadIdx.y;
  const int q = blockIdx.x * Q + lq;
  const int tid = threadIdx.y * Q + threadIdx.x;
  for (int i = tid; i < Q * 2; i += Q * m) {
    const int qq = blockIdx.x * Q + i / 2;
    const ulonglong2 v = qq < n_query ? query[2 * qq + (i & 1)] : make_ulonglong2(0, 0);
    qd[2 * i] = v.x;
    qd[2 * i + 1] = v.y;
  }
  __syncthreads();
  Best2 best;
  if (q < n_query) {
    const unsigned long long* a = qd + 4 * lq;
    const unsigned long long w = a[t >> 3];
    const int k = static_cast<int>((w >> ((t & 7) * 8)) & 0xffu);
    const unsigned begin = __ldg(offsets + t * kOffsets + k), end = __ldg(offsets + t * kOffsets + k + 1);
    const unsigned* idx = indices + static_cast<size_t>(t) * n_train;
    unsigned e = begin;
    for (; e + kInFlight <= end; e += kInFlight) {
      int i[kInFlight];
      ulonglong2 lo[kInFlight], hi[kInFlight];
#pragma unroll
      for (int j = 0; j < kInFlight; ++j) i[j] = static_cast<int>(__ldg(idx + e + j));
#pragma unroll
      for (int j = 0; j < kInFlight; ++j) {
        lo[j] = __ldg(train + 2 * i[j]);
        hi[j] = __ldg(train + 2 * i[j] + 1);
      }
#pragma unroll
      for (int j = 0; j < kInFlight; ++j) best.offer(i[j], hamming(a, lo[j], hi[j]));
    }
    for (; e < end; ++e) {
      const int i = static_cast<int>(__ldg(idx + e));
      const ulonglong2 lo = __ldg(train + 2 * i), hi = __ldg(train + 2 * i + 1);
      best.offer(i, hamming(a, lo, hi));
    }
  }
  partial[lq * m + t] = make_int4(best.index1, best.distance1, best.index2, best.distance2);
  __syncthreads();
  if (t == 0 && q < n_query) {
    Best2 r;
    for (int j = 0; j < m; ++j) {
      const int4 p = partial[lq * m + j];
      if (p.x >= 0) r.offer(p.x, p.y);
      if (p.z >= 0) r.offer(p.z, p.w);
    }
    out[q] = make_int4(r.index1, r.distance1, r.index2, r.distance2);
  }
}

// Brute force: one thread per query, train descriptors streamed through
// shared memory in tiles.
constexpr int kTile = 256;
__global__ void search_bf_kernel(const ulonglong2* __restrict__ train, int n_train, const ulonglong2* __restrict__ query,
                                 int n_query, int4* __restrict__ out) {
  __shared__ ulonglong2 tile[2 * kTile];
  const int q = blockIdx.x * blockDim.x + threadIdx.x;
  unsigned long long a[4] = {0, 0, 0, 0};
  if (q < n_query) {
    const ulonglong2 lo = query[2 * q], hi = query[2 * q + 1];
    a[0] = lo.x;
    a[1] = lo.y;
    a[2] = hi.x;
    a[3] = hi.y;
  }
  Best2 best;
  for (int base = 0; base < n_train; base += kTile) {
    const int count = min(kTile, n_train - base);
    __syncthreads();
    for (int i = threadIdx.x; i < 2 * count; i += blockDim.x) tile[i] = train[2 * base + i];
    __syncthreads();
    if (q < n_query)
      for (int j = 0; j < count; ++j) best.offer(base + j, hamming(a, tile[2 * j], tile[2 * j + 1]));
  }
  if (q < n_query) out[q] = make_int4(best.index1, best.distance1, best.index2, best.distance2);
}

}  // namespace

struct DeviceMatcher::Impl : TimedStream<5> {
  int n_tables = 0;
  std::size_t n_train = 0;
  DeviceBuffer<unsigned long long> train, query;
  DeviceBuffer<unsigned> offsets, indices;
  DeviceBuffer<int4> result;
  PinnedBuffer<unsigned long long> staging;
  PinnedBuffer<int4> result_host;

  // Host words through the pinned staging buffer, device words directly.
  void upload(DeviceBuffer<unsigned long long>& to, const std::uint64_t* words, std::size_t n, bool on_device) {
    to.reserve(n * 4);
    if (!n) return;
    if (on_device) {
      check(cudaMemcpyAsync(to.ptr, words, n * 32, cudaMemcpyDeviceToDevice, stream), "copy");
      return;
    }
    staging.reserve(n * 4);
    std::copy(words, words + n * 4, staging.ptr);
    check(cudaMemcpyAsync(to.ptr, staging.ptr, n * 32, cudaMemcpyHostToDevice, stream), "upload");
  }
  void download(std::size_t n) {
    result_host.reserve(n);
    check(cudaMemcpyAsync(result_host.ptr, result.ptr, n * sizeof(int4), cudaMemcpyDeviceToHost, stream), "download");
  }
  void finish(std::size_t n, std::vector<Nearest>& out) {
    check(cudaEventSynchronize(ev[4]), "synchronize");
    check(cudaGetLastError(), "kernel");
    out.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      const int4 r = result_host.ptr[i];
      out[i] = Nearest{r.x, r.y, r.z, r.w};
    }
  }
};

DeviceMatcher::DeviceMatcher() : impl_(std::make_unique<Impl>()) {}
DeviceMatcher::~DeviceMatcher() = default;
std::size_t DeviceMatcher::train_size() const { return impl_->n_train; }

void DeviceMatcher::train(const std::uint64_t* words, std::size_t n, int m, bool on_device) {
  Impl& d = *impl_;
  if (m < 0 || m > kMaxTables) throw std::invalid_argument("n_tables must be in [0, 32]");
  d.n_train = n;
  d.n_tables = m;
  d.record(0);
  d.upload(d.train, words, n, on_device);
  d.record(1);
  if (m > 0) {
    d.offsets.reserve(m * kOffsets);
    d.indices.reserve(std::max<std::size_t>(1, n * m));
    fill_kernel<<<m, kFillThreads, 0, d.stream>>>(reinterpret_cast<const ulonglong2*>(d.train.ptr),
                                                 static_cast<int>(n), d.offsets.ptr, d.indices.ptr);
    check(cudaGetLastError(), "fill kernels");
  }
  d.record(2);
  check(cudaEventSynchronize(d.ev[2]), "fill");
  timing_ = Timing{};
  timing_.upload_ms = d.elapsed(0, 1);
  timing_.fill_ms = d.elapsed(1, 2);
}

namespace {

// Upload the queries, run `launch` on the stream, download the results, and
// time each step with events: the part both searches share.
template <typename Launch>
Timing run_search(DeviceMatcher::Impl& d, const std::uint64_t* q, std::size_t n, bool on_device,
                  std::vector<Nearest>& out, Launch launch) {
  d.record(0);
  // Device queries are searched where they are; host ones go through staging.
  const unsigned long long* query = reinterpret_cast<const unsigned long long*>(q);
  if (!on_device) {
    d.upload(d.query, q, n, false);
    query = d.query.ptr;
  }
  d.result.reserve(std::max<std::size_t>(n, 1));
  d.record(1);
  if (n) {
    launch(reinterpret_cast<const ulonglong2*>(query));
    check(cudaGetLastError(), "search kernel");
  }
  d.record(2);
  d.download(n);
  d.record(3);
  d.record(4);
  d.finish(n, out);
  Timing t;
  t.upload_ms = d.elapsed(0, 1);
  t.search_ms = d.elapsed(1, 2);
  t.download_ms = d.elapsed(2, 3);
  return t;
}

}  // namespace

void DeviceMatcher::search_hash(const std::uint64_t* q, std::size_t n, std::vector<Nearest>& out, bool on_device) {
  Impl& d = *impl_;
  if (d.n_tables <= 0) throw std::logic_error("search_hash before train with tables");
  timing_ = run_search(d, q, n, on_device, out, [&](const ulonglong2* query) {
    const int m = d.n_tables;
    // Q x M threads per block. A frame's few thousand queries in blocks of
    // 64 were 79 blocks for the H100's 132 multiprocessors, each thread's
    // scan a chain of dependent loads with too few warps to hide them:
    // blocks of 16 queries (8 past 16 tables) fill the device several times.
    const int Q = m <= 16 ? 16 : 8;
    const dim3 block(Q, m);
    const std::size_t shmem = Q * 4 * sizeof(unsigned long long) + Q * m * sizeof(int4);
    const int blocks = static_cast<int>((n + Q - 1) / Q);
    search_hash_kernel<<<blocks, block, shmem, d.stream>>>(
        reinterpret_cast<const ulonglong2*>(d.train.ptr), static_cast<int>(d.n_train), d.offsets.ptr, d.indices.ptr, m,
        query, static_cast<int>(n), d.result.ptr);
  });
}

void DeviceMatcher::search_brute_force(const std::uint64_t* q, std::size_t n, std::vector<Nearest>& out,
                                       bool on_device) {
  Impl& d = *impl_;
  timing_ = run_search(d, q, n, on_device, out, [&](const ulonglong2* query) {
    search_bf_kernel<<<static_cast<int>((n + 127) / 128), 128, 0, d.stream>>>(
        reinterpret_cast<const ulonglong2*>(d.train.ptr), static_cast<int>(d.n_train), query, static_cast<int>(n),
        d.result.ptr);
  });
}

void DeviceMatcher::download_tables(std::vector<std::uint32_t>& offsets, std::vector<std::uint32_t>& indices) {
  Impl& d = *impl_;
  offsets.resize(static_cast<std::size_t>(d.n_tables) * kOffsets);
  indices.resize(static_cast<std::size_t>(d.n_tables) * d.n_train);
  check(cudaMemcpy(offsets.data(), d.offsets.ptr, offsets.size() * 4, cudaMemcpyDeviceToHost), "download offsets");
  if (!indices.empty())
    check(cudaMemcpy(indices.data(), d.indices.ptr, indices.size() * 4, cudaMemcpyDeviceToHost), "download indices");
}

}  // namespace aeromosaic::cuda
