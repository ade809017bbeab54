#include "geometry/estimate.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include "geometry/msac.h"

namespace aeromosaic {

const char* to_string(Model model) {
  switch (model) {
    case Model::Rigid: return "rigid";
    case Model::Similarity: return "similarity";
    case Model::Affine: return "affine";
    case Model::Homography: return "homography";
  }
  return "?";
}

Model model_from_string(const char* name) {
  for (Model m : {Model::Rigid, Model::Similarity, Model::Affine, Model::Homography})
    if (std::strcmp(name, to_string(m)) == 0) return m;
  throw std::invalid_argument(std::string("unknown model '") + name +
                              "' (rigid, similarity, affine or homography)");
}

int minimal_sample_size(Model model) {
  switch (model) {
    case Model::Rigid:
    case Model::Similarity: return 2;
    case Model::Affine: return 3;
    case Model::Homography: return 4;
  }
  return 4;
}

int degrees_of_freedom(Model model) {
  switch (model) {
    case Model::Rigid: return 3;
    case Model::Similarity: return 4;
    case Model::Affine: return 6;
    case Model::Homography: return 8;
  }
  return 8;
}

void validate(const RansacOptions& o) {
  if (!(o.threshold > 0.0 && o.threshold <= 100.0))
    throw std::invalid_argument("ransac-threshold = " + std::to_string(o.threshold) +
                                " is outside (0, 100] pixels");
  if (o.max_iterations < 1 || o.max_iterations > 1000000)
    throw std::invalid_argument("RANSAC max iterations must be in [1, 1000000]");
  if (!(o.confidence > 0.0 && o.confidence < 1.0))
    throw std::invalid_argument("RANSAC confidence must be in (0, 1)");
  if (o.refine_passes < 0 || o.refine_passes > 10)
    throw std::invalid_argument("RANSAC refine passes must be in [0, 10]");
}

namespace {

constexpr double kMinSeparation = 1.0;  // pixels between sample points
// A scorer's batches: the first as large as a typical adaptive count of a
// good frame pair (16 for a similarity at 60 % inliers), growing to this.
constexpr long long kFirstBatch = 32;
constexpr long long kMaxBatch = 1024;

Eigen::Vector2d centroid(const Eigen::Vector2d* p, int n) {
  Eigen::Vector2d m = Eigen::Vector2d::Zero();
  for (int i = 0; i < n; ++i) m += p[i];
  return m / n;
}

double cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c) {
  const Eigen::Vector2d u = b - a, v = c - a;
  return u.x() * v.y() - u.y() * v.x();
}

// Rigid (no scale) or similarity by the closed-form least-squares solution
// (Umeyama 1991), exact for two points.
bool fit_similarity(const Eigen::Vector2d* s, const Eigen::Vector2d* d, int n, bool with_scale,
                    Eigen::Matrix3d& H) {
  const Eigen::Vector2d ms = centroid(s, n), md = centroid(d, n);
  // With complex numbers: a = sum(conj(s') d') / sum(|s'|^2).
  double re = 0, im = 0, ss = 0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d a = s[i] - ms, b = d[i] - md;
    re += a.x() * b.x() + a.y() * b.y();
    im += a.x() * b.y() - a.y() * b.x();
    ss += a.squaredNorm();
  }
  if (ss < kMinSeparation * kMinSeparation * 0.25) return false;
  double c, sn;
  if (with_scale) {
    c = re / ss;
    sn = im / ss;
    if (std::hypot(c, sn) < 1e-8) return false;
  } else {
    const double r = std::hypot(re, im);
    if (r < 1e-12) return false;
    c = re / r;
    sn = im / r;
  }
  H << c, -sn, 0, sn, c, 0, 0, 0, 1;
  const Eigen::Vector2d t = md - H.topLeftCorner<2, 2>() * ms;
  H(0, 2) = t.x();
  H(1, 2) = t.y();
  return true;
}

bool fit_affine(const Eigen::Vector2d* s, const Eigen::Vector2d* d, int n, Eigen::Matrix3d& H) {
  // Normal equations on centred points: [x y] A^T = [x' y'].
  const Eigen::Vector2d ms = centroid(s, n), md = centroid(d, n);
  Eigen::Matrix2d StS = Eigen::Matrix2d::Zero(), StD = Eigen::Matrix2d::Zero();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d a = s[i] - ms, b = d[i] - md;
    StS += a * a.transpose();
    StD += a * b.transpose();
  }
  const double det = StS.determinant();
  if (std::abs(det) < 1e-6 * std::max(1.0, StS.trace() * StS.trace())) return false;
  const Eigen::Matrix2d A = (StS.inverse() * StD).transpose();
  if (std::abs(A.determinant()) < 1e-8) return false;
  H.setIdentity();
  H.topLeftCorner<2, 2>() = A;
  H.topRightCorner<2, 1>() = md - A * ms;
  return true;
}

