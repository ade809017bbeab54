// aeromosaic-bench: the seed paper's table on this machine, every row in the
// same run over the same rendered flights, plus its Fig. 7 experiment
// (matches and time against the number of hash tables) and matcher
// precision/recall against ground truth.
//
//   aeromosaic-bench [--frames N] [--quick] [--csv FILE] [--plots DIR]
//
// Rows: OpenCV ORB + cv::BFMatcher kNN ratio test (the paper's OpenCV
// baseline), OpenCV ORB + cv::FlannBasedMatcher (LSH index), our ORB + CPU
// brute force, our ORB + CPU hash tables; each inside the same keyframe
// tracker and RANSAC, so the rows differ only in extraction and matching.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/features2d.hpp>
#include <opencv2/flann.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/files.h"
#include "bench_util.h"
#include "mosaic/canvas.h"
#include "sim/flight.h"
#include "matching/matcher.h"
#include "sim/metrics.h"
#include "features/orb.h"
#include "tracking/tracker.h"
#include "io/trajectory.h"

using namespace aeromosaic;

namespace {

// OpenCV's matchers behind our Matcher interface: kNN (k = 2) with Lowe's
// ratio test, as a user of OpenCV would match ORB descriptors.
class OpenCvKnnMatcher final : public Matcher {
 public:
  OpenCvKnnMatcher(cv::Ptr<cv::DescriptorMatcher> m, float ratio) : m_(std::move(m)), ratio_(ratio) {}
  void train(DescriptorView t) override {
    train_ = cv::Mat(static_cast<int>(t.count), 32, CV_8UC1, const_cast<std::uint8_t*>(t.bytes())).clone();
    m_->clear();
    if (!train_.empty()) {
      m_->add(std::vector<cv::Mat>{train_});
      m_->train();
    }
  }
  void match(DescriptorView q, std::vector<Match>& out) override {
    out.clear();
    if (train_.empty() || q.count == 0) return;
    const cv::Mat qm(static_cast<int>(q.count), 32, CV_8UC1, const_cast<std::uint8_t*>(q.bytes()));
    knn_.clear();
    m_->knnMatch(qm, knn_, 2);
    for (const auto& k : knn_) {
      if (k.empty()) continue;
      if (k.size() >= 2 && !(k[0].distance < ratio_ * k[1].distance)) continue;
      out.push_back(Match{k[0].queryIdx, k[0].trainIdx, static_cast<std::int32_t>(k[0].distance)});
    }
  }
  std::size_t train_size() const override { return static_cast<std::size_t>(train_.rows); }
  MatcherKind kind() const override { return MatcherKind::BruteForce; }
  Backend backend() const override { return Backend::Cpu; }

 private:
  cv::Ptr<cv::DescriptorMatcher> m_;
  float ratio_;
  cv::Mat train_;
  std::vector<std::vector<cv::DMatch>> knn_;
};

// Plain cv::ORB, as OpenCV users run it.
class OpenCvOrb final : public FeatureExtractor {
 public:
  explicit OpenCvOrb(int n) : orb_(cv::ORB::create(n)) {}
  Backend backend() const override { return Backend::Cpu; }
  void extract(const GrayView& g, Features& out) override {
    const cv::Mat m(g.height, g.width, CV_8UC1, const_cast<std::uint8_t*>(g.data), g.stride);
    kp_.clear();
    orb_->detectAndCompute(m, cv::noArray(), kp_, desc_);
    out.width = g.width;
    out.height = g.height;
    out.resize(kp_.size());
    for (std::size_t i = 0; i < kp_.size(); ++i) {
      out.keypoints[i] = Keypoint{kp_[i].pt.x, kp_[i].pt.y, kp_[i].size, kp_[i].angle, kp_[i].response, kp_[i].octave};
      std::memcpy(&out.descriptor_words[i * 4], desc_.ptr(static_cast<int>(i)), 32);
    }
  }

