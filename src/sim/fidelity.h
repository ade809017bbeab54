// How faithful a written mosaic is to the frames it was made from: the
// mosaic warped back into every source frame (by the trajectory and the
// sidecar: mosaic px = (H_world * frame px + segments[s].offset) * scale),
// compared there with the frame itself, and the brightness step where
// frames meet. No ground truth needed: it scores real flights as well as
// rendered ones.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "io/trajectory.h"

namespace aeromosaic {

struct FidelityOptions {
  int window = 64;         // ZNCC windows, frame px (a grid of them)
  double min_coverage = 0.5;  // a frame counts where the mosaic covers at least this share of it
  // The frames' radial vignetting k (1 + k r^2, r = 1 at the corners; the
  // renderer's truth), taken out of them before they are compared.
  double vignetting = 0.0;
};

struct FrameFidelity {
  std::int64_t frame = 0;
  double coverage = 0;      // share of the frame the mosaic covers
  double zncc_median = 0;   // zero-normalised cross-correlation of the windows, median
  // Variance of the Laplacian over the variance (so exposure does not
  // count), the mosaic's over the frame's after the same two resamplings
  // (into the mosaic's grid and back), so a mosaic that is the frame scores 1.
  double sharpness = 0;
  int windows = 0;
};

struct FidelityReport {
  std::vector<FrameFidelity> frames;
  double zncc_median = 0;       // over every window of every frame
  double zncc_p10 = 0;
  double sharpness_median = 0;  // over the frames
  // Where two frames meet (the line half-way between their centres, where
  // no other frame's centre is nearer): the step in the mosaic's mean grey
  // level between two strips along it, 12 to 20 px to either side, less the
  // step each of the two frames has there itself (scaled to the mosaic's
  // brightness), so the ground's own texture does not count; the mean of
  // the two frames' readings, median and p90 over the pairs, grey levels.
  double seam_step_median = 0, seam_step_p90 = 0;
  int seams = 0;
};

// Frame px -> written-mosaic px of every registered record of `records`,
// by the sidecar's segment offsets and scale (read from `sidecar`, the
// mosaic's JSON). Frames of segments the sidecar lacks are left out.
struct PlacedFrame {
  std::int64_t frame;
  Eigen::Matrix3d to_mosaic;
};
std::vector<PlacedFrame> place_frames(const std::vector<TrajectoryRecord>& records, const std::string& sidecar);

// `mosaic`: the written mosaic, BGRA (alpha 0 where uncovered); `load`
// gives a frame's BGR pixels by index (empty: skipped).
FidelityReport fidelity(const cv::Mat& mosaic, const std::vector<PlacedFrame>& frames,
                        const std::function<cv::Mat(std::int64_t)>& load, const FidelityOptions& options = {});

std::string to_json(const FidelityReport& r, bool per_frame = false);

// Estimated gains (the sidecar's "gains") against the renderer's exposure
// truth (exposure.csv): a frame's estimate should be the first stitched
// frame's exposure over its own. Per channel, |estimate / truth - 1|.
struct GainReport {
  int frames = 0;
  double error_median = 0, error_p95 = 0, error_max = 0;  // relative
};
GainReport score_gains(const std::string& sidecar, const std::vector<double>& true_exposure);
std::string to_json(const GainReport& r);

}  // namespace aeromosaic
