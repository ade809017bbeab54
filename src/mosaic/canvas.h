// The mosaic canvas: world coordinates, fixed-size tiles allocated on demand
// (memory follows the covered area, not the bounding box), a memory limit
// that spills the least recently used tiles to disk, blending, a downscaled
// preview and atomic image export.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/backend.h"
#include "mosaic/tile_device.h"

namespace aeromosaic {

const char* to_string(BlendMode mode);
BlendMode blend_mode_from_string(const std::string& name);  // throws std::invalid_argument

struct CanvasOptions {
  int tile_size = 512;                          // pixels per tile side, [16, 4096]
  // Bytes of tiles held in memory. Past it the least recently used tiles
  // spill to a file on disk (and are read back when a frame lands on them
  // again), so the limit holds however long the flight and nothing is lost.
  std::size_t memory_limit = std::size_t(2048) << 20;
  BlendMode blend = BlendMode::Feather;
  // Folder for the spill file (created on first spill, unlinked at once so it
  // never outlives the process); empty: $TMPDIR, else /tmp.
  std::string spill_dir;
  // Where tiles are warped, blended and rendered. With CUDA the tiles being
  // drawn live in device memory, at most device_memory_limit bytes of it;
  // past that the least recently used move to host memory (and on, past
  // memory_limit, to disk), and come back when a frame lands on them.
  Backend backend = Backend::Cpu;
  std::size_t device_memory_limit = std::size_t(4096) << 20;
  // Exposure: each frame's gain per channel estimated from where it
  // overlaps the mosaic as it arrives (Mosaic::add; exposure.h), and the
  // frames' radial vignetting corrected (WarpParams::vignetting, [-0.9, 2]).
  bool compensate_exposure = false;
  float vignetting = 0.f;
};

void validate(const CanvasOptions& options);

// World-space integer rectangle (x0, y0 inclusive, x1, y1 exclusive).
struct WorldRect {
  std::int64_t x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  bool empty() const { return x1 <= x0 || y1 <= y0; }
  std::int64_t width() const { return x1 - x0; }
  std::int64_t height() const { return y1 - y0; }
  // The smallest rectangle holding both (an empty one adds nothing).
  WorldRect united(const WorldRect& o) const;
};

// What one warp did.
struct WarpStats {
  int tiles_touched = 0;
  int tiles_created = 0;
  int tiles_spilled = 0;  // tiles moved to disk to make room
  int tiles_loaded = 0;   // spilled tiles read back
  int tiles_evicted = 0;  // device tiles moved to host memory to make room (CUDA)
  WorldRect covered;      // the frame's bounding box, empty when nothing was drawn
};

// blend_pixel() (tile_device.h) over a row of n pixels: `colour` n BGR
// triples and `weight` n floats of a tile, `sample` and `a` the warped
// frame's. The CPU canvas blends rows with it, 16 pixels at a time where
// the CPU has 128-bit vectors that divide exactly (x86-64, AArch64), with
// blend_pixel's arithmetic in its order: the same bytes and weights.
void blend_row(std::uint8_t* colour, float* weight, const std::uint8_t* sample, const float* a, int n, BlendMode mode);

// prepare_sample() (tile_device.h) over a row of n samples mapped by
// map_row() (`xy` and `frac` give each one's point) and remapped: gain and
// vignetting on `sample`, the nadir score into `a`.
void prepare_row(const WarpParams& p, const std::int16_t* xy, const std::uint16_t* frac, int n, int w, int h,
                 std::uint8_t* sample, float* a);

// Tile pixels (x, y) .. (x + n - 1, y) of a warp by `m` (tile px -> frame
// px, row-major) into a frame of w x h px, as warp_pixel() (tile_device.h)
// samples them, as maps for cv::remap: `xy` n (x0, y0) pairs of the top-left
// tap and `a` n indices (fy * 32 + fx) of the 1/32 px fraction, and
// `weight` the feather weight sampled there (bilinear_taps() and
// feather_sample()). A pixel warp_point() gives no point maps to (-2, -2):
// weight 0, colour the 0 border. 8 pixels at a time in 128-bit vectors of
// doubles (x86-64, AArch64), in warp_pixel's arithmetic and order. Returns
// whether a weight reached 0.5, the least that blend_pixel() draws.
bool map_row(const double* m, int x, int y, int n, int w, int h, std::int16_t* xy, std::uint16_t* a, float* weight);

class Canvas {
 public:
  // Throws std::invalid_argument on bad options, std::runtime_error when the
  // CUDA backend is asked for and unavailable.
  explicit Canvas(const CanvasOptions& options = {});
  // Tiles drawn by `device`, as with the CUDA backend (which passes its own;
  // the tests pass one that runs the device's per-pixel code on the host).
  // options.backend is not looked at.
  Canvas(const CanvasOptions& options, std::unique_ptr<TileDevice> device);
  ~Canvas();
  Canvas(const Canvas&) = delete;
  Canvas& operator=(const Canvas&) = delete;
  const CanvasOptions& options() const { return options_; }