 private:
  cv::Ptr<cv::ORB> orb_;
  std::vector<cv::KeyPoint> kp_;
  cv::Mat desc_;
};

struct Resolution {
  const char* name;
  int width, height, features;
};

struct Variant {
  std::string name;
  bool ours;  // our extractor (grid) vs plain cv::ORB
  std::function<std::unique_ptr<Matcher>()> matcher;
  int threads = 1;  // our extractor's OrbOptions::threads (orbextract n-threads)
};

struct Result {
  std::string resolution, variant;
  int frames = 0, keyframes = 0;
  double features = 0, matches = 0, inliers = 0;
  double extract_ms = 0, match_ms = 0, estimate_ms = 0, total_ms = 0, fps = 0;
  AccuracyReport accuracy;
};

struct Flight {
  std::vector<cv::Mat> gray;
  std::vector<Eigen::Matrix3d> truth;
};

Flight render(const cv::Mat& map, const Resolution& r, int frames, double tilt = 1.0, std::uint64_t seed = 21) {
  FlightOptions fo;
  fo.path = FlightPath::Lawnmower;
  fo.frames = frames;
  fo.width = r.width;
  fo.height = r.height;
  fo.step = 0.08;
  fo.row_length = 2.5 * r.width;  // a turn and a second, overlapping line within the flight
  fo.yaw_jitter_deg = 0.3;
  fo.tilt_deg = tilt;
  fo.seed = seed;
  Degradation d;
  d.noise_sigma = 2.0;
  d.seed = seed;
  Flight f;
  f.truth = plan_flight(fo, map.cols, map.rows);
  cv::Mat bgr, g;
  std::vector<uchar> jpeg;
  for (int i = 0; i < frames; ++i) {
    render_frame(map, f.truth[static_cast<std::size_t>(i)], r.width, r.height, bgr);
    degrade(bgr, d, i, frames);
    cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 90});  // as a camera delivers it
    cv::cvtColor(cv::imdecode(jpeg, cv::IMREAD_COLOR), g, cv::COLOR_BGR2GRAY);
    f.gray.push_back(g.clone());
  }
  return f;
}

Result run(const Flight& f, const Resolution& r, const Variant& v, int n_tables_override = 0,
           const std::function<void(TrackerOptions&)>& tweak = {}) {
  OrbOptions oo;
  oo.max_features = r.features;
  oo.threads = v.threads;
  std::unique_ptr<FeatureExtractor> ex = v.ours ? make_feature_extractor(oo, Backend::Cpu)
                                                : std::unique_ptr<FeatureExtractor>(new OpenCvOrb(r.features));
  TrackerOptions to;
  to.backend = Backend::Cpu;
  to.matcher_factory = v.matcher;
  if (n_tables_override) to.matcher.n_tables = n_tables_override;
  if (tweak) tweak(to);
  Tracker tracker(to);
  Features feat;
  Result res;
  res.resolution = r.name;
  res.variant = v.name;
  std::vector<TrajectoryRecord> records;
  double total = 0;
  for (std::size_t i = 0; i < f.gray.size(); ++i) {
    const auto t0 = Clock::now();
    ex->extract({f.gray[i].data, f.gray[i].cols, f.gray[i].rows, f.gray[i].step[0]}, feat);
    const double e = ms_since(t0);
    const FrameResult& fr = tracker.process(static_cast<std::int64_t>(i), feat);
    total += ms_since(t0);
    res.extract_ms += e;
    res.match_ms += fr.match_ms + fr.index_ms;
    res.estimate_ms += fr.estimate_ms;
    res.features += fr.features;
    res.matches += fr.matches;
    res.inliers += fr.inliers;
    res.keyframes += fr.keyframe;
    records.push_back(make_record(fr, std::nullopt));
  }
  const double n = static_cast<double>(f.gray.size());
  res.frames = static_cast<int>(f.gray.size());
  res.extract_ms /= n;
  res.match_ms /= n;
  res.estimate_ms /= n;
  res.total_ms = total / n;
  res.fps = 1000.0 / res.total_ms;
  res.features /= n;
  res.matches /= n;
  res.inliers /= n;
  res.accuracy = evaluate(records, f.truth, r.width, r.height);
  return res;
}

