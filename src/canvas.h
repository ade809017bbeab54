// The mosaic canvas: world coordinates, fixed-size tiles allocated on demand
// (memory follows the covered area, not the bounding box), a memory limit,
// blending, a downscaled preview and an atomic full-resolution export.
#pragma once

#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace aeromosaic {

enum class BlendMode {
  Overwrite,  // the newest frame wins wherever it has pixels
  Feather,    // running average weighted by distance to the frame's edge
};

const char* to_string(BlendMode mode);

struct CanvasOptions {
  int tile_size = 512;                          // pixels per tile side, [16, 4096]
  std::size_t memory_limit = std::size_t(2048) << 20;  // bytes of tile storage
  BlendMode blend = BlendMode::Feather;
};

void validate(const CanvasOptions& options);

// What one warp did. Tiles beyond the memory limit are not created: the
// parts of a frame that fall there are left out (refused), nothing else moves.
struct WarpStats {
  int tiles_touched = 0;
  int tiles_created = 0;
  int tiles_refused = 0;
};

// World-space integer rectangle (x0, y0 inclusive, x1, y1 exclusive).
struct WorldRect {
  std::int64_t x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  bool empty() const { return x1 <= x0 || y1 <= y0; }
  std::int64_t width() const { return x1 - x0; }
  std::int64_t height() const { return y1 - y0; }
};

class Canvas {
 public:
  explicit Canvas(const CanvasOptions& options = {});
  const CanvasOptions& options() const { return options_; }

  // Warps a BGR 8-bit frame by H (frame px -> world px) into the tiles it touches.
  WarpStats warp(const cv::Mat& bgr, const Eigen::Matrix3d& H);

  // Bounding box of the pixels covered so far (empty before the first warp).
  WorldRect bounds() const { return covered_; }
  std::size_t tiles() const { return tiles_.size(); }
  std::size_t memory_bytes() const { return tiles_.size() * tile_bytes(); }
  std::size_t tile_bytes() const;
  bool limit_reached() const { return limit_reached_; }

  // Renders the whole canvas, scaled to fit and centred, into `out` (CV_8UC3
  // or CV_8UC4 BGR(x), already sized). Uncovered area is black.
  void render_preview(cv::Mat& out) const;
  // The image of bounds() at `scale` (1 = full resolution): BGRA, alpha 0
  // where uncovered.
  cv::Mat compose(double scale = 1.0) const;

 private:
  struct Tile {
    cv::Mat color;   // CV_8UC3
    cv::Mat weight;  // CV_32FC1, 0 = empty
  };
  static std::int64_t key(std::int64_t tx, std::int64_t ty) { return (ty << 32) ^ (tx & 0xffffffff); }
  Tile* tile(std::int64_t tx, std::int64_t ty, bool create, WarpStats& stats);
  const cv::Mat& feather_weights(cv::Size size);

  CanvasOptions options_;
  std::unordered_map<std::int64_t, Tile> tiles_;
  WorldRect covered_;
  bool limit_reached_ = false;
  cv::Mat weights_;              // feather weights of the last frame size
  cv::Mat warped_, warped_w_;    // per-tile scratch
};

// Writes `image` to `path` atomically: a temporary file in the same folder,
// then a rename, so readers never see a partial file. The format follows the
// extension (.png, .tif/.tiff, .jpg). Throws std::runtime_error on failure.
void write_image_atomic(const std::string& path, const cv::Mat& image, const std::vector<int>& params = {});
// Same for a text file.
void write_text_atomic(const std::string& path, const std::string& text);
// Throws std::runtime_error unless a file can be created next to `path`
// (checked at start so that a bad location fails before the flight, not at EOS).
void check_writable(const std::string& path);

}  // namespace aeromosaic
