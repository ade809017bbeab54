#include "sim/metrics.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "sim/flight.h"
#include "io/json.h"

namespace aeromosaic {

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = p * double(v.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(v.size() - 1, lo + 1);
  return v[lo] + (pos - double(lo)) * (v[hi] - v[lo]);
}

AccuracyReport evaluate(const std::vector<TrajectoryRecord>& records, const std::vector<Eigen::Matrix3d>& truth,
                        int w, int h) {
  AccuracyReport r;
  std::vector<double> local;
  std::map<int, std::int64_t> first;      // segment -> its first frame
  std::map<int, double> path;             // segment -> path length so far
  std::map<int, Eigen::Vector2d> last_c;  // segment -> last frame centre (segment px)
  std::map<int, double> final_drift, final_percent;
  const Eigen::Vector3d centre(w / 2.0, h / 2.0, 1.0);
  for (const TrajectoryRecord& t : records) {
    ++r.frames;
    if (t.frame < 0 || static_cast<std::size_t>(t.frame) >= truth.size()) continue;
    if (t.status == FrameStatus::Lost || !t.H_ref || !t.H_world) continue;
    ++r.registered;
    if (t.status == FrameStatus::NewSegment) {
      first[t.segment] = t.frame;
      path[t.segment] = 0;
      last_c.erase(t.segment);
      continue;
    }
    if (!first.count(t.segment) || t.ref < 0 || static_cast<std::size_t>(t.ref) >= truth.size()) continue;
    const Eigen::Matrix3d& G = truth[static_cast<std::size_t>(t.frame)];
    const Eigen::Matrix3d true_ref = truth[static_cast<std::size_t>(t.ref)].inverse() * G;
    local.push_back(corner_error(from_row_major(*t.H_ref), true_ref, w, h));
    const Eigen::Matrix3d true_world = truth[static_cast<std::size_t>(first[t.segment])].inverse() * G;
    const Eigen::Vector2d c = (true_world * centre).hnormalized();
    const auto lc = last_c.find(t.segment);
    path[t.segment] += lc == last_c.end() ? (c - Eigen::Vector2d(w / 2.0, h / 2.0)).norm() : (c - lc->second).norm();
    last_c[t.segment] = c;
    const double drift = corner_error(from_row_major(*t.H_world), true_world, w, h);
    r.drift_max = std::max(r.drift_max, drift);
    final_drift[t.segment] = drift;
    if (path[t.segment] > 1e-9) {
      final_percent[t.segment] = 100.0 * drift / path[t.segment];
      // Drift in % of a path of less than a frame height is not meaningful.
      if (path[t.segment] >= h) r.drift_max_percent = std::max(r.drift_max_percent, final_percent[t.segment]);
    }
  }
  r.segments = static_cast<int>(first.size());
  r.registered_fraction = r.frames ? double(r.registered) / r.frames : 0.0;
  r.local_median = percentile(local, 0.5);
  r.local_p95 = percentile(local, 0.95);
  r.local_max = local.empty() ? 0.0 : *std::max_element(local.begin(), local.end());
  // The final figures are those of the longest segment.
  double longest = -1;
  for (const auto& [seg, len] : path) {
    if (len > longest) {
      longest = len;
      r.path_length = len;
      r.drift_final = final_drift.count(seg) ? final_drift[seg] : 0.0;
      r.drift_final_percent = final_percent.count(seg) ? final_percent[seg] : 0.0;
    }
  }
  return r;
}

std::string to_json(const AccuracyReport& r) {
  Json j;
  j["frames"] = r.frames;
  j["registered"] = r.registered;
  j["registered_fraction"] = r.registered_fraction;
  j["segments"] = r.segments;
  j["local_median_px"] = r.local_median;
  j["local_p95_px"] = r.local_p95;
  j["local_max_px"] = r.local_max;
  j["drift_final_px"] = r.drift_final;
  j["drift_max_px"] = r.drift_max;
  j["drift_final_percent"] = r.drift_final_percent;
  j["drift_max_percent"] = r.drift_max_percent;
  j["path_length_px"] = r.path_length;
  return dump_json(j);
}

ConsistencyReport consistency(const std::vector<TrajectoryRecord>& records) {
  ConsistencyReport c;
  std::vector<double> rms, inl;
  std::vector<int> segs;
  for (const TrajectoryRecord& t : records) {
    ++c.frames;
    c.keyframes += t.keyframe;
    if (t.status == FrameStatus::Lost) continue;
    ++c.registered;
    if (t.status == FrameStatus::NewSegment) {
      ++c.segments;
      continue;
    }
    rms.push_back(t.rms);
    inl.push_back(t.inliers);
  }
  c.registered_fraction = c.frames ? double(c.registered) / c.frames : 0.0;
  c.rms_median = percentile(rms, 0.5);
  c.rms_p95 = percentile(rms, 0.95);
  c.inliers_median = percentile(inl, 0.5);
  return c;
}

std::string to_json(const ConsistencyReport& c) {
  Json j;
  j["frames"] = c.frames;
  j["registered"] = c.registered;
  j["registered_fraction"] = c.registered_fraction;
  j["segments"] = c.segments;
  j["keyframes"] = c.keyframes;
  j["inlier_rms_median_px"] = c.rms_median;
  j["inlier_rms_p95_px"] = c.rms_p95;
  j["inliers_median"] = c.inliers_median;
  return dump_json(j);
}

MatchQuality match_quality(const std::vector<Eigen::Vector2d>& q, const std::vector<Eigen::Vector2d>& t,
                           const Eigen::Matrix3d& T, double tolerance) {
  MatchQuality m;
  m.matches = static_cast<int>(q.size());
  for (std::size_t i = 0; i < q.size() && i < t.size(); ++i)
    if (((T * q[i].homogeneous()).hnormalized() - t[i]).norm() <= tolerance) ++m.correct;
  m.precision = m.matches ? double(m.correct) / m.matches : 0.0;
  return m;
}

}  // namespace aeromosaic
