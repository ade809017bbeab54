#include "canvas.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include <fcntl.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace aeromosaic {

const char* to_string(BlendMode mode) { return mode == BlendMode::Overwrite ? "overwrite" : "feather"; }

void validate(const CanvasOptions& o) {
  if (o.tile_size < 16 || o.tile_size > 4096)
    throw std::invalid_argument("tile size " + std::to_string(o.tile_size) + " is outside [16, 4096]");
}

namespace {

std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  std::int64_t q = a / b;
  if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
  return q;
}

}  // namespace

Canvas::Canvas(const CanvasOptions& options) : options_(options) { validate(options_); }

std::size_t Canvas::tile_bytes() const {
  const std::size_t px = static_cast<std::size_t>(options_.tile_size) * options_.tile_size;
  return px * (3 + sizeof(float));
}

Canvas::Tile* Canvas::tile(std::int64_t tx, std::int64_t ty, bool create, WarpStats& stats) {
  auto it = tiles_.find(key(tx, ty));
  if (it != tiles_.end()) return &it->second;
  if (!create) return nullptr;
  if (memory_bytes() + tile_bytes() > options_.memory_limit) {
    limit_reached_ = true;
    ++stats.tiles_refused;
    return nullptr;
  }
  Tile& t = tiles_[key(tx, ty)];
  t.color = cv::Mat::zeros(options_.tile_size, options_.tile_size, CV_8UC3);
  t.weight = cv::Mat::zeros(options_.tile_size, options_.tile_size, CV_32FC1);
  ++stats.tiles_created;
  return &t;
}

// Distance to the nearest frame edge, in pixels, at least 1 inside the frame.
const cv::Mat& Canvas::feather_weights(cv::Size size) {
  if (weights_.size() != size) {
    weights_.create(size, CV_32FC1);
    for (int y = 0; y < size.height; ++y) {
      float* row = weights_.ptr<float>(y);
      const int dy = std::min(y, size.height - 1 - y);
      for (int x = 0; x < size.width; ++x) row[x] = 1.0f + static_cast<float>(std::min(dy, std::min(x, size.width - 1 - x)));
    }
  }
  return weights_;
}