  // Warps a frame by H (frame px -> world px) into the tiles it touches.
  // Throws std::runtime_error when a tile cannot be spilled to disk (the
  // canvas stays as it was before that tile), std::invalid_argument for a
  // layout or memory (takes(), takes_device_memory()) the canvas does not take.
  // `gain` (B, G, R; null: 1) multiplies the frame's colour, after the
  // options' vignetting is taken out of it.
  WarpStats warp(const FrameView& frame, const Eigen::Matrix3d& H, const float* gain = nullptr);
  // The same for a BGR 8-bit image.
  WarpStats warp(const cv::Mat& bgr, const Eigen::Matrix3d& H, const float* gain = nullptr);
  // Where the frame placed by H would land on pixels already drawn: the
  // overlap_pixel() sums (tile_device.h) over the tiles it reaches, every
  // kOverlapStride-th pixel each way, as the frame's exposure is estimated
  // from them (exposure.h). Reads the tiles where they are (device, memory
  // or disk) and changes nothing.
  OverlapSums overlap(const FrameView& frame, const Eigen::Matrix3d& H);
  // Whether warp() takes frames of `layout`: the CPU canvas takes BGR, a
  // tile device converts grey and YUV frames itself, sample by sample.
  bool takes(FrameLayout layout) const;
  // Whether warp() takes frames in CUDA device memory (the CUDA canvas).
  bool takes_device_memory() const;

  // Bounding box of the pixels covered so far (empty before the first warp).
  WorldRect bounds() const { return covered_; }
  std::size_t tiles() const { return tiles_.size(); }      // in memory and on disk
  std::size_t spilled_tiles() const { return spilled_; }   // on disk now
  // Memory held, at most memory_limit: each resident tile with its preview
  // levels (1/2 of its side down to 1/64: a seventh more), and each spilled
  // tile's thumbnails (its levels from 1/8 down).
  std::size_t memory_bytes() const;
  std::size_t tile_bytes() const;
  bool limit_reached() const { return spilled_total_ > 0; }
  // The backend the tiles are drawn on: Cuda with a tile device, else Cpu.
  Backend backend() const { return device_ ? Backend::Cuda : Backend::Cpu; }
  std::size_t device_tiles() const { return on_device_; }  // tiles in device memory now
  const TileDevice* device() const { return device_.get(); }  // null on the CPU backend
  std::size_t device_bytes() const;                        // device memory held for tiles

  // Draws `region` (world px) scaled by `scale` with its top-left at `at`
  // into `out` (CV_8UC3 or CV_8UC4 BGR(x)); uncovered pixels are left alone.
  // Resident tiles are drawn from their preview level nearest above
  // `scale` (halvings from 1/2 down to 1/64 of full size, as many as the
  // tile size allows, remade as frames draw on them), so a tile costs a
  // few output pixels' work, not its own size; spilled tiles from their
  // thumbnails when `scale` <= 1/8, else read back and halved as a
  // resident tile's are: the same pixels either way.
  void render_region(const WorldRect& region, double scale, cv::Point2d at, cv::Mat& out) const;
  // The same for the host tiles of `keys` only (unknown keys are skipped):
  // a tile's part of a render depends on that tile alone, so a kept render
  // redrawn where take_drawn() says is the render made whole.
  void render_region(const WorldRect& region, double scale, cv::Point2d at, cv::Mat& out,
                     const std::vector<std::int64_t>& keys) const;
  // The keys of the tiles frames drew on since the last call (each once),
  // and whether tile pixels live on a device (whose renders draw every
  // device tile: nothing to keep).
  std::vector<std::int64_t> take_drawn() const;
  bool renders_on_device() const { return on_device_ > 0; }
  // Renders the whole canvas, scaled to fit and centred, into `out` (CV_8UC3
  // or CV_8UC4, already sized). Uncovered area is black.
  void render_preview(cv::Mat& out) const;
  // Writes `region` at `scale` (1 = full resolution) into the BGRA image `out`
  // with its top-left at `at`: alpha 255 where covered, untouched elsewhere.
  void compose_region(const WorldRect& region, double scale, cv::Point at, cv::Mat& out) const;
  // The image of bounds() at `scale`: BGRA, alpha 0 where uncovered.
  cv::Mat compose(double scale = 1.0) const;

