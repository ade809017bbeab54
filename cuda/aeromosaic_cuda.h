// Host interface of the CUDA backends: plain C++, no CUDA types.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace aeromosaic::cuda {

// Number of usable CUDA devices (0 when there is no driver or no device).
int device_count();
// Why device_count() is 0, from the CUDA runtime ("" when a device is present).
std::string device_error();
// Name and compute capability of device 0, e.g. "NVIDIA H100 80GB HBM3 (sm_90)".
std::string device_name();
// Bytes of device 0's memory in use, by every process (0 without a device).
std::size_t device_memory_used();

// The context the backends' kernels run in: the runtime's primary context on
// the current device (a CUcontext, retained for the life of the process) and
// that device's ordinal. Throws std::runtime_error when the driver cannot
// give it.
struct RuntimeContext {
  void* context;
  int device;
};
const RuntimeContext& runtime_context();

// Copies `rows` rows of `row_bytes` from device memory of another CUDA
// context (`context` is its CUcontext, e.g. GstCuda's) into `dst`, memory
// of the runtime's context, device to device, once the work queued on that
// context's default stream (where the frame was written) is done, and
// waits for the copy.
// Throws std::runtime_error when it fails.
void copy_from_context(std::uint8_t* dst, std::size_t dst_pitch, const void* context, const std::uint8_t* src,
                       std::size_t src_pitch, std::size_t row_bytes, std::size_t rows);

// For tests: queues on the legacy default stream of `context` (a CUcontext;
// null: the runtime's own) a kernel that runs for about `delay_ms`, then a
// copy of `bytes` from page-locked `host_src` to `device_dst` (memory of
// that context), and returns at once: a producer that hands over a frame it
// is still writing, as a GStreamer 1.22 element writes on its context's
// default stream. Throws std::runtime_error when it cannot.
void write_behind_a_long_kernel(std::uint8_t* device_dst, const std::uint8_t* host_src, std::size_t bytes,
                                float delay_ms, const void* context = nullptr);
// For tests: copies `bytes` of device memory of the runtime's context to the
// host on a non-blocking stream of its own, waiting for nothing else: what a
// reader that does not wait for the producer sees.
void read_without_waiting(std::uint8_t* host_dst, const std::uint8_t* device_src, std::size_t bytes);

}  // namespace aeromosaic::cuda

#include <memory>

#include "core/image.h"

namespace aeromosaic::cuda {

// A frame's planes copied once into device memory of the runtime's context
// (each row 256-byte aligned) on that context's default stream, returning
// once the copy has read `host` (in host memory; from page-locked memory the
// copy is a direct DMA). Every CUDA stage reads the one copy: the extractor
// its luma, the device canvas all its planes. The memory goes back to a pool
// when the last holder lets go. Throws std::runtime_error on a CUDA failure.
std::shared_ptr<const FrameView> upload_frame(const FrameView& host);

// Page-locked host memory (cudaMallocHost): copies from it to the device are
// direct DMA, asynchronous to the host. pinned_alloc throws
// std::runtime_error on failure; is_pinned says whether `p` lies in such
// memory (of any page-locked allocation or registration).
void* pinned_alloc(std::size_t bytes);
void pinned_free(void* p);
bool is_pinned(const void* p);

}  // namespace aeromosaic::cuda

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "features/orb_select.h"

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

// The seed paper's section 4.2 on the GPU: FillHashTables (a block per
// table: its key histogram, the exclusive prefix sum, a stable scatter into
// one key-sorted index array, the CPU's flat layout) and SearchHashingMatching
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

  // Takes `n` train descriptors (4 words each; in device memory when
  // `on_device`, e.g. a DeviceOrb's output, else uploaded) and, with
  // n_tables > 0, builds the hash tables on the device. Throws
  // std::runtime_error on a CUDA failure.
  void train(const std::uint64_t* words, std::size_t n, int n_tables, bool on_device = false);
  // Nearest train candidates of each query through the hash tables.
  void search_hash(const std::uint64_t* query, std::size_t n, std::vector<Nearest>& out, bool on_device = false);
  // Nearest train candidates of each query over all train descriptors.
  void search_brute_force(const std::uint64_t* query, std::size_t n, std::vector<Nearest>& out,
                          bool on_device = false);
  // The tables as built on the device (for tests): offsets M x 257, indices M x N.
  void download_tables(std::vector<std::uint32_t>& offsets, std::vector<std::uint32_t>& indices);

  const Timing& timing() const { return timing_; }
  std::size_t train_size() const;

 struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  Timing timing_;
};

// ---- ORB on the device ----