// The mean of one pipeline's results over several flights.
Result average(const std::vector<Result>& rs) {
  Result a = rs.front();
  const double n = static_cast<double>(rs.size());
  auto mean = [&](auto field) {
    double sum = 0;
    for (const Result& r : rs) sum += field(r);
    return sum / n;
  };
  a.frames = static_cast<int>(mean([](const Result& r) { return double(r.frames); }));
  a.keyframes = static_cast<int>(std::lround(mean([](const Result& r) { return double(r.keyframes); })));
  a.features = mean([](const Result& r) { return r.features; });
  a.matches = mean([](const Result& r) { return r.matches; });
  a.inliers = mean([](const Result& r) { return r.inliers; });
  a.extract_ms = mean([](const Result& r) { return r.extract_ms; });
  a.match_ms = mean([](const Result& r) { return r.match_ms; });
  a.estimate_ms = mean([](const Result& r) { return r.estimate_ms; });
  a.total_ms = mean([](const Result& r) { return r.total_ms; });
  a.fps = 1000.0 / a.total_ms;
  a.accuracy.registered_fraction = mean([](const Result& r) { return r.accuracy.registered_fraction; });
  a.accuracy.local_median = mean([](const Result& r) { return r.accuracy.local_median; });
  a.accuracy.local_p95 = mean([](const Result& r) { return r.accuracy.local_p95; });
  a.accuracy.drift_final = mean([](const Result& r) { return r.accuracy.drift_final; });
  a.accuracy.drift_final_percent = mean([](const Result& r) { return r.accuracy.drift_final_percent; });
  return a;
}

// Precision and recall of a matcher on frame pairs (i, i + gap): a match is
// correct when the true transform puts it within 3 px; recall counts against
// the query keypoints that have a train keypoint within 3 px of their true
// position.
struct PR {
  double precision = 0, recall = 0;
};
PR precision_recall(const Flight& f, const Resolution& r, const Variant& v, int gap) {
  OrbOptions oo;
  oo.max_features = r.features;
  oo.threads = v.threads;
  std::unique_ptr<FeatureExtractor> ex = v.ours ? make_feature_extractor(oo, Backend::Cpu)
                                                : std::unique_ptr<FeatureExtractor>(new OpenCvOrb(r.features));
  auto m = v.matcher();
  Features a, b;
  std::vector<Match> matches;
  double correct = 0, total = 0, possible = 0;
  for (std::size_t i = 0; i + static_cast<std::size_t>(gap) < f.gray.size(); i += 5) {
    const cv::Mat& ga = f.gray[i + static_cast<std::size_t>(gap)];
    const cv::Mat& gb = f.gray[i];
    ex->extract({ga.data, ga.cols, ga.rows, ga.step[0]}, a);  // query
    ex->extract({gb.data, gb.cols, gb.rows, gb.step[0]}, b);  // train
    const Eigen::Matrix3d T = f.truth[i].inverse() * f.truth[i + static_cast<std::size_t>(gap)];
    m->train(b.descriptors());
    m->match(a.descriptors(), matches);
    std::vector<Eigen::Vector2d> qp, tp;
    for (const Match& mm : matches) {
      qp.emplace_back(a.keypoints[static_cast<std::size_t>(mm.query)].x, a.keypoints[static_cast<std::size_t>(mm.query)].y);
      tp.emplace_back(b.keypoints[static_cast<std::size_t>(mm.train)].x, b.keypoints[static_cast<std::size_t>(mm.train)].y);
    }
    const MatchQuality q = match_quality(qp, tp, T, 3.0);
    correct += q.correct;
    total += q.matches;
    // Possible correspondences: a grid over the train keypoints.
    const double cell = 8.0;
    std::map<std::pair<int, int>, std::vector<Eigen::Vector2d>> grid;
    for (const Keypoint& k : b.keypoints) grid[{int(k.x / cell), int(k.y / cell)}].emplace_back(k.x, k.y);
    for (const Keypoint& k : a.keypoints) {
      const Eigen::Vector2d p = (T * Eigen::Vector3d(k.x, k.y, 1)).hnormalized();
      bool found = false;
      for (int dy = -1; dy <= 1 && !found; ++dy)
        for (int dx = -1; dx <= 1 && !found; ++dx) {
          auto it = grid.find({int(p.x() / cell) + dx, int(p.y() / cell) + dy});
          if (it == grid.end()) continue;
          for (const auto& c : it->second)
            if ((c - p).norm() <= 3.0) {
              found = true;
              break;
            }
        }
      possible += found;
    }
  }
  PR pr;
  pr.precision = total ? correct / total : 0;
  pr.recall = possible ? correct / possible : 0;
  return pr;
}

