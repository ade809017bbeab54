#include "mosaic.h"

#include <cmath>
#include <sstream>

#include "json.h"

namespace aeromosaic {

namespace {
constexpr double kSegmentGap = 64.0;  // pixels between segments in the output
}

Mosaic::Mosaic(const CanvasOptions& options) : canvas_(options) {}

Eigen::Vector2d Mosaic::segment_offset(int segment) const {
  auto it = offsets_.find(segment);
  return it == offsets_.end() ? Eigen::Vector2d::Zero() : it->second;
}

WarpStats Mosaic::add(const cv::Mat& bgr, int segment, const Eigen::Matrix3d& H_world) {
  auto it = offsets_.find(segment);
  if (it == offsets_.end()) {
    // A new segment starts right of everything stitched so far, top-aligned.
    const WorldRect b = canvas_.bounds();
    const Eigen::Vector2d offset = b.empty() ? Eigen::Vector2d::Zero()
                                             : Eigen::Vector2d(double(b.x1) + kSegmentGap, double(b.y0));
    it = offsets_.emplace(segment, offset).first;
  }
  Eigen::Matrix3d T = Eigen::Matrix3d::Identity();
  T(0, 2) = it->second.x();
  T(1, 2) = it->second.y();
  const WarpStats s = canvas_.warp(bgr, T * H_world);
  if (s.tiles_touched > 0) {
    ++frames_;
    ++segment_frames_[segment];
  }
  return s;
}

std::string Mosaic::sidecar_json(const std::string& image_name, double scale) const {
  const WorldRect b = canvas_.bounds();
  JsonWriter j;
  j.begin_object();
  j.key("format").value("gst-aeromosaic mosaic sidecar");
  j.key("version").value(1);
  j.key("image").value(image_name);
  // Image size, and its scale: canvas = image / scale + origin.
  j.key("width").value(static_cast<std::int64_t>(std::ceil(double(b.width()) * scale)));
  j.key("height").value(static_cast<std::int64_t>(std::ceil(double(b.height()) * scale)));
  j.key("scale").value(scale);
  j.key("canvas_width").value(b.width());
  j.key("canvas_height").value(b.height());
  // Canvas coordinates of the image's top-left pixel.
  j.key("origin").begin_array().value(b.x0).value(b.y0).end_array();
  j.key("tile_size").value(canvas_.options().tile_size);
  j.key("tiles").value(static_cast<std::int64_t>(canvas_.tiles()));
  j.key("blend").value(to_string(canvas_.options().blend));
  j.key("frames_stitched").value(frames_);
  j.key("memory_limit_bytes").value(static_cast<std::int64_t>(canvas_.options().memory_limit));
  j.key("memory_limit_reached").value(canvas_.limit_reached());
  j.key("segments").begin_array();
  for (const auto& kv : offsets_) {
    j.begin_object();
    j.key("id").value(kv.first);
    // Canvas coordinates of the segment's world origin (its first keyframe's
    // pixel 0,0): canvas = H_world * frame + offset.
    j.key("offset").begin_array().value(kv.second.x()).value(kv.second.y()).end_array();
    auto f = segment_frames_.find(kv.first);
    j.key("frames").value(f == segment_frames_.end() ? std::int64_t(0) : f->second);
    j.end_object();
  }
  j.end_array();
  j.end_object();
  return j.str() + "\n";
}

double Mosaic::export_scale() const {
  const WorldRect b = canvas_.bounds();
  const double bytes = double(b.width()) * double(b.height()) * 4.0;
  const double limit = double(canvas_.options().memory_limit);
  return bytes <= limit ? 1.0 : std::sqrt(limit / bytes);
}

double Mosaic::export_to(const std::string& path) const {
  if (canvas_.bounds().empty()) return 0.0;
  const double scale = export_scale();
  const cv::Mat img = canvas_.compose(scale);
  write_image_atomic(path, img);
  const std::size_t slash = path.find_last_of('/');
  write_text_atomic(path + ".json", sidecar_json(slash == std::string::npos ? path : path.substr(slash + 1), scale));
  return scale;
}

}  // namespace aeromosaic