// Milliseconds of the last DeviceOrb frame, from CUDA events.
struct OrbTiming {
  float upload_ms = 0;   // frame to the device (0 for a frame already there)
  float pyramid_ms = 0;  // resampling of every level
  float corners_ms = 0;  // FAST scores, non-maximum suppression, Harris
  float caps_ms = 0;     // per-level caps: each level's strongest bins, a radix sort of them, the kept merged
  float select_ms = 0;   // the grid selection
  float describe_ms = 0; // orientation, each patch smoothed, rotated BRIEF, results to the host
};

// An 8-bit frame in device memory (pitch bytes per row), for input that is
// already on the device.
class DeviceFrame {
 public:
  DeviceFrame() = default;
  ~DeviceFrame();
  DeviceFrame(const DeviceFrame&) = delete;
  DeviceFrame& operator=(const DeviceFrame&) = delete;
  void upload(const std::uint8_t* host, int width, int height, std::size_t stride);
  // The frame from device memory of another CUDA context (`context` is its
  // CUcontext, e.g. GstCuda's): a device-to-device copy, the host never
  // touches the pixels. Throws std::runtime_error when the copy fails.
  void copy_from(const void* context, const std::uint8_t* device, std::size_t pitch, int width, int height);
  const std::uint8_t* data() const { return data_; }
  std::size_t pitch() const { return pitch_; }

 private:
  void allocate(int width, int height);

  std::uint8_t* data_ = nullptr;
  std::size_t pitch_ = 0;
  int width_ = 0, height_ = 0;
};

// The stages of orb_core.h as kernels over every level at once: the
// pyramid (integer resampling), FAST scores, 3x3 non-maximum suppression
// and the Harris measure in one pass over tiles, each level's cap of its
// strongest corners (counted by strength bin, the bins that reach the cap
// radix-sorted by level, the kept ones merged in `stronger` order), the grid
// selection, then the intensity-centroid angle and rotated BRIEF on the
// keypoint's patch smoothed as the whole level would be, one warp per
// keypoint. Pixels, keypoints and descriptors are
// those of the portable CPU extractor.
class DeviceOrb {
 public:
  DeviceOrb();
  ~DeviceOrb();
  DeviceOrb(const DeviceOrb&) = delete;
  DeviceOrb& operator=(const DeviceOrb&) = delete;

  // The features of a frame into `out` (whose size begin_features set):
  // the capped candidates of every level (corners at least pyramid.border
  // from the edges, FAST at `fast_threshold`), the grid selection of
  // orb_select.h on them, then orientation and descriptors of the chosen
  // ones, in `stronger` order. The descriptors also stay in device memory
  // (out.device), in a block of this frame's own that stays valid while any
  // holder keeps it. `frame` is host memory, or device memory when
  // `on_device`. The host waits once, for the results: the kernels after
  // detection read the counts on the device, over buffers and launches sized
  // by the caps' sum (a frame with more candidates in its strongest bins than
  // the sort has places is sorted again, with more). Throws
  // std::runtime_error on a CUDA failure.
  void extract(const std::uint8_t* frame, std::size_t stride, bool on_device, const orb::Pyramid& pyramid,
               int fast_threshold, const orb::GridPlan& grid, Features& out);
  const OrbTiming& timing() const { return timing_; }
  // Places in the caps' sort (0 before the first frame); they grow when a
  // frame needs more.
  int sort_places() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  OrbTiming timing_;
};

// ---- RANSAC hypotheses scored on the device ----

// The MSAC scores of RANSAC hypotheses over one set of correspondences, a
// batch at once: every hypothesis's squared error of every correspondence in
// parallel, as estimate.cpp computes it (the same operations in the same
// order, no fused multiply-adds), then per hypothesis their sum truncated at
// t2 in input order, so the scores are the host's to the last bit.
class DeviceScorer {
 public:
  DeviceScorer();
  ~DeviceScorer();
  DeviceScorer(const DeviceScorer&) = delete;
  DeviceScorer& operator=(const DeviceScorer&) = delete;
  // n correspondences as x, y pairs (src[2 i], src[2 i + 1]).
  void set_points(const double* src, const double* dst, int n);
  // k row-major 3x3 hypotheses; `affine`: their last rows are 0 0 1.
  void score(const double* hypotheses, int k, bool affine, double t2, double* scores, int* inliers);

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// The grid selection of DeviceOrb on the device, for candidates given as
// rank keys (orb_select.h) in `stronger` order with their FAST scores, on
// the levels of `pyramid`: the chosen keys, in order. What
// orb::select_candidates chooses from the same candidates.
void select_on_device(const orb::Pyramid& pyramid, const orb::GridPlan& grid,
                      const std::vector<std::uint64_t>& rank_keys, const std::vector<std::uint8_t>& fast,
                      std::vector<std::uint64_t>& chosen);

}  // namespace aeromosaic::cuda