// A bar chart of total ms per resolution, one colour per variant.
void plot_times(const std::vector<Result>& rs, const std::vector<std::string>& variants,
                const std::vector<Resolution>& res, const std::string& path) {
  const int W = 960, H = 540, L = 70, B = 60, T = 50;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double ymax = 0;
  for (const Result& r : rs) ymax = std::max(ymax, r.total_ms);
  ymax *= 1.1;
  const cv::Scalar colours[] = {{60, 60, 200}, {40, 160, 240}, {160, 120, 40}, {40, 160, 40}, {160, 40, 160}};
  cv::putText(img, "Time per frame (extract + match + estimate), ms", {L, 30}, cv::FONT_HERSHEY_SIMPLEX, 0.7, {0, 0, 0}, 2);
  cv::line(img, {L, H - B}, {W - 20, H - B}, {0, 0, 0}, 1);
  cv::line(img, {L, T}, {L, H - B}, {0, 0, 0}, 1);
  for (int k = 0; k <= 5; ++k) {
    const int y = H - B - k * (H - B - T) / 5;
    cv::line(img, {L - 5, y}, {L, y}, {0, 0, 0}, 1);
    cv::putText(img, cv::format("%.0f", ymax * k / 5), {5, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  }
  const int groups = static_cast<int>(res.size()), nv = static_cast<int>(variants.size());
  const int gw = (W - L - 40) / groups, bw = (gw - 20) / nv;
  for (int g = 0; g < groups; ++g) {
    const int x0 = L + 20 + g * gw;
    cv::putText(img, cv::format("%s %dx%d", res[g].name, res[g].width, res[g].height), {x0, H - B + 25},
                cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
    for (int v = 0; v < nv; ++v)
      for (const Result& r : rs)
        if (r.resolution == res[g].name && r.variant == variants[v]) {
          const int h = static_cast<int>((H - B - T) * r.total_ms / ymax);
          cv::rectangle(img, {x0 + v * bw, H - B - h}, {x0 + (v + 1) * bw - 3, H - B}, colours[v % 5], cv::FILLED);
        }
  }
  for (int v = 0; v < nv; ++v) {
    cv::rectangle(img, {L + 20, T + 10 + v * 20}, {L + 34, T + 24 + v * 20}, colours[v % 5], cv::FILLED);
    cv::putText(img, variants[v], {L + 40, T + 22 + v * 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  }
  write_image_atomic(path, img);
}

// Matches per frame and matching time against the number of tables.
void plot_tables(const std::vector<std::pair<int, Result>>& rs, const std::string& path) {
  const int W = 960, H = 540, L = 70, B = 60, T = 50, R = 80;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double mmax = 0, tmax = 0;
  for (const auto& [m, r] : rs) {
    mmax = std::max(mmax, r.matches);
    tmax = std::max(tmax, r.match_ms);
  }
  mmax *= 1.1;
  tmax *= 1.1;
  cv::putText(img, "Hash tables M: matches per frame (blue), matching ms (red)", {L, 30}, cv::FONT_HERSHEY_SIMPLEX, 0.7,
              {0, 0, 0}, 2);
  cv::line(img, {L, H - B}, {W - R, H - B}, {0, 0, 0}, 1);
  cv::line(img, {L, T}, {L, H - B}, {200, 0, 0}, 1);
  cv::line(img, {W - R, T}, {W - R, H - B}, {0, 0, 200}, 1);
  auto X = [&](int m) { return L + (m - 1) * (W - L - R) / 31; };
  for (int k = 0; k <= 5; ++k) {
    const int y = H - B - k * (H - B - T) / 5;
    cv::putText(img, cv::format("%.0f", mmax * k / 5), {5, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {200, 0, 0}, 1);
    cv::putText(img, cv::format("%.1f", tmax * k / 5), {W - R + 8, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 200}, 1);
  }
  cv::Point pm, pt;
  for (std::size_t i = 0; i < rs.size(); ++i) {
    const int m = rs[i].first;
    const cv::Point a(X(m), H - B - static_cast<int>((H - B - T) * rs[i].second.matches / mmax));
    const cv::Point b(X(m), H - B - static_cast<int>((H - B - T) * rs[i].second.match_ms / tmax));
    cv::circle(img, a, 4, {200, 0, 0}, cv::FILLED);
    cv::circle(img, b, 4, {0, 0, 200}, cv::FILLED);
    if (i) {
      cv::line(img, pm, a, {200, 0, 0}, 2);
      cv::line(img, pt, b, {0, 0, 200}, 2);
    }
    pm = a;
    pt = b;
    cv::putText(img, std::to_string(m), {X(m) - 6, H - B + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  }
  write_image_atomic(path, img);
}

}  // namespace

int main(int argc, char** argv) {
  // OpenCV's own parallel loops (TBB: resizing in the ORB pyramid, the
  // brute-force matcher's distances, warps) would otherwise take every core
  // for some rows and stages: every row runs on one thread, but for the
  // threaded row's own extraction and matching threads.
  cv::setNumThreads(1);
  int frames = 80;
  bool quick = false;
  std::string csv, plots;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--frames" && i + 1 < argc) frames = std::atoi(argv[++i]);
    else if (a == "--quick") quick = true;
    else if (a == "--csv" && i + 1 < argc) csv = argv[++i];
    else if (a == "--plots" && i + 1 < argc) plots = argv[++i];
    else {
      std::fprintf(stderr, "usage: aeromosaic-bench [--frames N] [--quick] [--csv FILE] [--plots DIR]\n");
      return 2;
    }
  }
  if (quick) frames = std::min(frames, 30);
  std::vector<Resolution> resolutions = {{"WVGA", 853, 480, 1500}, {"HD", 1280, 720, 2000},
                                         {"UHD", 1920, 1080, 3000}, {"2.7K", 2704, 1521, 5000}};
  if (quick) resolutions.resize(2);
  const MatcherOptions mo = TrackerOptions{}.matcher;  // what hashmatch uses
  // The threaded row: orbextract n-threads and hashmatch n-threads both this.
  constexpr int kThreads = 2;
  MatcherOptions mo_threaded = mo;
  mo_threaded.threads = kThreads;
  const std::vector<Variant> variants = {
      {"OpenCV ORB + BFMatcher kNN", false,
       [] { return std::make_unique<OpenCvKnnMatcher>(cv::BFMatcher::create(cv::NORM_HAMMING), 0.8f); }},
      {"OpenCV ORB + FLANN LSH", false,
       [] {
         return std::make_unique<OpenCvKnnMatcher>(
             cv::makePtr<cv::FlannBasedMatcher>(cv::makePtr<cv::flann::LshIndexParams>(12, 20, 2)), 0.8f);
       }},
      {"ours: ORB + CPU brute force", true, [mo] { return make_matcher(MatcherKind::BruteForce, mo, Backend::Cpu); }},
      {"ours: ORB + CPU hash tables", true, [mo] { return make_matcher(MatcherKind::HashTables, mo, Backend::Cpu); }},
      {"ours on " + std::to_string(kThreads) + " threads: ORB + CPU hash tables", true,
       [mo_threaded] { return make_matcher(MatcherKind::HashTables, mo_threaded, Backend::Cpu); }, kThreads},
  };
  std::vector<std::string> names;
  for (const Variant& v : variants) names.push_back(v.name);

  const cv::Mat map = make_terrain(TerrainOptions{7168, 7168, 31});
  std::vector<Result> results;
  std::vector<std::pair<int, Result>> sweep;
  std::map<std::string, PR> pr;
  // Accuracy differences between pipelines are a fraction of a pixel: each
  // row is the mean over several flights (seeds) so that one flight's luck
  // does not decide them.
  const int n_flights = quick ? 1 : 3;
  for (const Resolution& r : resolutions) {
    std::vector<Flight> flights;
    for (int k = 0; k < n_flights; ++k) flights.push_back(render(map, r, frames, 1.0, 21 + static_cast<std::uint64_t>(k)));
    const Flight& f = flights.front();
    for (const Variant& v : variants) {
      std::vector<Result> per_flight;
      for (const Flight& fl : flights) per_flight.push_back(run(fl, r, v));
      results.push_back(average(per_flight));
      std::fprintf(stderr, "%s %s: %.1f ms/frame\n", r.name, v.name.c_str(), results.back().total_ms);
    }
    if (std::string(r.name) == "HD") {
      for (int m : quick ? std::vector<int>{1, 10, 32} : std::vector<int>{1, 2, 4, 6, 8, 10, 12, 16, 20, 24, 28, 32}) {
        const Variant v{"hash M", true, [m] {
                          MatcherOptions o = TrackerOptions{}.matcher;
                          o.n_tables = m;
                          return make_matcher(MatcherKind::HashTables, o, Backend::Cpu);
                        }};
        sweep.emplace_back(m, run(f, r, v, m));
        std::fprintf(stderr, "HD tables %d: %.1f matches\n", m, sweep.back().second.matches);
      }
      for (const Variant& v : variants) pr[v.name] = precision_recall(f, r, v, 3);
    }
  }

  // Drift on a long flight with turns: ours, ours without keyframe anchors,
  // and a frame-to-frame homography chain as a new user would write it.
  struct DriftRow {
    std::string name;
    Result r;
  };
  std::vector<DriftRow> drift;
  {
    const Resolution hd{"HD", 1280, 720, 2000};
    const Flight f = render(map, hd, quick ? 120 : 400, 3.0);
    const Variant hash = variants[3];
    drift.push_back({"ours (auto model, keyframes, anchors)", run(f, hd, hash)});
    drift.push_back({"ours without keyframe anchors", run(f, hd, hash, 0, [](TrackerOptions& o) { o.refine_keyframes = 0; })});
    drift.push_back({"ours, similarity only", run(f, hd, hash, 0, [](TrackerOptions& o) { o.auto_homography = false; })});
    drift.push_back({"frame-to-frame homography chain", run(f, hd, variants[0], 0, [](TrackerOptions& o) {
                       o.keyframe_min_inliers = 1 << 30;  // every frame is the next reference
                       o.refine_keyframes = 0;
                       o.auto_homography = false;
                       o.ransac.model = Model::Homography;
                     })});
    for (const DriftRow& d : drift) std::fprintf(stderr, "drift %s: %.3f %%\n", d.name.c_str(), d.r.accuracy.drift_final_percent);
  }

  std::printf("### Registration per resolution (%d rendered lawnmower flights of %d frames each, means)\n\n",
              n_flights, frames);
  std::printf("| resolution | pipeline | features | matches | inliers | keyframes | extract ms | match ms | "
              "estimate ms | total ms | fps | speed-up vs OpenCV BF kNN | vs OpenCV FLANN LSH | registered | "
              "local p95 px | drift final %% |\n");
  std::printf("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
  for (const Result& r : results) {
    double bf = 0, lsh = 0;
    for (const Result& o : results)
      if (o.resolution == r.resolution) {
        if (o.variant == names[0]) bf = o.total_ms;
        if (o.variant == names[1]) lsh = o.total_ms;
      }
    std::printf("| %s | %s | %.0f | %.0f | %.0f | %d | %.2f | %.2f | %.2f | %.2f | %.1f | %.2fx | %.2fx | %.0f %% | %.2f | %.3f |\n",
                r.resolution.c_str(), r.variant.c_str(), r.features, r.matches, r.inliers, r.keyframes, r.extract_ms,
                r.match_ms, r.estimate_ms, r.total_ms, r.fps, bf / r.total_ms, lsh / r.total_ms,
                100 * r.accuracy.registered_fraction, r.accuracy.local_p95, r.accuracy.drift_final_percent);
  }
  // What the table says, computed from it.
  std::printf("\nSummary (accuracy \"equal or better\": local p95 and final drift each at most 0.05 px and 0.01 "
              "points above the better OpenCV row):\n\n");
  for (const Resolution& res : resolutions) {
    const Result *bf = nullptr, *lsh = nullptr, *ours = nullptr, *threaded = nullptr;
    for (const Result& r : results) {
      if (r.resolution != res.name) continue;
      if (r.variant == names[0]) bf = &r;
      if (r.variant == names[1]) lsh = &r;
      if (r.variant == names[3]) ours = &r;
      if (r.variant == names[4]) threaded = &r;
    }
    if (!bf || !lsh || !ours) continue;
    // Equal or better than the better OpenCV row, within the table's own
    // resolution: 0.05 px of local p95 and 0.01 points of drift.
    const double best_local = std::min(bf->accuracy.local_p95, lsh->accuracy.local_p95);
    const double best_drift = std::min(bf->accuracy.drift_final_percent, lsh->accuracy.drift_final_percent);
    const bool acc = ours->accuracy.local_p95 <= best_local + 0.05 && ours->accuracy.drift_final_percent <= best_drift + 0.01;
    std::printf("- %s: our CPU hash-table pipeline takes %.1f ms per frame, %.2fx faster than OpenCV ORB + BFMatcher "
                "kNN and %.2fx faster than OpenCV ORB + FLANN LSH; its matching alone is %.1fx and %.1fx faster; "
                "accuracy %s (local p95 %.2f px vs %.2f / %.2f, drift %.3f %% vs %.3f / %.3f).\n",
                res.name, ours->total_ms, bf->total_ms / ours->total_ms, lsh->total_ms / ours->total_ms,
                bf->match_ms / ours->match_ms, lsh->match_ms / ours->match_ms,
                acc ? "equal or better" : "NOT equal or better", ours->accuracy.local_p95, bf->accuracy.local_p95,
                lsh->accuracy.local_p95, ours->accuracy.drift_final_percent, bf->accuracy.drift_final_percent,
                lsh->accuracy.drift_final_percent);
    if (threaded)
      std::printf("  On %d threads (`orbextract n-threads=%d`, `hashmatch n-threads=%d`) extraction takes %.1f ms "
                  "instead of %.1f (%.2fx), matching %.2f ms instead of %.2f (%.2fx), the pipeline %.1f frames/s "
                  "instead of %.1f; local p95 %.2f px, drift %.3f %%.\n",
                  kThreads, kThreads, kThreads, threaded->extract_ms, ours->extract_ms,
                  ours->extract_ms / threaded->extract_ms, threaded->match_ms,
                  ours->match_ms, ours->match_ms / threaded->match_ms, threaded->fps, ours->fps,
                  threaded->accuracy.local_p95, threaded->accuracy.drift_final_percent);
  }
  std::printf("\n### Matching alone, HD frame pairs 3 frames apart (a match is correct within 3 px of the truth)\n\n");
  std::printf("| pipeline | precision | recall |\n| --- | --- | --- |\n");
  for (const std::string& n : names) std::printf("| %s | %.1f %% | %.1f %% |\n", n.c_str(), 100 * pr[n].precision, 100 * pr[n].recall);
  std::printf("\n### Hash tables M (the paper's Fig. 7), HD flight\n\n");
  std::printf("| M | matches per frame | inliers per frame | match ms (index + search) | local p95 px | drift final %% |\n");
  std::printf("| --- | --- | --- | --- | --- | --- |\n");
  for (const auto& [m, r] : sweep)
    std::printf("| %d | %.0f | %.0f | %.2f | %.2f | %.3f |\n", m, r.matches, r.inliers, r.match_ms, r.accuracy.local_p95,
                r.accuracy.drift_final_percent);

  std::printf("\n### Drift on a %d-frame HD lawnmower flight with turns, 3 degree tilt wobble, noise\n\n",
              drift.empty() ? 0 : drift[0].r.frames);
  std::printf("| tracking | path px | final drift px | final drift %% | max drift px | local p95 px | keyframes | total ms |\n");
  std::printf("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
  for (const DriftRow& d : drift)
    std::printf("| %s | %.0f | %.1f | %.3f | %.1f | %.2f | %d | %.2f |\n", d.name.c_str(), d.r.accuracy.path_length,
                d.r.accuracy.drift_final, d.r.accuracy.drift_final_percent, d.r.accuracy.drift_max,
                d.r.accuracy.local_p95, d.r.keyframes, d.r.total_ms);
  if (!drift.empty())
    std::printf("\nDrift target (final drift under 1 %% of the path): %s, %.3f %% for our default tracking against %.3f %% "
                "for the frame-to-frame chain.\n",
                drift[0].r.accuracy.drift_final_percent < 1.0 ? "met" : "NOT met",
                drift[0].r.accuracy.drift_final_percent, drift.back().r.accuracy.drift_final_percent);

  if (!csv.empty()) {
    std::string s = "resolution,pipeline,frames,features,matches,inliers,keyframes,extract_ms,match_ms,estimate_ms,"
                    "total_ms,fps,registered_fraction,local_median_px,local_p95_px,drift_final_px,drift_final_percent\n";
    for (const Result& r : results)
      s += cv::format("%s,%s,%d,%.1f,%.1f,%.1f,%d,%.4f,%.4f,%.4f,%.4f,%.2f,%.4f,%.4f,%.4f,%.4f,%.5f\n",
                      r.resolution.c_str(), r.variant.c_str(), r.frames, r.features, r.matches, r.inliers, r.keyframes,
                      r.extract_ms, r.match_ms, r.estimate_ms, r.total_ms, r.fps, r.accuracy.registered_fraction,
                      r.accuracy.local_median, r.accuracy.local_p95, r.accuracy.drift_final, r.accuracy.drift_final_percent);
    for (const auto& [m, r] : sweep)
      s += cv::format("HD,hash M=%d,%d,%.1f,%.1f,%.1f,%d,%.4f,%.4f,%.4f,%.4f,%.2f,%.4f,%.4f,%.4f,%.4f,%.5f\n", m, r.frames,
                      r.features, r.matches, r.inliers, r.keyframes, r.extract_ms, r.match_ms, r.estimate_ms, r.total_ms,
                      r.fps, r.accuracy.registered_fraction, r.accuracy.local_median, r.accuracy.local_p95,
                      r.accuracy.drift_final, r.accuracy.drift_final_percent);
    write_text_atomic(csv, s);
  }
  if (!plots.empty()) {
    plot_times(results, names, resolutions, plots + "/bench-time-per-resolution.png");
    plot_tables(sweep, plots + "/bench-matches-per-tables.png");
  }
  return 0;
}
