#include "sim/fidelity.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include <Eigen/LU>
#include <opencv2/imgproc.hpp>

#include "geometry/estimate.h"
#include "io/json.h"
#include "sim/metrics.h"

namespace aeromosaic {

namespace {

double zncc(const cv::Mat& a, const cv::Mat& b) {
  cv::Scalar ma, sa, mb, sb;
  cv::meanStdDev(a, ma, sa);
  cv::meanStdDev(b, mb, sb);
  if (sa[0] < 2.0 || sb[0] < 1e-6) return std::nan("");  // a flat window says nothing
  cv::Mat da, db;
  a.convertTo(da, CV_64F, 1.0, -ma[0]);
  b.convertTo(db, CV_64F, 1.0, -mb[0]);
  return da.dot(db) / (double(a.total()) * sa[0] * sb[0]);
}

// The variance of the Laplacian over the variance of the grey levels.
double sharpness_of(const cv::Mat& grey, const cv::Mat& mask) {
  cv::Mat lap;
  cv::Laplacian(grey, lap, CV_32F);
  cv::Scalar m, s, gm, gs;
  cv::meanStdDev(lap, m, s, mask);
  cv::meanStdDev(grey, gm, gs, mask);
  return gs[0] > 0 ? s[0] * s[0] / (gs[0] * gs[0]) : 0.0;
}

}  // namespace

std::vector<PlacedFrame> place_frames(const std::vector<TrajectoryRecord>& records, const std::string& sidecar) {
  const Json j = read_json_file(sidecar);
  const double scale = j.at("scale").get<double>();
  std::map<int, Eigen::Vector2d> offsets;
  for (const Json& s : j.at("segments")) offsets[s.at("id").get<int>()] = {s.at("offset")[0].get<double>(), s.at("offset")[1].get<double>()};
  std::vector<PlacedFrame> out;
  for (const TrajectoryRecord& r : records) {
    if (r.status == FrameStatus::Lost || !r.H_world) continue;
    const auto it = offsets.find(r.segment);
    if (it == offsets.end()) continue;
    Eigen::Matrix3d T = Eigen::Matrix3d::Identity();
    T(0, 2) = it->second.x();
    T(1, 2) = it->second.y();
    Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
    S(0, 0) = S(1, 1) = scale;
    out.push_back({r.frame, S * T * from_row_major(*r.H_world)});
  }
  return out;
}

FidelityReport fidelity(const cv::Mat& mosaic, const std::vector<PlacedFrame>& frames,
                        const std::function<cv::Mat(std::int64_t)>& load, const FidelityOptions& o) {
  CV_Assert(mosaic.type() == CV_8UC4);
  FidelityReport rep;
  std::vector<double> all_zncc, sharpness;
  cv::Mat grey_mosaic, alpha;
  cv::cvtColor(mosaic, grey_mosaic, cv::COLOR_BGRA2GRAY);
  cv::extractChannel(mosaic, alpha, 3);
  // Each frame's centre and outline in the mosaic, for the seams.
  struct Footprint {
    Eigen::Matrix3d to_frame;
    Eigen::Vector2d centre;
    int w, h;
    cv::Mat grey;  // CV_32F, vignetting taken out
  };
  std::vector<Footprint> feet;
  for (const PlacedFrame& f : frames) {
    const cv::Mat bgr = load(f.frame);
    if (bgr.empty()) continue;
    cv::Mat M(3, 3, CV_64F);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) M.at<double>(r, c) = f.to_mosaic(r, c);
    // The frame's grey levels over its vignetting.
    cv::Mat grey, grey8;
    cv::cvtColor(bgr, grey8, cv::COLOR_BGR2GRAY);
    grey8.convertTo(grey, CV_32F);
    if (o.vignetting != 0.0) {
      const float cx = 0.5f * float(grey.cols - 1), cy = 0.5f * float(grey.rows - 1), k = float(o.vignetting);
      for (int y = 0; y < grey.rows; ++y)
        for (int x = 0; x < grey.cols; ++x) {
          const float dx = float(x) - cx, dy = float(y) - cy;
          grey.at<float>(y, x) /= 1.f + k * (dx * dx + dy * dy) / (cx * cx + cy * cy);
        }
    }
    feet.push_back({f.to_mosaic.inverse(), apply(f.to_mosaic, Eigen::Vector2d(0.5 * (bgr.cols - 1), 0.5 * (bgr.rows - 1))),
                    bgr.cols, bgr.rows, grey});
    // The mosaic seen from the frame: to_mosaic maps the frame's pixels
    // into it, warpPerspective's inverse map.
    cv::Mat back, cover;
    cv::warpPerspective(grey_mosaic, back, M, bgr.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT);
    back.convertTo(back, CV_32F);
    cv::warpPerspective(alpha, cover, M, bgr.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT);
    cover = cover == 255;
    // The frame through the same two resamplings: into the mosaic's grid
    // (its footprint's box) and back.
    const Eigen::Vector2d c0 = apply(f.to_mosaic, Eigen::Vector2d(0, 0)), c1 = apply(f.to_mosaic, Eigen::Vector2d(bgr.cols, 0)),
                          c2 = apply(f.to_mosaic, Eigen::Vector2d(bgr.cols, bgr.rows)),
                          c3 = apply(f.to_mosaic, Eigen::Vector2d(0, bgr.rows));
    const double bx = std::floor(std::min({c0.x(), c1.x(), c2.x(), c3.x()})) - 1;
    const double by = std::floor(std::min({c0.y(), c1.y(), c2.y(), c3.y()})) - 1;
    const int bw = int(std::ceil(std::max({c0.x(), c1.x(), c2.x(), c3.x()}) - bx)) + 2;
    const int bh = int(std::ceil(std::max({c0.y(), c1.y(), c2.y(), c3.y()}) - by)) + 2;
    cv::Mat Mb = M.clone(), there, resampled;
    Mb.row(0) -= bx * Mb.row(2);
    Mb.row(1) -= by * Mb.row(2);
    cv::warpPerspective(grey, there, Mb, cv::Size(bw, bh), cv::INTER_LINEAR, cv::BORDER_REFLECT);
    cv::warpPerspective(there, resampled, Mb, bgr.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REFLECT);
    FrameFidelity ff;
    ff.frame = f.frame;
    ff.coverage = double(cv::countNonZero(cover)) / double(cover.total());
    if (ff.coverage < o.min_coverage) continue;
    std::vector<double> z;
    for (int y = 0; y + o.window <= grey.rows; y += o.window)
      for (int x = 0; x + o.window <= grey.cols; x += o.window) {
        const cv::Rect r(x, y, o.window, o.window);
        if (cv::countNonZero(cover(r)) != o.window * o.window) continue;
        const double v = zncc(grey(r), back(r));
        if (std::isfinite(v)) z.push_back(v);
      }
    ff.windows = int(z.size());
    ff.zncc_median = percentile(z, 0.5);
    all_zncc.insert(all_zncc.end(), z.begin(), z.end());
    // Sharpness where the Laplacian reads covered pixels only.
    cv::Mat inner;
    cv::erode(cover, inner, cv::Mat::ones(5, 5, CV_8U));
    const double vf = sharpness_of(resampled, inner);
    ff.sharpness = vf > 0 ? sharpness_of(back, inner) / vf : 0.0;
    sharpness.push_back(ff.sharpness);
    rep.frames.push_back(ff);
  }
  rep.zncc_median = percentile(all_zncc, 0.5);
  rep.zncc_p10 = percentile(all_zncc, 0.1);
  rep.sharpness_median = percentile(sharpness, 0.5);

