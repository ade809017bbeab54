// The mosaic: a canvas plus the layout of segments. Each segment has its own
// world frame (its first keyframe); a new segment is placed beside everything
// stitched so far, never on top of it.
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "canvas.h"

namespace aeromosaic {

class Mosaic {
 public:
  explicit Mosaic(const CanvasOptions& options = {});

  // Stitches a BGR frame of `segment` placed by H_world (frame px -> the
  // segment's first keyframe px).
  WarpStats add(const cv::Mat& bgr, int segment, const Eigen::Matrix3d& H_world);

  const Canvas& canvas() const { return canvas_; }
  std::int64_t frames() const { return frames_; }
  // Offset of a segment's world frame in canvas coordinates.
  Eigen::Vector2d segment_offset(int segment) const;

  // Writes the image (format by extension) and, beside it, `<path>.json`
  // with the canvas origin and the segment layout, both atomic. Full
  // resolution, unless the image would take more than the canvas memory
  // limit: then it is written at the scale that fits (the sidecar says
  // which). Returns the scale written, 0 when nothing was stitched (nothing written).
  double export_to(const std::string& path) const;
  // The sidecar's JSON text for an image written at `scale`.
  std::string sidecar_json(const std::string& image_name, double scale = 1.0) const;
  // The scale export_to() will write at.
  double export_scale() const;

 private:
  Canvas canvas_;
  std::map<int, Eigen::Vector2d> offsets_;
  std::map<int, std::int64_t> segment_frames_;
  std::int64_t frames_ = 0;
};

}  // namespace aeromosaic
