// Host interface of the CUDA backends: plain C++, no CUDA types.
#pragma once

#include <string>

namespace aeromosaic::cuda {

// Number of usable CUDA devices (0 when there is no driver or no device).
int device_count();
// Why device_count() is 0, from the CUDA runtime ("" when a device is present).
std::string device_error();
// Name and compute capability of device 0, e.g. "NVIDIA H100 80GB HBM3 (sm_90)".
std::string device_name();

}  // namespace aeromosaic::cuda

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace aeromosaic::cuda {

// Two nearest distinct candidates of one query, ordered by (distance, index),
// exactly as the CPU's Nearest2 (index -1 when there is none).
struct Nearest {
  int index1, distance1, index2, distance2;
};

// Milliseconds of device time of the last call, measured with CUDA events.
struct Timing {
  float upload_ms = 0, fill_ms = 0, search_ms = 0, download_ms = 0;
  float total_ms() const { return upload_ms + fill_ms + search_ms + download_ms; }
};

// The seed paper's section 4.2 on the GPU: FillHashTables (per-table key
// histograms with atomics, exclusive prefix sums, scatter into one key-sorted
// index array per table, the CPU's flat layout) and SearchHashingMatching
// (blocks of queries x tables, query descriptors staged in shared memory, one
// thread per query and table scanning its bucket with __popcll, a reduction
// over tables), plus a brute-force search as the GPU peer. One stream,
// pinned staging buffers, device buffers grown on demand and reused.
class DeviceMatcher {
 public:
  DeviceMatcher();
  ~DeviceMatcher();
  DeviceMatcher(const DeviceMatcher&) = delete;
  DeviceMatcher& operator=(const DeviceMatcher&) = delete;

  // Uploads `n` train descriptors (4 words each) and, with n_tables > 0,
  // builds the hash tables on the device. Throws std::runtime_error on a
  // CUDA failure.
  void train(const std::uint64_t* words, std::size_t n, int n_tables);
  // Nearest train candidates of each query through the hash tables.
  void search_hash(const std::uint64_t* query, std::size_t n, std::vector<Nearest>& out);
  // Nearest train candidates of each query over all train descriptors.
  void search_brute_force(const std::uint64_t* query, std::size_t n, std::vector<Nearest>& out);
  // The tables as built on the device (for tests): offsets M x 257, indices M x N.
  void download_tables(std::vector<std::uint32_t>& offsets, std::vector<std::uint32_t>& indices);

  const Timing& timing() const { return timing_; }
  std::size_t train_size() const;

 struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  Timing timing_;
};

}  // namespace aeromosaic::cuda
