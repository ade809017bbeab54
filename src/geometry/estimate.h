// Robust estimation of the frame-to-reference transform: RANSAC with minimal
// solvers, degenerate-sample rejection, an adaptive iteration count and a
// least-squares refit on the inliers.
#pragma once

#include <cstdint>
#include <memory>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace aeromosaic {

enum class Model {
  Rigid,       // rotation + translation (3 dof), the seed paper's model
  Similarity,  // rotation, uniform scale, translation (4 dof)
  Affine,      // 6 dof
  Homography,  // 8 dof, planar scene under any camera tilt
};

const char* to_string(Model model);
// Parses "rigid", "similarity", "affine" or "homography"; throws std::invalid_argument.
Model model_from_string(const char* name);
// Correspondences a minimal sample needs: 2, 2, 3, 4.
int minimal_sample_size(Model model);
// Free parameters of the transform: 3, 4, 6, 8.
int degrees_of_freedom(Model model);

// Mean distance between the frame corners mapped by A and by B, pixels.
double corner_error(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B, int width, int height);

struct RansacOptions {
  Model model = Model::Similarity;
  double threshold = 3.0;     // inlier reprojection distance, pixels (0, 100]
  int max_iterations = 2000;  // hard cap on hypotheses, [1, 1e6]
  double confidence = 0.999;  // of having drawn one all-inlier sample, (0, 1)
  std::uint64_t seed = 0x5eedULL;  // the same seed and input give the same answer
  int refine_passes = 2;      // least-squares refits on the inliers, [0, 10]
};

void validate(const RansacOptions& options);

struct RansacResult {
  bool ok = false;
  Eigen::Matrix3d H = Eigen::Matrix3d::Identity();  // maps src points onto dst points
  std::vector<std::uint8_t> inliers;                // 1 per inlier correspondence
  int n_inliers = 0;
  double score = 0.0;     // truncated squared error (MSAC), lower is better
  double rms = 0.0;       // RMS reprojection error of the inliers, pixels
  int iterations = 0;     // hypotheses drawn
};

// Scores RANSAC hypotheses elsewhere (the CUDA backend: every hypothesis of
// a batch at once). For each hypothesis, what the estimator computes itself
// when it has none: the squared error of each correspondence, truncated at
// t2 and summed in input order (MSAC), and the number under t2; the same
// arithmetic, so the same numbers, and RANSAC makes the same choices.
class HypothesisScorer {
 public:
  virtual ~HypothesisScorer() = default;
  // The correspondences the next score() calls are on.
  virtual void set_points(const Eigen::Vector2d* src, const Eigen::Vector2d* dst, int n) = 0;
  // Scores of hypotheses[0, k); `affine`: every last row is 0 0 1 (every
  // model but the homography).
  virtual void score(const Eigen::Matrix3d* hypotheses, int k, bool affine, double t2, double* scores,
                     int* inliers) = 0;
};

// The CUDA device's scorer. Throws std::runtime_error where CUDA is not
// available (see cuda_available() in backend.h).
std::unique_ptr<HypothesisScorer> make_cuda_hypothesis_scorer();

class RansacEstimator {
 public:
  explicit RansacEstimator(const RansacOptions& options = {});
  // With a scorer, hypotheses are drawn in batches and scored by it; the
  // result is the one this estimator finds alone (the same samples in the
  // same order, the same scores), only the scoring runs elsewhere.
  RansacEstimator(const RansacOptions& options, std::unique_ptr<HypothesisScorer> scorer);
  ~RansacEstimator();
  RansacEstimator(RansacEstimator&&) noexcept;
  RansacEstimator& operator=(RansacEstimator&&) noexcept;
  const RansacOptions& options() const { return options_; }

  // Estimates the model mapping src[i] to dst[i]. Returns false (result.ok =
  // false) when there are too few correspondences or no hypothesis is valid.
  // The random generator is reseeded per call: results depend only on input.
  bool estimate(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst,
                RansacResult& result);

 private:
  RansacOptions options_;
  std::unique_ptr<HypothesisScorer> scorer_;
  std::mt19937_64 rng_;
  std::vector<Eigen::Matrix3d> batch_;  // a batch's hypotheses
  std::vector<char> batch_valid_;       // per iteration of the batch: a hypothesis was fitted
  std::vector<double> batch_scores_;
  std::vector<int> batch_inliers_;
  std::vector<int> sample_;
  std::vector<Eigen::Vector2d> in_src_, in_dst_;
  std::vector<std::uint8_t> mask_;
  std::vector<double> errors_, refit_errors_;
};

// Solves the model exactly from a minimal sample or, with more points, in the
// least-squares sense. Returns false for a degenerate configuration.
bool fit_model(Model model, const Eigen::Vector2d* src, const Eigen::Vector2d* dst, int n,
               Eigen::Matrix3d& H);

// Maps p by H (homogeneous division).
inline Eigen::Vector2d apply(const Eigen::Matrix3d& H, const Eigen::Vector2d& p) {
  const Eigen::Vector3d q = H * p.homogeneous();
  return q.hnormalized();
}

}  // namespace aeromosaic
