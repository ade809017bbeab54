#include "mosaic/mosaic.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <utility>

#include <sys/stat.h>

#include "core/files.h"
#include "io/json.h"
#include "mosaic/tile_device.h"

namespace aeromosaic {

namespace {
constexpr double kSegmentGap = 64.0;                  // output px between segments
constexpr double kSegmentStride = double(1 << 24);    // canvas px between segment origins
constexpr double kSegmentReach = kSegmentStride / 4;  // farthest a frame may land from its origin
constexpr int kPieceSide = 4096;                      // full-resolution pieces of a scaled export
}  // namespace

Mosaic::Mosaic(const CanvasOptions& options) : canvas_(options) {}

Mosaic::Mosaic(const CanvasOptions& options, std::unique_ptr<TileDevice> device)
    : canvas_(options, std::move(device)) {}

Eigen::Vector2d Mosaic::origin(int segment) { return {double(segment) * kSegmentStride, 0.0}; }

std::map<int, Mosaic::Segment> Mosaic::layout() const {
  std::map<int, Segment> out = bounds_;
  double x = 0;
  for (auto& kv : out) {
    kv.second.x = static_cast<std::int64_t>(x);
    x += double(kv.second.bounds.width()) + kSegmentGap;
  }
  return out;
}

std::int64_t Mosaic::width() const {
  std::int64_t w = 0;
  for (const auto& kv : bounds_) w += kv.second.bounds.width();
  return bounds_.empty() ? 0 : w + static_cast<std::int64_t>(kSegmentGap) * static_cast<std::int64_t>(bounds_.size() - 1);
}

std::int64_t Mosaic::height() const {
  std::int64_t h = 0;
  for (const auto& kv : bounds_) h = std::max(h, kv.second.bounds.height());
  return h;
}

Eigen::Vector2d Mosaic::offset_of(int id, const Segment& s) {
  const Eigen::Vector2d o = origin(id);
  return {o.x() - double(s.bounds.x0) + double(s.x), o.y() - double(s.bounds.y0)};
}

Eigen::Vector2d Mosaic::segment_offset(int segment) const {
  const auto l = layout();
  auto it = l.find(segment);
  return it == l.end() ? Eigen::Vector2d::Zero() : offset_of(segment, it->second);
}

WarpStats Mosaic::add(const cv::Mat& bgr, int segment, const Eigen::Matrix3d& H_world, std::int64_t frame_id) {
  CV_Assert(bgr.type() == CV_8UC3);
  return add(bgr_frame(bgr.data, bgr.step, bgr.cols, bgr.rows), segment, H_world, frame_id);
}

WarpStats Mosaic::add(const FrameView& frame, int segment, const Eigen::Matrix3d& H_world, std::int64_t frame_id) {
  if (segment < 0) throw std::invalid_argument("segment id must not be negative");
  const double w = frame.width, h = frame.height;
  for (const auto& c : {Eigen::Vector2d(0, 0), Eigen::Vector2d(w, 0), Eigen::Vector2d(w, h), Eigen::Vector2d(0, h)}) {
    const Eigen::Vector3d q = H_world * Eigen::Vector3d(c.x(), c.y(), 1.0);
    if (!(q.z() > 1e-9) || !q.allFinite() || std::abs(q.x() / q.z()) > kSegmentReach ||
        std::abs(q.y() / q.z()) > kSegmentReach)
      return {};
  }
  const Eigen::Vector2d o = origin(segment);
  Eigen::Matrix3d T = Eigen::Matrix3d::Identity();
  T(0, 2) = o.x();
  T(1, 2) = o.y();
  const std::int64_t id = frame_id >= 0 ? frame_id : added_;
  ++added_;
  WarpStats s;
  if (canvas_.options().compensate_exposure) {
    const std::array<float, 3> gain = exposure_.estimate(id, canvas_.overlap(frame, T * H_world));
    s = canvas_.warp(frame, T * H_world, gain.data());
  } else {
    s = canvas_.warp(frame, T * H_world);
  }
  if (s.tiles_touched > 0) {
    ++frames_;
    Segment& seg = bounds_[segment];
    ++seg.frames;
    seg.bounds = seg.bounds.united(s.covered);
  }
  return s;
}

void Mosaic::render_preview(cv::Mat& out) const {
  CV_Assert(out.type() == CV_8UC3 || out.type() == CV_8UC4);
  const std::vector<std::int64_t> drawn = canvas_.take_drawn();
  const double W = double(width()), H = double(height());
  if (W <= 0 || H <= 0 || out.empty()) {
    out.setTo(cv::Scalar::all(0));
    kept_.image.release();
    return;
  }
  const double scale = std::min(double(out.cols) / W, double(out.rows) / H);
  const double ox = (out.cols - scale * W) / 2.0, oy = (out.rows - scale * H) / 2.0;
  std::vector<std::int64_t> placed;  // per segment: bounds and left edge
  const std::map<int, Segment> segments = layout();
  for (const auto& kv : segments)
    for (const std::int64_t v : {kv.second.bounds.x0, kv.second.bounds.y0, kv.second.bounds.x1, kv.second.bounds.y1,
                                 kv.second.x})
      placed.push_back(v);
  // The last preview, kept: where the layout, the scale and the output are
  // the same (a survey's frames inside the mosaic's bounds), only the tiles
  // drawn since are drawn again, so a preview costs its new tiles, not the
  // whole mosaic. Device tiles are drawn whole by the device each time:
  // straight into `out`, nothing kept.
  const bool on_device = canvas_.renders_on_device();
  const bool same = !on_device && !kept_.image.empty() && kept_.image.size() == out.size() &&
                    kept_.image.type() == out.type() && kept_.scale == scale && kept_.ox == ox && kept_.oy == oy &&
                    kept_.placed == placed;
  if (on_device) kept_.image.release();
  else if (!same) kept_.image.create(out.size(), out.type());
  cv::Mat& target = on_device ? out : kept_.image;
  if (!same) target.setTo(cv::Scalar::all(0));
  for (const auto& kv : segments) {
    const cv::Point2d at(ox + scale * double(kv.second.x), oy);
    if (same)
      canvas_.render_region(kv.second.bounds, scale, at, target, drawn);
    else
      canvas_.render_region(kv.second.bounds, scale, at, target);
  }
  if (on_device) return;
  kept_.scale = scale;
  kept_.ox = ox;
  kept_.oy = oy;
  kept_.placed = std::move(placed);
  kept_.image.copyTo(out);
}

cv::Mat Mosaic::compose(double scale) const {
  if (bounds_.empty()) return cv::Mat();
  const int W = std::max(1, int(std::ceil(double(width()) * scale)));
  const int H = std::max(1, int(std::ceil(double(height()) * scale)));
  cv::Mat img = cv::Mat::zeros(H, W, CV_8UC4);
  for (const auto& kv : layout())
    canvas_.compose_region(kv.second.bounds, scale, cv::Point(int(std::floor(double(kv.second.x) * scale)), 0), img);
  return img;
}

std::string Mosaic::sidecar_json(const std::string& image_name, double scale, const std::vector<Piece>& pieces) const {
  Json j;
  j["format"] = "gst-aeromosaic mosaic sidecar";
  j["version"] = 2;
  j["image"] = image_name;
  // Image size and its scale: image px = full-resolution px * scale.
  j["width"] = static_cast<std::int64_t>(std::ceil(double(width()) * scale));
  j["height"] = static_cast<std::int64_t>(std::ceil(double(height()) * scale));
  j["scale"] = scale;
  j["full_width"] = width();
  j["full_height"] = height();
  j["tile_size"] = canvas_.options().tile_size;
  j["tiles"] = static_cast<std::int64_t>(canvas_.tiles());
  j["blend"] = to_string(canvas_.options().blend);
  j["frames_stitched"] = frames_;
  j["memory_limit_bytes"] = static_cast<std::int64_t>(canvas_.options().memory_limit);
  j["tiles_spilled_to_disk"] = static_cast<std::int64_t>(canvas_.spilled_tiles());
  if (canvas_.options().compensate_exposure || canvas_.options().vignetting != 0.f) {
    // Only then, so the sidecars of mosaics without them stay as they were.
    j["vignetting"] = double(canvas_.options().vignetting);
    Json& gains = j["gains"] = Json::array();
    for (const auto& kv : exposure_.gains())
      gains.push_back({{"frame", kv.first},
                       {"gain", {double(kv.second.gain[0]), double(kv.second.gain[1]), double(kv.second.gain[2])}},
                       {"overlap_px", static_cast<std::int64_t>(kv.second.sums.n)}});
  }
  Json& segments = j["segments"] = Json::array();
  for (const auto& kv : layout()) {
    const Eigen::Vector2d off = offset_of(kv.first, kv.second);
    Json s;
    s["id"] = kv.first;
    // Full-resolution px of the segment's world origin (its first keyframe's
    // pixel 0,0): image = H_world * frame + offset.
    s["offset"] = {off.x(), off.y()};
    // The segment's rectangle in the full-resolution image: x, y, w, h.
    s["rect"] = {kv.second.x, std::int64_t(0), kv.second.bounds.width(), kv.second.bounds.height()};
    s["frames"] = kv.second.frames;
    segments.push_back(std::move(s));
  }
  if (scale < 1.0) {
    Json& p = j["full_resolution_pieces"];
    p["folder"] = image_name + ".tiles";
    Json& files = p["files"] = Json::array();
    for (const Piece& piece : pieces)
      files.push_back(
          {{"file", piece.file}, {"x", piece.x}, {"y", piece.y}, {"width", piece.width}, {"height", piece.height}});
  }
  return dump_json(j) + "\n";
}

double Mosaic::export_scale() const {
  const double bytes = double(width()) * double(height()) * 4.0;
  const double limit = double(canvas_.options().memory_limit);
  return bytes <= limit ? 1.0 : std::sqrt(limit / bytes);
}

double Mosaic::export_to(const std::string& path) const {
  if (bounds_.empty()) return 0.0;
  const double scale = export_scale();
  const std::string name = split_path(path).base;
  std::vector<Piece> pieces;
  if (scale < 1.0) {
    // Nothing is lost to the scaled image: the full resolution goes out in
    // pieces, each composed and written on its own.
    const std::string dir = path + ".tiles";
    if (::mkdir(dir.c_str(), 0777) != 0 && errno != EEXIST)
      throw std::runtime_error("cannot create " + dir + ": " + std::strerror(errno));
    for (const auto& kv : layout()) {
      const WorldRect& b = kv.second.bounds;
      for (std::int64_t y = b.y0; y < b.y1; y += kPieceSide) {
        for (std::int64_t x = b.x0; x < b.x1; x += kPieceSide) {
          const WorldRect r{x, y, std::min(x + kPieceSide, b.x1), std::min(y + kPieceSide, b.y1)};
          cv::Mat piece = cv::Mat::zeros(int(r.height()), int(r.width()), CV_8UC4);
          canvas_.compose_region(r, 1.0, cv::Point(0, 0), piece);
          std::vector<cv::Mat> ch;
          cv::split(piece, ch);
          if (cv::countNonZero(ch[3]) == 0) continue;
          const std::int64_t ix = kv.second.x + (x - b.x0), iy = y - b.y0;
          const std::string file = "s" + std::to_string(kv.first) + "_" + std::to_string(ix) + "_" + std::to_string(iy) + ".png";
          write_image_atomic(dir + "/" + file, piece);
          pieces.push_back({file, ix, iy, r.width(), r.height()});
        }
      }
    }
  }
  write_image_atomic(path, compose(scale));
  write_text_atomic(path + ".json", sidecar_json(name, scale, pieces));
  return scale;
}

}  // namespace aeromosaic
