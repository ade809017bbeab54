// Accuracy against ground truth: local registration error, global drift,
// registered fraction, and matcher precision/recall.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "io/trajectory.h"

namespace aeromosaic {

// The p-quantile (0..1) of `v`, linear between neighbours; 0 when empty.
double percentile(std::vector<double> v, double p);

struct AccuracyReport {
  int frames = 0;
  int registered = 0;            // frames with status ok or new-segment
  int segments = 0;
  double registered_fraction = 0;
  // Local: mean corner distance between the estimated H_ref and the true
  // frame -> reference transform, pixels.
  double local_median = 0, local_p95 = 0, local_max = 0;
  // Global: corner distance between H_world and the true frame -> segment
  // start transform, pixels, and in % of the path length flown so far.
  double drift_final = 0, drift_max = 0;
  double drift_final_percent = 0, drift_max_percent = 0;
  double path_length = 0;        // px of the segment's first keyframe, longest segment
};

// `truth[i]`: frame i px -> map px. Records carry frame indices into truth.
AccuracyReport evaluate(const std::vector<TrajectoryRecord>& records, const std::vector<Eigen::Matrix3d>& truth,
                        int width, int height);

std::string to_json(const AccuracyReport& r);

// Without ground truth (real flights): how much registered and how tightly.
struct ConsistencyReport {
  int frames = 0, registered = 0, segments = 0, keyframes = 0;
  double registered_fraction = 0;
  double rms_median = 0, rms_p95 = 0;  // inlier RMS reprojection error of registered frames, px
  double inliers_median = 0;
};
ConsistencyReport consistency(const std::vector<TrajectoryRecord>& records);
std::string to_json(const ConsistencyReport& r);

// Of the matches (query point q_i, train point t_i), the share the true
// transform query px -> train px puts within `tolerance` px (precision), and
// the number of such correct matches.
struct MatchQuality {
  int matches = 0;
  int correct = 0;
  double precision = 0;
};
MatchQuality match_quality(const std::vector<Eigen::Vector2d>& query_pts, const std::vector<Eigen::Vector2d>& train_pts,
                           const Eigen::Matrix3d& truth_query_to_train, double tolerance = 3.0);

}  // namespace aeromosaic