// Hartley normalisation: centroid at the origin, mean distance sqrt(2).
Eigen::Matrix3d normaliser(const Eigen::Vector2d* p, int n) {
  const Eigen::Vector2d m = centroid(p, n);
  double dist = 0;
  for (int i = 0; i < n; ++i) dist += (p[i] - m).norm();
  dist /= n;
  const double s = dist > 1e-12 ? std::sqrt(2.0) / dist : 1.0;
  Eigen::Matrix3d T;
  T << s, 0, -s * m.x(), 0, s, -s * m.y(), 0, 0, 1;
  return T;
}

bool fit_homography(const Eigen::Vector2d* s, const Eigen::Vector2d* d, int n, Eigen::Matrix3d& H) {
  const Eigen::Matrix3d Ts = normaliser(s, n), Td = normaliser(d, n);
  // Direct linear transform, accumulated as A^T A (9 x 9) and solved by its
  // smallest eigenvector: the same as the SVD of A, at a fixed cost.
  Eigen::Matrix<double, 9, 9> AtA = Eigen::Matrix<double, 9, 9>::Zero();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d a = (Ts * s[i].homogeneous()).hnormalized();
    const Eigen::Vector2d b = (Td * d[i].homogeneous()).hnormalized();
    Eigen::Matrix<double, 9, 1> r1, r2;
    r1 << -a.x(), -a.y(), -1, 0, 0, 0, b.x() * a.x(), b.x() * a.y(), b.x();
    r2 << 0, 0, 0, -a.x(), -a.y(), -1, b.y() * a.x(), b.y() * a.y(), b.y();
    AtA.noalias() += r1 * r1.transpose() + r2 * r2.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 9, 9>> eig(AtA);
  if (eig.info() != Eigen::Success) return false;
  const Eigen::Matrix<double, 9, 1> h = eig.eigenvectors().col(0);
  Eigen::Matrix3d Hn;
  Hn << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
  Eigen::Matrix3d R = Td.inverse() * Hn * Ts;
  if (!R.allFinite() || std::abs(R(2, 2)) < 1e-12) return false;
  R /= R(2, 2);
  if (std::abs(R.topLeftCorner<2, 2>().determinant()) < 1e-8) return false;
  H = R;
  return true;
}

// Rejects samples a minimal solver cannot use: coincident points, collinear
// triples, and (homography) quadrilaterals whose orientation flips.
bool degenerate(Model model, const Eigen::Vector2d* s, const Eigen::Vector2d* d) {
  const int k = minimal_sample_size(model);
  for (int i = 0; i < k; ++i)
    for (int j = i + 1; j < k; ++j)
      if ((s[i] - s[j]).squaredNorm() < kMinSeparation * kMinSeparation ||
          (d[i] - d[j]).squaredNorm() < kMinSeparation * kMinSeparation)
        return true;
  if (k < 3) return false;
  const double min_area = 2.0;  // twice the triangle area, pixels^2
  if (k == 3) return std::abs(cross(s[0], s[1], s[2])) < min_area || std::abs(cross(d[0], d[1], d[2])) < min_area;
  static const int tri[4][3] = {{0, 1, 2}, {0, 1, 3}, {0, 2, 3}, {1, 2, 3}};
  for (const auto& t : tri) {
    const double cs = cross(s[t[0]], s[t[1]], s[t[2]]), cd = cross(d[t[0]], d[t[1]], d[t[2]]);
    if (std::abs(cs) < min_area || std::abs(cd) < min_area) return true;
    if ((cs > 0) != (cd > 0)) return true;  // a homography of a plane keeps orientation
  }
  return false;
}

