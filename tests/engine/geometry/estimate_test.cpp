#include "geometry/estimate.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "core/backend.h"
#include "sim/flight.h"
#include "geometry/msac.h"
#include "test_util.h"
#include "gpu.h"

namespace aeromosaic {
namespace {

Eigen::Matrix3d truth_for(Model m) {
  const double a = 0.3, s = m == Model::Rigid ? 1.0 : 1.15;
  Eigen::Matrix3d H;
  H << s * std::cos(a), -s * std::sin(a), 40, s * std::sin(a), s * std::cos(a), -25, 0, 0, 1;
  if (m == Model::Affine || m == Model::Homography) {
    H(0, 1) += 0.08;
    H(1, 0) -= 0.05;
  }
  if (m == Model::Homography) {
    H(2, 0) = 2e-4;
    H(2, 1) = -1e-4;
  }
  return H;
}

struct Data {
  std::vector<Eigen::Vector2d> src, dst;
  std::vector<int> truth_inlier;
};

Data make_data(const Eigen::Matrix3d& H, int n, double outlier_fraction, double noise, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(0, 1280), uy(0, 720);
  std::normal_distribution<double> nz(0, noise);
  Data d;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d p(ux(rng), uy(rng));
    const bool outlier = i < outlier_fraction * n;
    Eigen::Vector2d q = outlier ? Eigen::Vector2d(ux(rng), uy(rng)) : apply(H, p);
    q += Eigen::Vector2d(nz(rng), nz(rng));
    d.src.push_back(p);
    d.dst.push_back(q);
    d.truth_inlier.push_back(!outlier);
  }
  return d;
}

class RansacModels : public ::testing::TestWithParam<Model> {};

TEST_P(RansacModels, RecoversKnownTransformWithHalfOutliersToSubPixel) {
  const Model m = GetParam();
  const Eigen::Matrix3d H = truth_for(m);
  const Data d = make_data(H, 400, 0.5, 0.5, 42);
  RansacOptions o;
  o.model = m;
  o.threshold = 2.0;
  RansacEstimator est(o);
  RansacResult r;
  ASSERT_TRUE(est.estimate(d.src, d.dst, r));
  const double err = corner_error(r.H, H, 1280, 720);
  EXPECT_LT(err, 1.0) << to_string(m) << " corner error " << err << " px";
  EXPECT_GT(r.n_inliers, 170);
  int wrong = 0;
  for (std::size_t i = 0; i < d.src.size(); ++i) wrong += r.inliers[i] != d.truth_inlier[i];
  EXPECT_LT(wrong, 20);
  EXPECT_LT(r.iterations, o.max_iterations) << "adaptive count stops early";
}

INSTANTIATE_TEST_SUITE_P(All, RansacModels,
                         ::testing::Values(Model::Rigid, Model::Similarity, Model::Affine, Model::Homography),
                         [](const auto& info) { return std::string(to_string(info.param)); });

TEST(Ransac, SameSeedSameAnswerOtherSeedStillRight) {
  const Eigen::Matrix3d H = truth_for(Model::Homography);
  const Data d = make_data(H, 300, 0.5, 0.3, 3);
  RansacOptions o;
  o.model = Model::Homography;
  RansacResult a, b, c;
  RansacEstimator(o).estimate(d.src, d.dst, a);
  RansacEstimator(o).estimate(d.src, d.dst, b);
  EXPECT_EQ(a.H, b.H);
  EXPECT_EQ(a.inliers, b.inliers);
  o.seed = 99;
  RansacEstimator(o).estimate(d.src, d.dst, c);
  EXPECT_LT(corner_error(c.H, H, 1280, 720), 1.0);
}

TEST(Ransac, DegenerateAndTooFewPointsFailCleanly) {
  RansacOptions o;
  o.model = Model::Homography;
  RansacEstimator est(o);
  RansacResult r;
  std::vector<Eigen::Vector2d> s, d;
  EXPECT_FALSE(est.estimate(s, d, r));
  for (int i = 0; i < 50; ++i) {  // all on one line: no homography
    s.emplace_back(i * 10.0, i * 5.0);
    d.emplace_back(i * 10.0 + 3, i * 5.0 - 2);
  }
  EXPECT_FALSE(est.estimate(s, d, r));
  EXPECT_FALSE(r.ok);
  std::vector<Eigen::Vector2d> same(20, Eigen::Vector2d(5, 5));  // coincident
  o.model = Model::Similarity;
  EXPECT_FALSE(RansacEstimator(o).estimate(same, same, r));
}

TEST(Ransac, RigidModelHasNoScale) {
  Eigen::Matrix3d S = truth_for(Model::Similarity);  // scale 1.15
  const Data d = make_data(S, 200, 0.0, 0.1, 5);
  RansacOptions o;
  o.model = Model::Rigid;
  o.threshold = 100;
  RansacResult r;
  ASSERT_TRUE(RansacEstimator(o).estimate(d.src, d.dst, r));
  const double det = r.H.topLeftCorner<2, 2>().determinant();
  EXPECT_NEAR(det, 1.0, 1e-9);
}

// A scorer that does the host's arithmetic (msac.h) the plain way, one
// hypothesis after another: what any scorer must return.
class ReferenceScorer final : public HypothesisScorer {
 public:
  // `batches`, when given, counts the score() calls.
  explicit ReferenceScorer(int* batches = nullptr) : batches_(batches) {}
  void set_points(const Eigen::Vector2d* src, const Eigen::Vector2d* dst, int n) override {
    src_.assign(src, src + n);
    dst_.assign(dst, dst + n);
  }
  void score(const Eigen::Matrix3d* hypotheses, int k, bool affine, double t2, double* scores,
             int* inliers) override {
    for (int h = 0; h < k; ++h) {
      double m[9];
      for (int i = 0; i < 9; ++i) m[i] = hypotheses[h](i / 3, i % 3);
      scores[h] = 0;
      inliers[h] = 0;
      for (std::size_t i = 0; i < src_.size(); ++i) {
        const double e = msac::squared_error(m, affine, src_[i].x(), src_[i].y(), dst_[i].x(), dst_[i].y());
        scores[h] += msac::truncated(e, t2);
        inliers[h] += e < t2;
      }
    }
    if (batches_) ++*batches_;
  }