WarpStats Canvas::warp(const cv::Mat& bgr, const Eigen::Matrix3d& H) {
  WarpStats stats;
  CV_Assert(bgr.type() == CV_8UC3);
  if (bgr.empty()) return stats;
  // Frame corners in world coordinates give the tiles to visit.
  double minx = 1e300, miny = 1e300, maxx = -1e300, maxy = -1e300;
  const double cx[4] = {0, double(bgr.cols), double(bgr.cols), 0};
  const double cy[4] = {0, 0, double(bgr.rows), double(bgr.rows)};
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d q = H * Eigen::Vector3d(cx[i], cy[i], 1.0);
    if (q.z() <= 1e-9 || !q.allFinite()) return stats;  // not a valid placement
    minx = std::min(minx, q.x() / q.z());
    maxx = std::max(maxx, q.x() / q.z());
    miny = std::min(miny, q.y() / q.z());
    maxy = std::max(maxy, q.y() / q.z());
  }
  const double limit = 1e8;  // a frame thrown this far is a broken transform
  if (maxx - minx > limit || maxy - miny > limit || std::abs(minx) > limit || std::abs(miny) > limit)
    return stats;
  const std::int64_t T = options_.tile_size;
  const std::int64_t tx0 = floor_div(static_cast<std::int64_t>(std::floor(minx)), T);
  const std::int64_t tx1 = floor_div(static_cast<std::int64_t>(std::ceil(maxx)), T);
  const std::int64_t ty0 = floor_div(static_cast<std::int64_t>(std::floor(miny)), T);
  const std::int64_t ty1 = floor_div(static_cast<std::int64_t>(std::ceil(maxy)), T);

  const cv::Mat& w = feather_weights(bgr.size());
  cv::Mat Hcv(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) Hcv.at<double>(r, c) = H(r, c);

  for (std::int64_t ty = ty0; ty <= ty1; ++ty) {
    for (std::int64_t tx = tx0; tx <= tx1; ++tx) {
      // Frame -> tile pixels: translate world by the tile origin.
      cv::Mat shift = (cv::Mat_<double>(3, 3) << 1, 0, -double(tx * T), 0, 1, -double(ty * T), 0, 0, 1);
      const cv::Mat M = shift * Hcv;
      cv::warpPerspective(w, warped_w_, M, cv::Size(int(T), int(T)), cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
      double maxw = 0;
      cv::minMaxLoc(warped_w_, nullptr, &maxw);
      if (maxw <= 0.0) continue;  // the frame's box touches the tile, the frame does not
      Tile* t = tile(tx, ty, true, stats);
      if (!t) continue;
      ++stats.tiles_touched;
      cv::warpPerspective(bgr, warped_, M, cv::Size(int(T), int(T)), cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
      for (int y = 0; y < int(T); ++y) {
        const float* nw = warped_w_.ptr<float>(y);
        const cv::Vec3b* np = warped_.ptr<cv::Vec3b>(y);
        float* ow = t->weight.ptr<float>(y);
        cv::Vec3b* op = t->color.ptr<cv::Vec3b>(y);
        for (int x = 0; x < int(T); ++x) {
          // Bilinear weights fade at the frame edge; below 0.5 the colour is
          // mixed with the black border and is not used.
          const float a = nw[x];
          if (a < 0.5f) continue;
          if (options_.blend == BlendMode::Overwrite || ow[x] <= 0.f) {
            op[x] = np[x];
            ow[x] = std::max(a, 1e-3f);
          } else {
            const float s = a / (a + ow[x]);
            for (int c = 0; c < 3; ++c)
              op[x][c] = cv::saturate_cast<std::uint8_t>(op[x][c] + s * (float(np[x][c]) - float(op[x][c])));
            ow[x] = std::min(ow[x] + a, 1e6f);
          }
        }
      }
    }
  }
  if (stats.tiles_touched > 0) {
    const WorldRect r{static_cast<std::int64_t>(std::floor(minx)), static_cast<std::int64_t>(std::floor(miny)),
                      static_cast<std::int64_t>(std::ceil(maxx)), static_cast<std::int64_t>(std::ceil(maxy))};
    if (covered_.empty()) {
      covered_ = r;
    } else {
      covered_.x0 = std::min(covered_.x0, r.x0);
      covered_.y0 = std::min(covered_.y0, r.y0);
      covered_.x1 = std::max(covered_.x1, r.x1);
      covered_.y1 = std::max(covered_.y1, r.y1);
    }
  }
  return stats;
}

void Canvas::render_preview(cv::Mat& out) const {
  CV_Assert(out.type() == CV_8UC3 || out.type() == CV_8UC4);
  out.setTo(cv::Scalar::all(0));
  if (covered_.empty() || out.empty()) return;
  const double scale = std::min(double(out.cols) / double(covered_.width()), double(out.rows) / double(covered_.height()));
  const double ox = (out.cols - scale * double(covered_.width())) / 2.0;
  const double oy = (out.rows - scale * double(covered_.height())) / 2.0;
  const std::int64_t T = options_.tile_size;
  cv::Mat small, small4;
  for (const auto& kv : tiles_) {
    const std::int64_t ty = kv.first >> 32;
    const std::int64_t tx = static_cast<std::int32_t>(kv.first & 0xffffffff);
    const double x0 = ox + scale * double(tx * T - covered_.x0), y0 = oy + scale * double(ty * T - covered_.y0);
    const double x1 = x0 + scale * double(T), y1 = y0 + scale * double(T);
    const int ix0 = std::max(0, int(std::floor(x0))), iy0 = std::max(0, int(std::floor(y0)));
    const int ix1 = std::min(out.cols, int(std::floor(x1))), iy1 = std::min(out.rows, int(std::floor(y1)));
    if (ix1 <= ix0 || iy1 <= iy0) continue;
    // The part of the tile that lands in [ix0, ix1) x [iy0, iy1).
    const int sx0 = std::clamp(int((ix0 - x0) / scale), 0, int(T) - 1);
    const int sy0 = std::clamp(int((iy0 - y0) / scale), 0, int(T) - 1);
    const int sx1 = std::clamp(int(std::ceil((ix1 - x0) / scale)), sx0 + 1, int(T));
    const int sy1 = std::clamp(int(std::ceil((iy1 - y0) / scale)), sy0 + 1, int(T));
    const cv::Mat src = kv.second.color(cv::Rect(sx0, sy0, sx1 - sx0, sy1 - sy0));
    cv::resize(src, small, cv::Size(ix1 - ix0, iy1 - iy0), 0, 0, cv::INTER_AREA);
    cv::Mat dst = out(cv::Rect(ix0, iy0, ix1 - ix0, iy1 - iy0));
    if (out.type() == CV_8UC4) {
      cv::cvtColor(small, small4, cv::COLOR_BGR2BGRA);
      small4.copyTo(dst);
    } else {
      small.copyTo(dst);
    }
  }
}

cv::Mat Canvas::compose(double scale) const {
  if (covered_.empty()) return cv::Mat();
  const std::int64_t T = options_.tile_size;
  if (scale < 1.0) {
    // Reduced: each tile's colour and coverage resized into its place.
    const int W = std::max(1, int(std::ceil(double(covered_.width()) * scale)));
    const int H = std::max(1, int(std::ceil(double(covered_.height()) * scale)));
    cv::Mat img = cv::Mat::zeros(H, W, CV_8UC4);
    cv::Mat c, m, cov;
    for (const auto& kv : tiles_) {
      const std::int64_t ty = kv.first >> 32;
      const std::int64_t tx = static_cast<std::int32_t>(kv.first & 0xffffffff);
      const int x0 = int(std::floor(double(tx * T - covered_.x0) * scale));
      const int y0 = int(std::floor(double(ty * T - covered_.y0) * scale));
      const int x1 = int(std::floor(double((tx + 1) * T - covered_.x0) * scale));
      const int y1 = int(std::floor(double((ty + 1) * T - covered_.y0) * scale));
      const cv::Rect dst = cv::Rect(x0, y0, x1 - x0, y1 - y0) & cv::Rect(0, 0, W, H);
      if (dst.width <= 0 || dst.height <= 0 || x1 <= x0 || y1 <= y0) continue;
      cv::resize(kv.second.color, c, cv::Size(x1 - x0, y1 - y0), 0, 0, cv::INTER_AREA);
      cov = kv.second.weight > 0.f;
      cv::resize(cov, m, cv::Size(x1 - x0, y1 - y0), 0, 0, cv::INTER_AREA);
      const cv::Rect src(dst.x - x0, dst.y - y0, dst.width, dst.height);
      for (int y = 0; y < dst.height; ++y) {
        const cv::Vec3b* cp = c.ptr<cv::Vec3b>(src.y + y) + src.x;
        const uchar* mp = m.ptr<uchar>(src.y + y) + src.x;
        cv::Vec4b* o = img.ptr<cv::Vec4b>(dst.y + y) + dst.x;
        for (int x = 0; x < dst.width; ++x)
          if (mp[x] >= 128) o[x] = cv::Vec4b(cp[x][0], cp[x][1], cp[x][2], 255);
      }
    }
    return img;
  }
  cv::Mat img = cv::Mat::zeros(int(covered_.height()), int(covered_.width()), CV_8UC4);
  for (const auto& kv : tiles_) {
    const std::int64_t ty = kv.first >> 32;
    const std::int64_t tx = static_cast<std::int32_t>(kv.first & 0xffffffff);
    const cv::Rect tile_rect(int(tx * T - covered_.x0), int(ty * T - covered_.y0), int(T), int(T));
    const cv::Rect dst = tile_rect & cv::Rect(0, 0, img.cols, img.rows);
    if (dst.empty()) continue;
    const cv::Rect src(dst.x - tile_rect.x, dst.y - tile_rect.y, dst.width, dst.height);
    for (int y = 0; y < dst.height; ++y) {
      const cv::Vec3b* c = kv.second.color.ptr<cv::Vec3b>(src.y + y) + src.x;
      const float* w = kv.second.weight.ptr<float>(src.y + y) + src.x;
      cv::Vec4b* o = img.ptr<cv::Vec4b>(dst.y + y) + dst.x;
      for (int x = 0; x < dst.width; ++x)
        if (w[x] > 0.f) o[x] = cv::Vec4b(c[x][0], c[x][1], c[x][2], 255);
    }
  }
  return img;
}

namespace {

std::string temp_name(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "" : path.substr(0, slash + 1);
  const std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
  const std::size_t dot = base.find_last_of('.');
  const std::string ext = dot == std::string::npos ? "" : base.substr(dot);
  return dir + "." + base + ".tmp-" + std::to_string(::getpid()) + ext;
}

void commit(const std::string& tmp, const std::string& path) {
  const int fd = ::open(tmp.c_str(), O_RDONLY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string err = std::strerror(errno);
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot rename " + tmp + " to " + path + ": " + err);
  }
}

}  // namespace

void write_image_atomic(const std::string& path, const cv::Mat& image, const std::vector<int>& params) {
  const std::string tmp = temp_name(path);
  bool ok = false;
  try {
    ok = cv::imwrite(tmp, image, params);
  } catch (const cv::Exception& e) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write " + path + ": " + e.what());
  }
  if (!ok) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write " + path + " (unknown extension or unwritable folder)");
  }
  commit(tmp, path);
}

void write_text_atomic(const std::string& path, const std::string& text) {
  const std::string tmp = temp_name(path);
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error("cannot create " + tmp + ": " + std::strerror(errno));
  const bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  if (std::fclose(f) != 0 || !ok) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write " + path);
  }
  commit(tmp, path);
}

void check_writable(const std::string& path) {
  if (path.empty()) throw std::runtime_error("empty file name");
  const std::string tmp = temp_name(path) + ".probe";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error("cannot write next to " + path + ": " + std::strerror(errno));
  std::fclose(f);
  std::remove(tmp.c_str());
}

}  // namespace aeromosaic