// Squared errors of correspondences [begin, end) under H, into e. With
// `affine` H's last row is 0 0 1 (every model but the homography), and the
// error needs no division.
void squared_errors(bool affine, const Eigen::Matrix3d& H, const Eigen::Vector2d* src, const Eigen::Vector2d* dst,
                    int begin, int end, double* e) {
  double h[9];
  for (int i = 0; i < 9; ++i) h[i] = H(i / 3, i % 3);
  // One loop per case, so that each is a loop without a branch.
  if (affine) {
    for (int i = begin; i < end; ++i)
      e[i - begin] = msac::squared_error(h, true, src[i].x(), src[i].y(), dst[i].x(), dst[i].y());
  } else {
    for (int i = begin; i < end; ++i)
      e[i - begin] = msac::squared_error(h, false, src[i].x(), src[i].y(), dst[i].x(), dst[i].y());
  }
}

// MSAC score of H (each error, truncated at t2, summed in input order) and
// its inliers, in blocks: the errors of a block first, a loop the compiler
// vectorises, then their sum. Stops, with a score of at least `stop`, once
// the sum reaches `stop`. `errors`, when given, gets every error (n).
double truncated_score(bool affine, const Eigen::Matrix3d& H, const Eigen::Vector2d* src, const Eigen::Vector2d* dst,
                       int n, double t2, double stop, int& inliers, double* errors = nullptr) {
  constexpr int kBlock = 64;
  double block[kBlock];
  double score = 0;
  inliers = 0;
  for (int begin = 0; begin < n; begin += kBlock) {
    const int end = std::min(n, begin + kBlock);
    double* e = errors ? errors + begin : block;
    squared_errors(affine, H, src, dst, begin, end, e);
    for (int j = 0; j < end - begin; ++j) {
      score += msac::truncated(e[j], t2);
      inliers += e[j] < t2;
    }
    if (score >= stop) break;
  }
  return score;
}

}  // namespace

bool fit_model(Model model, const Eigen::Vector2d* src, const Eigen::Vector2d* dst, int n,
               Eigen::Matrix3d& H) {
  if (n < minimal_sample_size(model)) return false;
  switch (model) {
    case Model::Rigid: return fit_similarity(src, dst, n, false, H);
    case Model::Similarity: return fit_similarity(src, dst, n, true, H);
    case Model::Affine: return fit_affine(src, dst, n, H);
    case Model::Homography: return fit_homography(src, dst, n, H);
  }
  return false;
}

RansacEstimator::RansacEstimator(const RansacOptions& options) : options_(options) {
  validate(options_);
}

RansacEstimator::RansacEstimator(const RansacOptions& options, std::unique_ptr<HypothesisScorer> scorer)
    : options_(options), scorer_(std::move(scorer)) {
  validate(options_);
}

RansacEstimator::~RansacEstimator() = default;
RansacEstimator::RansacEstimator(RansacEstimator&&) noexcept = default;
RansacEstimator& RansacEstimator::operator=(RansacEstimator&&) noexcept = default;