  // Seams: for frames i, j, points of the line half-way between their
  // centres inside both, where no other frame covering the point has its
  // centre nearer; the strips' means on either side along it.
  const auto inside = [](const Footprint& f, const Eigen::Vector2d& p) {
    const Eigen::Vector2d q = apply(f.to_frame, p);
    return q.x() >= 0 && q.y() >= 0 && q.x() <= f.w - 1 && q.y() <= f.h - 1;
  };
  // The grey level at mosaic point p of the mosaic (false where it is
  // uncovered) and of a frame (false outside it).
  const auto mosaic_at = [&](const Eigen::Vector2d& p, double& v) {
    const int x = int(std::lround(p.x())), y = int(std::lround(p.y()));
    if (x < 0 || y < 0 || x >= mosaic.cols || y >= mosaic.rows || alpha.at<std::uint8_t>(y, x) != 255) return false;
    v = grey_mosaic.at<std::uint8_t>(y, x);
    return true;
  };
  const auto frame_at = [](const Footprint& f, const Eigen::Vector2d& p, double& v) {
    const Eigen::Vector2d q = apply(f.to_frame, p);
    const int x = int(std::lround(q.x())), y = int(std::lround(q.y()));
    if (x < 0 || y < 0 || x >= f.w || y >= f.h) return false;
    v = f.grey.at<float>(y, x);
    return true;
  };
  // Mosaic px per frame px, about (the footprint's size over the frame's).
  const auto scale_of = [](const Footprint& f) { return 1.0 / std::sqrt(std::abs(f.to_frame.topLeftCorner<2, 2>().determinant())); };
  std::vector<double> steps;
  for (std::size_t i = 0; i < feet.size(); ++i)
    for (std::size_t j = i + 1; j < feet.size(); ++j) {
      const Eigen::Vector2d d = feet[j].centre - feet[i].centre;
      const double dist = d.norm();
      if (dist < 40.0) continue;
      const double reach = 0.5 * (std::hypot(double(feet[i].w), double(feet[i].h)) * scale_of(feet[i]) +
                                  std::hypot(double(feet[j].w), double(feet[j].h)) * scale_of(feet[j]));
      if (dist > 2.0 * reach) continue;  // they cannot meet
      const Eigen::Vector2d n = d / dist, along(-n.y(), n.x()), mid = 0.5 * (feet[i].centre + feet[j].centre);
      // Sums over the strips on i's side (0) and j's (1): the mosaic's, frame i's, frame j's.
      double m[2] = {0, 0}, fi[2] = {0, 0}, fj[2] = {0, 0};
      int points = 0;
      for (double t = -reach; t <= reach; t += 1.0) {
        const Eigen::Vector2d p = mid + t * along;
        if (!inside(feet[i], p) || !inside(feet[j], p)) continue;
        const double r = (p - feet[i].centre).norm();
        bool nearest = true;
        for (std::size_t k = 0; k < feet.size() && nearest; ++k)
          if (k != i && k != j && (p - feet[k].centre).norm() < r && inside(feet[k], p)) nearest = false;
        if (!nearest) continue;
        double sm[2] = {0, 0}, si[2] = {0, 0}, sj[2] = {0, 0};
        bool ok = true;
        for (double u = 12.0; u <= 20.0 && ok; u += 1.0)
          for (int side = 0; side < 2 && ok; ++side) {
            const Eigen::Vector2d q = p + (side ? u : -u) * n;
            double a, b, c;
            ok = mosaic_at(q, a) && frame_at(feet[i], q, b) && frame_at(feet[j], q, c);
            sm[side] += a;
            si[side] += b;
            sj[side] += c;
          }
        if (!ok) continue;
        for (int side = 0; side < 2; ++side) {
          m[side] += sm[side];
          fi[side] += si[side];
          fj[side] += sj[side];
        }
        ++points;
      }
      if (points < 64) continue;  // too short a seam to read
      // The mosaic's step less each frame's own (at the mosaic's brightness).
      const auto own = [&](const double* f) { return (m[0] + m[1]) / (f[0] + f[1]) * (f[1] - f[0]); };
      const double step = (m[1] - m[0]) - 0.5 * (own(fi) + own(fj));
      steps.push_back(std::abs(step) / (9.0 * points));
    }
  rep.seams = int(steps.size());
  rep.seam_step_median = percentile(steps, 0.5);
  rep.seam_step_p90 = percentile(steps, 0.9);
  return rep;
}

