// The mosaic: a canvas plus the layout of segments. Each segment has its own
// world frame (its first keyframe) and its own region of the canvas, so a
// segment that grows later (tracking rejoined it) never runs into another.
// In the output, segments stand side by side in id order, never on top of
// each other.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "mosaic/canvas.h"
#include "mosaic/exposure.h"

namespace aeromosaic {

class Mosaic {
 public:
  explicit Mosaic(const CanvasOptions& options = {});
  // Tiles drawn by `device` (see Canvas).
  Mosaic(const CanvasOptions& options, std::unique_ptr<TileDevice> device);

  // Stitches a BGR frame of `segment` (>= 0) placed by H_world (frame px ->
  // the segment's first keyframe px). A placement more than 4 million px from
  // the segment's origin is a broken transform: nothing is drawn. With
  // compensate_exposure the frame's gain is estimated from its overlap
  // with the mosaic first and kept under `frame_id` (-1: the count of
  // frames added so far).
  WarpStats add(const cv::Mat& bgr, int segment, const Eigen::Matrix3d& H_world, std::int64_t frame_id = -1);
  // The same for a frame of any layout the canvas takes (Canvas::takes).
  WarpStats add(const FrameView& frame, int segment, const Eigen::Matrix3d& H_world, std::int64_t frame_id = -1);
  // The frames' gains (with compensate_exposure).
  const ExposureModel& exposure() const { return exposure_; }

  const Canvas& canvas() const { return canvas_; }
  std::int64_t frames() const { return frames_; }
  int segments() const { return static_cast<int>(bounds_.size()); }
  // An id past every segment's: where a new flight's segments can start.
  int next_segment_id() const { return bounds_.empty() ? 0 : bounds_.rbegin()->first + 1; }
  // Size of the full-resolution output image (segments side by side).
  std::int64_t width() const;
  std::int64_t height() const;
  // Output-image px (full resolution) of a segment's world origin:
  // image = H_world * frame + offset. Zero for an unknown segment.
  Eigen::Vector2d segment_offset(int segment) const;

  // The layout fitted and centred into `out` (CV_8UC3 or CV_8UC4).
  void render_preview(cv::Mat& out) const;
  // The output image at `scale`: BGRA, alpha 0 where uncovered.
  cv::Mat compose(double scale = 1.0) const;

  // Writes the image (format by extension) and, beside it, `<path>.json`
  // with the layout, both atomic. Full resolution, unless the image would
  // take more than the canvas memory limit: then it is written at the scale
  // that fits, and the full resolution goes to `<path>.tiles/` as PNG
  // pieces of at most 4096 x 4096 px (the sidecar lists them). Returns the
  // scale written, 0 when nothing was stitched (nothing written).
  double export_to(const std::string& path) const;
  // A full-resolution piece of a scaled export: its file in
  // `<image>.tiles/` and where it lies in the full-resolution image.
  struct Piece {
    std::string file;
    std::int64_t x = 0, y = 0, width = 0, height = 0;
  };
  // The sidecar's JSON text for an image written at `scale` (below 1 with
  // the pieces of its full resolution).
  std::string sidecar_json(const std::string& image_name, double scale = 1.0,
                           const std::vector<Piece>& pieces = {}) const;
  // The scale export_to() will write at.
  double export_scale() const;

 private:
  struct Segment {
    WorldRect bounds;        // canvas px covered by the segment
    std::int64_t frames = 0;
    std::int64_t x = 0;      // left edge in the output image
  };
  std::map<int, Segment> layout() const;
  // Output-image px of the world origin of segment `id` laid out as `s`.
  static Eigen::Vector2d offset_of(int id, const Segment& s);
  // Canvas px of a segment's world origin.
  static Eigen::Vector2d origin(int segment);

  Canvas canvas_;
  // The last preview and what it was drawn at (render_preview).
  struct KeptPreview {
    cv::Mat image;
    double scale = 0, ox = 0, oy = 0;
    std::vector<std::int64_t> placed;
  };
  mutable KeptPreview kept_;
  std::map<int, Segment> bounds_;
  std::int64_t frames_ = 0, added_ = 0;
  ExposureModel exposure_;
};

}  // namespace aeromosaic