 private:
  static constexpr int kMaxMipLevels = 6;
  static constexpr int kThumbLevel = 3;  // a spilled tile keeps its levels from 1/8 down
  // The fields a render or a least-recently-used search reads of every
  // tile come first, in the cache line of the map node's key.
  struct Tile {
    int device_slot = -1;    // slot in device memory (CUDA), -1 = not there
    mutable int mips_fresh = 0;  // levels made: 1 .. mips_fresh, but for `stale`
    std::uint64_t used = 0;  // last warp that touched it (LRU)
    cv::Mat color;   // CV_8UC3, empty while spilled
    // Previews: colour at 1/2, 1/4, ... of the side (mip_levels_ of them),
    // the first mips_fresh up to date (made when a render needs them); a
    // spilled tile keeps those from kThumbLevel on, its thumbnails.
    mutable cv::Mat mips[kMaxMipLevels];
    mutable cv::Rect stale;  // drawn on since its levels were made (tile px); empty: none
    mutable bool drawn = false;  // listed in drawn_ (take_drawn)
    cv::Mat weight;  // CV_32FC1, 0 = empty
    std::int64_t slot = -1;  // place in the spill file, -1 = never spilled
  };
  // tile_key() (tile_device.h) and back.
  static std::int64_t key_x(std::int64_t k) { return static_cast<std::int32_t>(k & 0xffffffff); }
  static std::int64_t key_y(std::int64_t k) { return k >> 32; }
  Tile* tile(std::int64_t tx, std::int64_t ty, WarpStats& stats);
  Tile& add_tile(std::int64_t key);  // a new tile, in the map and the list
  // The CUDA backend: the tile in device memory, brought or created there.
  Tile* device_tile(std::int64_t tx, std::int64_t ty, WarpStats& stats);
  // Moves the least recently used device tile not drawn by this warp to host memory.
  void evict_device_tile(WarpStats& stats);
  void warp_on_host(const FrameView& frame, const Eigen::Matrix3d& H, const WarpParams& p, WarpStats& stats);
  void warp_on_device(const FrameView& frame, const Eigen::Matrix3d& H, const WarpParams& p, WarpStats& stats);
  // The checks and corners a warp and an overlap share: false where the
  // frame cannot be drawn (nothing to do); its corners' box in world px.
  bool placeable(const FrameView& frame, const Eigen::Matrix3d& H, double box[4]) const;
  void render_on_device(const WorldRect& region, double scale, cv::Point2d at, cv::Mat& out) const;
  // One tile's part of render_region (level: mip_level(scale)).
  void render_tile(std::int64_t key, const Tile& t, const WorldRect& region, double scale, cv::Point2d at, int level,
                   cv::Mat& out) const;
  void mark_drawn(std::int64_t key, Tile& t);
  // The least recently used tile that `eligible` accepts, null when none.
  template <typename Eligible>
  Tile* least_recently_used(Eligible eligible);
  void make_room(const Tile* keep, WarpStats& stats);
  void spill(Tile& t);
  void load(const Tile& t, cv::Mat& color, cv::Mat& weight) const;
  // The tile's pixels: resident, or read from the spill file into scratch.
  void pixels(const Tile& t, const cv::Mat*& color, const cv::Mat*& weight) const;
  std::size_t mip_bytes(int from_level) const;  // a tile's preview levels from `from_level` down
  std::size_t thumb_bytes() const;             // a spilled tile's
  std::size_t resident_bytes() const;  // a resident tile: pixels, weights, previews
  void refresh_mips(const Tile& t, int level) const;
  static void halve(const cv::Mat& from, cv::Mat& to);
  // The preview level to draw from at `scale` (output px per world px): the
  // smallest with a stored pixel per output pixel still, 0 the tile itself.
  int mip_level(double scale) const;
  // Frees the previews (all, or all but the thumbnails) and marks them stale.
  static void drop_mips(Tile& t, bool keep_thumbs);

  CanvasOptions options_;
  int mip_levels_;  // halvings down to a side of 2 px (at least kThumbLevel), at most kMaxMipLevels
  std::unordered_map<std::int64_t, Tile> tiles_;
  std::vector<std::pair<std::int64_t, Tile*>> listed_;  // every tile of tiles_, oldest first
  WorldRect covered_;
  std::size_t resident_ = 0, spilled_ = 0;
  std::int64_t spilled_total_ = 0;  // spills so far
  std::int64_t slots_ = 0;          // slots in the spill file
  int spill_fd_ = -1;
  std::uint64_t clock_ = 0;
  mutable std::vector<std::int64_t> drawn_;  // tiles drawn since take_drawn()
  cv::Mat scratch_xy_, scratch_a_, scratch_w_, scratch_bgr_;  // a host warp's maps, weights and colour
  mutable cv::Mat read_color_, read_weight_;  // spilled tile read back for export
  mutable cv::Mat render_bgr_;                  // a tile's part of a 4-channel render
  mutable cv::Mat read_levels_[2];              // a spilled tile's levels above its thumbnails, for a render
  std::unique_ptr<TileDevice> device_;   // CUDA backend
  std::vector<int> free_device_slots_;
  int device_slots_used_ = 0;            // slots ever handed out
  std::size_t on_device_ = 0;
  mutable cv::Mat device_mask_, device_bgr_;  // a device render's alpha, and its BGR for 3-channel output
};

}  // namespace aeromosaic