std::string to_json(const FidelityReport& r, bool per_frame) {
  Json j;
  j["frames"] = static_cast<std::int64_t>(r.frames.size());
  j["zncc_median"] = r.zncc_median;
  j["zncc_p10"] = r.zncc_p10;
  j["sharpness_ratio_median"] = r.sharpness_median;
  j["seams"] = r.seams;
  j["seam_step_median"] = r.seam_step_median;
  j["seam_step_p90"] = r.seam_step_p90;
  if (per_frame) {
    Json& f = j["per_frame"] = Json::array();
    for (const FrameFidelity& x : r.frames)
      f.push_back({{"frame", x.frame}, {"coverage", x.coverage}, {"zncc_median", x.zncc_median},
                   {"sharpness_ratio", x.sharpness}, {"windows", x.windows}});
  }
  return dump_json(j);
}

GainReport score_gains(const std::string& sidecar, const std::vector<double>& truth) {
  const Json j = read_json_file(sidecar);
  if (!j.contains("gains")) throw std::runtime_error(sidecar + ": no gains (a mosaic without exposure-compensation)");
  GainReport r;
  std::vector<double> err;
  double reference = 0;
  for (const Json& g : j.at("gains")) {
    const std::int64_t f = g.at("frame").get<std::int64_t>();
    if (f < 0 || std::size_t(f) >= truth.size()) throw std::runtime_error(sidecar + ": frame " + std::to_string(f) + " has no truth");
    if (reference == 0) reference = truth[std::size_t(f)];  // the first frame stitched keeps its exposure
    const double expect = reference / truth[std::size_t(f)];
    for (int c = 0; c < 3; ++c) err.push_back(std::abs(g.at("gain")[c].get<double>() / expect - 1.0));
    ++r.frames;
  }
  r.error_median = percentile(err, 0.5);
  r.error_p95 = percentile(err, 0.95);
  r.error_max = err.empty() ? 0.0 : *std::max_element(err.begin(), err.end());
  return r;
}

std::string to_json(const GainReport& r) {
  Json j;
  j["gain_frames"] = r.frames;
  j["gain_error_median"] = r.error_median;
  j["gain_error_p95"] = r.error_p95;
  j["gain_error_max"] = r.error_max;
  return dump_json(j);
}

}  // namespace aeromosaic