 private:
  int* batches_;
  std::vector<Eigen::Vector2d> src_, dst_;
};

// RANSAC of `model` on n correspondences, a fraction `outliers` of them
// random, alone and with `scorer`: the same result.
void expect_scorer_agrees(Model model, double outliers, int n, std::uint64_t seed,
                          std::unique_ptr<HypothesisScorer> scorer) {
  const Data d = make_data(truth_for(model), n, outliers, 0.5, seed);
  RansacOptions o;
  o.model = model;
  RansacResult a, b;
  RansacEstimator(o).estimate(d.src, d.dst, a);
  RansacEstimator(o, std::move(scorer)).estimate(d.src, d.dst, b);
  const std::string what = std::string(to_string(model)) + ", " + std::to_string(outliers) + " outliers";
  EXPECT_EQ(a.ok, b.ok) << what;
  EXPECT_EQ(a.H, b.H) << what;
  EXPECT_EQ(a.inliers, b.inliers) << what;
  EXPECT_EQ(a.iterations, b.iterations) << what;
  EXPECT_EQ(a.score, b.score) << what;
}

// Every model, a few outlier rates: few iterations (one batch) and many
// (batches growing), and data without a model.
std::vector<std::pair<Model, double>> scorer_cases() {
  std::vector<std::pair<Model, double>> c;
  for (Model m : {Model::Rigid, Model::Similarity, Model::Affine, Model::Homography})
    for (double outliers : {0.1, 0.5, 0.8}) c.emplace_back(m, outliers);
  return c;
}

// Hypotheses drawn in batches for a scorer give the result of one at a time.
TEST(Ransac, BatchesForAScorerGiveTheResultOfOneAtATime) {
  int most_batches = 0;
  for (const auto& [model, outliers] : scorer_cases()) {
    int batches = 0;
    expect_scorer_agrees(model, outliers, 500, 7, std::make_unique<ReferenceScorer>(&batches));
    most_batches = std::max(most_batches, batches);
  }
  EXPECT_GE(most_batches, 3) << "some case ran past the first batches";
}

// The CUDA scorer gives the host's scores to the last bit, so RANSAC on it
// finds the host's result exactly, and a homography that sends points
// behind the camera scores them at the threshold.
GPU_TEST(CudaRansac, DeviceScoringGivesTheHostsResult) {
  for (const auto& [model, outliers] : scorer_cases())
    expect_scorer_agrees(model, outliers, 1500, 11, make_cuda_hypothesis_scorer());
  const Data d = make_data(truth_for(Model::Homography), 333, 0.3, 0.5, 13);
  std::vector<Eigen::Matrix3d> h(40, truth_for(Model::Homography));
  for (std::size_t i = 0; i < h.size(); ++i) h[i](2, 0) = -0.004 + 0.0002 * double(i);  // the horizon crosses the frame
  std::vector<double> want(h.size()), got(h.size());
  std::vector<int> want_in(h.size()), got_in(h.size());
  ReferenceScorer reference;
  reference.set_points(d.src.data(), d.dst.data(), int(d.src.size()));
  reference.score(h.data(), int(h.size()), false, 9.0, want.data(), want_in.data());
  auto cuda = make_cuda_hypothesis_scorer();
  cuda->set_points(d.src.data(), d.dst.data(), int(d.src.size()));
  cuda->score(h.data(), int(h.size()), false, 9.0, got.data(), got_in.data());
  EXPECT_EQ(got, want);
  EXPECT_EQ(got_in, want_in);
}

TEST(Ransac, OptionsAreValidated) {
  RansacOptions o;
  o.threshold = 0;
  EXPECT_THROW(RansacEstimator{o}, std::invalid_argument);
  EXPECT_EQ(model_from_string("affine"), Model::Affine);
  EXPECT_THROW(model_from_string("projective"), std::invalid_argument);
}

}  // namespace
}  // namespace aeromosaic