bool RansacEstimator::estimate(const std::vector<Eigen::Vector2d>& src,
                               const std::vector<Eigen::Vector2d>& dst, RansacResult& r) {
  if (src.size() != dst.size()) throw std::invalid_argument("RANSAC: src and dst differ in size");
  const int n = static_cast<int>(src.size());
  const int k = minimal_sample_size(options_.model);
  r.ok = false;
  r.H.setIdentity();
  r.inliers.assign(src.size(), 0);
  r.n_inliers = 0;
  r.score = std::numeric_limits<double>::infinity();
  r.rms = 0;
  r.iterations = 0;
  if (n < k) return false;

  rng_.seed(options_.seed);
  const bool affine = options_.model != Model::Homography;
  const double t2 = options_.threshold * options_.threshold;
  const double log_fail = std::log(1.0 - options_.confidence);
  long long needed = options_.max_iterations;
  Eigen::Vector2d s[4], d[4];
  Eigen::Matrix3d H;
  int best_inliers = 0;
  sample_.resize(k);

  // Iterations in batches: drawn and fitted first (the draws do not depend
  // on the scores, so the samples are those of one at a time), then scored
  // (here, one by one; or by the scorer, the whole batch at once) and taken
  // in order, as many as the adaptive count allows. Alone the estimator
  // scores each as it is drawn, so a hypothesis can stop at the best
  // score so far.
  if (scorer_) scorer_->set_points(src.data(), dst.data(), n);
  long long batch = kFirstBatch;
  for (long long it = 0; it < needed;) {
    const long long size = scorer_ ? std::min(needed - it, batch) : 1;
    batch_.clear();
    batch_valid_.assign(static_cast<std::size_t>(size), 0);
    for (long long b = 0; b < size; ++b) {
      // Draw k distinct indices.
      for (int j = 0; j < k; ++j) {
        int idx;
        bool again;
        do {
          idx = static_cast<int>(rng_() % static_cast<std::uint64_t>(n));
          again = std::find(sample_.begin(), sample_.begin() + j, idx) != sample_.begin() + j;
        } while (again);
        sample_[j] = idx;
        s[j] = src[idx];
        d[j] = dst[idx];
      }
      if (degenerate(options_.model, s, d) || !fit_model(options_.model, s, d, k, H)) continue;
      batch_valid_[static_cast<std::size_t>(b)] = 1;
      batch_.push_back(H);
    }
    if (scorer_ && !batch_.empty()) {
      batch_scores_.resize(batch_.size());
      batch_inliers_.resize(batch_.size());
      scorer_->score(batch_.data(), static_cast<int>(batch_.size()), affine, t2, batch_scores_.data(),
                     batch_inliers_.data());
    }
    std::size_t fitted = 0;
    for (long long b = 0; b < size && it < needed; ++b, ++it) {
      ++r.iterations;
      if (!batch_valid_[static_cast<std::size_t>(b)]) continue;
      const std::size_t h = fitted++;
      int inl = 0;
      double score;
      if (scorer_) {
        score = batch_scores_[h];
        inl = batch_inliers_[h];
      } else {
        // A hypothesis that reaches the best score so far cannot win.
        score = truncated_score(affine, batch_[h], src.data(), dst.data(), n, t2, r.score, inl);
      }
      if (score < r.score) {
        r.score = score;
        r.H = batch_[h];
        best_inliers = inl;
        const double w = static_cast<double>(inl) / n;
        const double p_good = std::pow(w, k);
        if (p_good >= 1.0 - 1e-12) {
          needed = std::min<long long>(needed, it + 1);
        } else if (p_good > 0) {
          const double est = log_fail / std::log(1.0 - p_good);
          needed = std::min<long long>(options_.max_iterations,
                                       static_cast<long long>(std::ceil(std::max(est, 1.0))));
        }
      }
    }
    // Batches grow while the adaptive count still asks for more.
    batch = std::min<long long>(batch * 4, kMaxBatch);
  }
  if (best_inliers < k) return false;

  // Refit on the inliers, re-selecting them after each pass; a refit is kept
  // only when it lowers the truncated error. The errors of the model kept
  // select its inliers.
  errors_.resize(src.size());
  refit_errors_.resize(src.size());
  double sum = 0;
  auto collect = [&](const std::vector<double>& e) {
    in_src_.clear();
    in_dst_.clear();
    mask_.assign(src.size(), 0);
    sum = 0;
    for (int i = 0; i < n; ++i)
      if (e[i] < t2) {
        mask_[i] = 1;
        in_src_.push_back(src[i]);
        in_dst_.push_back(dst[i]);
        sum += e[i];
      }
  };
  const double unbounded = std::numeric_limits<double>::infinity();
  int inl = 0;
  Eigen::Matrix3d best = r.H;
  double score = truncated_score(affine, best, src.data(), dst.data(), n, t2, unbounded, inl, errors_.data());
  collect(errors_);
  for (int pass = 0; pass < options_.refine_passes; ++pass) {
    Eigen::Matrix3d refit;
    if (!fit_model(options_.model, in_src_.data(), in_dst_.data(), static_cast<int>(in_src_.size()), refit))
      break;
    const double refit_score =
        truncated_score(affine, refit, src.data(), dst.data(), n, t2, unbounded, inl, refit_errors_.data());
    if (!(refit_score <= score)) break;
    best = refit;
    score = refit_score;
    std::swap(errors_, refit_errors_);
    collect(errors_);
  }
  r.H = best;
  r.inliers = mask_;
  r.n_inliers = static_cast<int>(in_src_.size());
  r.score = score;
  r.rms = r.n_inliers > 0 ? std::sqrt(sum / r.n_inliers) : 0.0;
  r.ok = r.n_inliers >= k;
  return r.ok;
}

double corner_error(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B, int w, int h) {
  const double cx[4] = {0, double(w), double(w), 0}, cy[4] = {0, 0, double(h), double(h)};
  double sum = 0;
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d a = A * Eigen::Vector3d(cx[i], cy[i], 1), b = B * Eigen::Vector3d(cx[i], cy[i], 1);
    sum += (a.hnormalized() - b.hnormalized()).norm();
  }
  return sum / 4;
}

}  // namespace aeromosaic
