#include "features/orb.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <map>

#include <gtest/gtest.h>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flight_score.h"
#include "test_util.h"

namespace aeromosaic {
namespace {

int occupied_cells(const Features& f, int cols, int rows) {
  std::vector<int> c(cols * rows, 0);
  for (const Keypoint& k : f.keypoints)
    ++c[std::min(rows - 1, int(k.y * rows / f.height)) * cols + std::min(cols - 1, int(k.x * cols / f.width))];
  int n = 0;
  for (int v : c) n += v > 0;
  return n;
}

TEST(Orb, FlatOutputWithAlignedContiguousDescriptors) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(0, 0, 1280, 720)));
  OrbOptions o;
  o.max_features = 1500;
  auto ex = make_feature_extractor(o, Backend::Cpu);
  Features f;
  ex->extract(testing::gray_view(g), f);
  EXPECT_GT(f.size(), 1000u);
  EXPECT_LE(f.size(), 1500u);
  EXPECT_EQ(f.width, 1280);
  EXPECT_EQ(f.height, 720);
  EXPECT_EQ(f.descriptor_words.size(), f.size() * 4);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(f.descriptors().words) % 8, 0u);
  for (const Keypoint& k : f.keypoints) {
    ASSERT_GE(k.x, 0.f);
    ASSERT_LT(k.x, 1280.f);
    ASSERT_GE(k.y, 0.f);
    ASSERT_LT(k.y, 720.f);
    ASSERT_GE(k.angle, 0.f);
    ASSERT_LT(k.angle, 360.f);
    ASSERT_GE(k.octave, 0);
    ASSERT_LT(k.octave, o.n_levels);
  }
  // Same image, same output.
  Features f2;
  ex->extract(testing::gray_view(g), f2);
  EXPECT_EQ(f.descriptor_words, f2.descriptor_words);
}

// An HD frame with strong texture in the left third and faint texture
// elsewhere (water, fields): most grid cells are short.
cv::Mat mostly_faint_frame() {
  cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(200, 200, 1280, 720)));
  cv::Mat right = g(cv::Rect(420, 0, 860, 720));
  right.convertTo(right, CV_8U, 0.12, 100);
  return g;
}

TEST(Orb, GridSpreadsKeypointsOverTexturelessAreas) {
  const cv::Mat g = mostly_faint_frame();
  OrbOptions o;
  o.max_features = 1200;
  o.grid = false;
  Features plain, grid;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), plain);
  o.grid = true;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), grid);
  const int a = occupied_cells(plain, 8, 6), b = occupied_cells(grid, 8, 6);
  EXPECT_GT(b, a + 10) << "grid occupies " << b << " of 48 cells, plain " << a;
  EXPECT_GE(b, 36);
}

// Cells left short are searched again at min_fast_threshold at full
// resolution: every corner kept, first pass or retry, is a corner that
// cv::ORB over its whole level at that threshold finds at the same place,
// with the same orientation and Harris response. (A retry with a pyramid of
// its own, cut from the frame, placed and oriented its coarse corners on
// levels resampled from the cut, not the frame's.)
TEST(Orb, ShortCellsGetTheCornersOfTheWholeLevelAtTheLowThreshold) {
  const cv::Mat g = mostly_faint_frame();
  OrbOptions o;
  o.max_features = 1500;
  Features f;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), f);
  ASSERT_GT(f.size(), 1000u);

  // Each level as cv::ORB builds it, its corners at the low threshold (all
  // kept) and their FAST scores.
  struct Corner {
    float angle = 0, response = 0, fast = 0;
  };
  std::vector<std::map<std::pair<int, int>, Corner>> levels(static_cast<std::size_t>(o.n_levels));
  cv::Mat level = g;
  for (int l = 0; l < o.n_levels; ++l) {
    const float s = static_cast<float>(std::pow(static_cast<double>(o.scale_factor), static_cast<double>(l)));
    if (l > 0) {
      cv::Mat next;
      cv::resize(level, next, cv::Size(cvRound(g.cols / s), cvRound(g.rows / s)), 0, 0, cv::INTER_LINEAR_EXACT);
      level = next;
    }
    auto orb = cv::ORB::create(100000, o.scale_factor, 1, o.edge_threshold, 0, 2, cv::ORB::HARRIS_SCORE,
                               o.edge_threshold, o.min_fast_threshold);
    std::vector<cv::KeyPoint> corners, fast;
    orb->detect(level, corners);
    cv::FAST(level, fast, o.min_fast_threshold, true);
    auto& m = levels[static_cast<std::size_t>(l)];
    for (const cv::KeyPoint& k : corners) m[{int(k.pt.x), int(k.pt.y)}] = Corner{k.angle, k.response, 0};
    for (const cv::KeyPoint& k : fast) {
      auto it = m.find({int(k.pt.x), int(k.pt.y)});
      if (it != m.end()) it->second.fast = k.response;
    }
  }

  std::size_t weak = 0;
  for (const Keypoint& k : f.keypoints) {
    const float s = static_cast<float>(std::pow(static_cast<double>(o.scale_factor), static_cast<double>(k.octave)));
    const int x = static_cast<int>(std::lround(k.x / s)), y = static_cast<int>(std::lround(k.y / s));
    const auto& m = levels[static_cast<std::size_t>(k.octave)];
    const auto it = m.find({x, y});
    ASSERT_NE(it, m.end()) << "level " << k.octave << " (" << x << ", " << y << ") is no corner of the level";
    EXPECT_EQ(k.angle, it->second.angle) << "level " << k.octave << " (" << x << ", " << y << ")";
    EXPECT_NEAR(k.response, it->second.response, 1e-4 * std::abs(it->second.response) + 1e-12);
    weak += it->second.fast < static_cast<float>(o.fast_threshold);
  }
  std::printf("[ retry ] %zu of %zu corners weaker than fast_threshold (the faint part's)\n", weak, f.size());
  EXPECT_GT(weak, 60u);
}

TEST(Orb, HonoursStrideAndOddWidth) {
  // Width 1277 (not a multiple of 4) inside a padded buffer of pitch 1344.
  const cv::Mat src = testing::to_gray(testing::terrain()(cv::Rect(0, 0, 1277, 700)));
  cv::Mat padded(700, 1344, CV_8UC1, cv::Scalar(0));
  src.copyTo(padded(cv::Rect(0, 0, 1277, 700)));
  GrayView v{padded.data, 1277, 700, padded.step[0]};
  auto ex = make_feature_extractor(OrbOptions{}, Backend::Cpu);
  Features a, b;
  ex->extract(v, a);
  ex->extract(testing::gray_view(src.clone()), b);
  EXPECT_EQ(a.descriptor_words, b.descriptor_words);
  EXPECT_GT(a.size(), 500u);
}

TEST(Orb, FeaturelessFramesGiveNothingAndDoNotCrash) {
  auto ex = make_feature_extractor(OrbOptions{}, Backend::Cpu);
  Features f;
  for (int v : {0, 128, 255}) {
    const cv::Mat flat(480, 640, CV_8UC1, cv::Scalar(v));
    ex->extract(testing::gray_view(flat), f);
    EXPECT_EQ(f.size(), 0u);
  }
  const cv::Mat tiny(8, 8, CV_8UC1, cv::Scalar(1));
  ex->extract(testing::gray_view(tiny), f);
  EXPECT_EQ(f.size(), 0u);
}

TEST(Orb, BadOptionsAreClearErrors) {
  OrbOptions o;
  o.scale_factor = 1.0f;
  EXPECT_THROW(make_feature_extractor(o, Backend::Cpu), std::invalid_argument);
  EXPECT_THROW(make_feature_extractor(o, Backend::Cuda), std::invalid_argument);
  EXPECT_THROW(make_portable_orb_extractor(o), std::invalid_argument);
}

TEST(Orb, ThreadCountOutOfRangeIsAClearError) {
  for (int t : {-1, 65}) {
    OrbOptions o;
    o.threads = t;
    try {
      make_feature_extractor(o, Backend::Cpu);
      ADD_FAILURE() << "threads " << t << " accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("n-threads"), std::string::npos) << e.what();
    }
  }
}

// cv::ORB over the whole frame with the options' pyramid, thresholds and
// Harris score, keeping `features`: the reference the bands are held to.
Features cv_orb_features(const cv::Mat& gray, const OrbOptions& o, int features) {
  auto orb = cv::ORB::create(features, o.scale_factor, o.n_levels, o.edge_threshold, 0, 2, cv::ORB::HARRIS_SCORE,
                             o.edge_threshold, o.fast_threshold);
  std::vector<cv::KeyPoint> k;
  cv::Mat d;
  orb->detectAndCompute(gray, cv::noArray(), k, d);
  Features f;
  f.width = gray.cols;
  f.height = gray.rows;
  f.resize(k.size());
  for (std::size_t i = 0; i < k.size(); ++i) {
    f.keypoints[i] = Keypoint{k[i].pt.x, k[i].pt.y, k[i].size, k[i].angle, k[i].response, k[i].octave};
    std::memcpy(&f.descriptor_words[i * kDescriptorWords], d.ptr(static_cast<int>(i)), kDescriptorBytes);
  }
  return f;
}

// Keypoints within `r` rows of row y.
std::size_t near_row(const Features& f, float y, float r) {
  std::size_t n = 0;
  for (const Keypoint& k : f.keypoints) n += std::abs(k.y - y) <= r;
  return n;
}

// With threads each pyramid level is cut into bands; the bands, not the
// scheduling, decide the features.
TEST(Orb, BandsGiveTheSameFeaturesOnEveryRun) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(300, 100, 1280, 720)));
  OrbOptions o;
  o.max_features = 2000;
  Features one, three, again, other;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), one);
  o.threads = 3;
  auto ex = make_feature_extractor(o, Backend::Cpu);
  ex->extract(testing::gray_view(g), three);
  ex->extract(testing::gray_view(g), again);
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), other);
  EXPECT_EQ(three.descriptor_words, again.descriptor_words);
  EXPECT_EQ(three.descriptor_words, other.descriptor_words);
  ASSERT_EQ(three.size(), other.size());
  for (std::size_t i = 0; i < three.size(); ++i) {
    EXPECT_EQ(three.keypoints[i].x, other.keypoints[i].x);
    EXPECT_EQ(three.keypoints[i].y, other.keypoints[i].y);
  }
  EXPECT_GE(three.size() * 100, one.size() * 99);
  EXPECT_NE(three.descriptor_words, one.descriptor_words);  // bands, not the whole frame
  // Strongest first, as with one thread.
  for (std::size_t i = 1; i < three.size(); ++i) ASSERT_GE(three.keypoints[i - 1].response, three.keypoints[i].response);
  // No seam: the level-0 rows where bands meet (240 and 480) keep their corners.
  for (float seam : {240.f, 480.f})
    EXPECT_GE(near_row(three, seam, 30.f) * 10, near_row(one, seam, 30.f) * 8) << "seam at row " << seam;
}

// A corner a band finds on a coarse level is reported where cv::ORB over the
// whole frame reports it. Bands cut from the frame, each with a pyramid of its
// own, placed their coarse corners up to a pixel off (cv::ORB's level sizes
// are rounded, so a pyramid's levels stretch with the rows it starts from),
// and registered UHD flights worse (local p95 0.50 px against 0.44); bands
// cut from the levels of one pyramid place them exactly.
TEST(Orb, BandCornersLieWhereTheWholeFrameReportsThem) {
  OrbOptions o;
  o.max_features = 3000;
  o.threads = 2;
  auto banded = make_feature_extractor(o, Backend::Cpu);
  // The same corner in both: same level, same column, the nearest row within
  // 2 px. A corner's two rows also differ by a rounding (each level's pixel
  // grid in a band is offset from the frame's), which averages out over
  // corners at every sub-pixel phase (the frames are turned a little); a
  // stretch does not. The mean offset per level and 108-row stripe:
  std::map<std::pair<int, int>, std::pair<double, int>> bins;
  for (double deg : {2.0, 5.0, -3.0, 8.0}) {
    const cv::Mat rot = cv::getRotationMatrix2D(cv::Point2f(1500.3f, 1200.7f), deg, 1.0);
    cv::Mat turned;
    cv::warpAffine(testing::terrain(), turned, rot, testing::terrain().size());
    const cv::Mat g = testing::to_gray(turned(cv::Rect(540, 660, 1920, 1080)));
    Features two;
    const Features one = cv_orb_features(g, o, 3 * o.max_features);  // what the grid chooses from
    banded->extract(testing::gray_view(g), two);
    for (const Keypoint& b : two.keypoints) {
      if (b.octave < 2) continue;
      const Keypoint* match = nullptr;
      for (const Keypoint& a : one.keypoints)
        if (a.octave == b.octave && a.x == b.x && std::abs(a.y - b.y) < 2.f &&
            (!match || std::abs(a.y - b.y) < std::abs(match->y - b.y)))
          match = &a;
      if (!match) continue;
      auto& bin = bins[{b.octave, static_cast<int>(b.y / 108)}];
      bin.first += b.y - match->y;
      ++bin.second;
    }
  }
  double worst = 0;
  int used = 0;
  for (const auto& [key, bin] : bins) {
    if (bin.second < 30) continue;
    ++used;
    worst = std::max(worst, std::abs(bin.first / bin.second));
  }
  std::printf("[ bands ] %d level stripes, worst mean row offset %.3f px\n", used, worst);
  EXPECT_GE(used, 15);
  EXPECT_LT(worst, 0.05) << "px";
}

// Keypoints with their descriptors, in (level, row, column) order.
std::vector<std::pair<Keypoint, std::array<std::uint64_t, 4>>> sorted_features(const Features& f) {
  std::vector<std::pair<Keypoint, std::array<std::uint64_t, 4>>> v;
  for (std::size_t i = 0; i < f.size(); ++i) {
    std::array<std::uint64_t, 4> d;
    std::copy_n(&f.descriptor_words[i * 4], 4, d.begin());
    v.emplace_back(f.keypoints[i], d);
  }
  std::sort(v.begin(), v.end(), [](const auto& p, const auto& q) {
    const Keypoint &a = p.first, &b = q.first;
    if (a.octave != b.octave) return a.octave < b.octave;
    if (a.y != b.y) return a.y < b.y;
    return a.x < b.x;
  });
  return v;
}

// One band per level (one thread, or a frame too short for two bands on any
// level) is cv::ORB over the whole frame: with the grid off, exactly its
// features, which shows the pyramid, the levels' quotas, the placement and
// the descriptors are cv::ORB's own.
TEST(Orb, OneBandPerLevelIsCvOrb) {
  struct Case {
    cv::Rect rect;
    int features, threads;
  };
  for (const Case& c : {Case{{0, 0, 400, 120}, 300, 2}, Case{{300, 100, 1280, 720}, 2000, 1}}) {
    const cv::Mat g = testing::to_gray(testing::terrain()(c.rect));
    OrbOptions o;
    o.max_features = c.features;
    o.grid = false;
    o.threads = c.threads;
    Features ours;
    make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), ours);
    const Features ref = cv_orb_features(g, o, o.max_features);
    ASSERT_GT(ours.size(), 50u);
    // The same features; ours strongest first, cv::ORB's level by level.
    const auto a = sorted_features(ref), b = sorted_features(ours);
    ASSERT_EQ(a.size(), b.size()) << c.rect;
    for (std::size_t i = 0; i < a.size(); ++i) {
      ASSERT_EQ(a[i].first.x, b[i].first.x) << i;
      ASSERT_EQ(a[i].first.y, b[i].first.y) << i;
      ASSERT_EQ(a[i].first.octave, b[i].first.octave) << i;
      ASSERT_EQ(a[i].first.size, b[i].first.size) << i;
      ASSERT_EQ(a[i].first.angle, b[i].first.angle) << i;
      ASSERT_EQ(a[i].first.response, b[i].first.response) << i;
      ASSERT_EQ(a[i].second, b[i].second) << i;
    }
    for (std::size_t i = 1; i < ours.size(); ++i)
      ASSERT_GE(ours.keypoints[i - 1].response, ours.keypoints[i].response);
  }
}

// Bands register a rendered HD flight as well as one band.
TEST(Orb, BandsRegisterAFlightAsWellAsOneBand) {
  OrbOptions o = testing::flight_orb_options();
  const testing::FlightScore one = testing::score_flight(make_feature_extractor(o, Backend::Cpu), "one band", 1000, 1280, 720);
  o.threads = 3;
  const testing::FlightScore three = testing::score_flight(make_feature_extractor(o, Backend::Cpu), "three bands", 1000, 1280, 720);
  testing::expect_as_good(three, one);
}

// The border without corners takes most of a small frame; the suggestion
// leaves 60 % of it and only comes when less than half is left.
TEST(Orb, SmallFramesGetASmallerEdgeThresholdSuggested) {
  const OrbOptions o;
  EXPECT_EQ(suggested_edge_threshold(o, 1920, 1080), 0);
  EXPECT_EQ(suggested_edge_threshold(o, 320, 180), 0);  // 53 % left
  EXPECT_EQ(suggested_edge_threshold(o, 240, 135), 19);  // 40 % left; 60 % at 19
  EXPECT_EQ(suggested_edge_threshold(o, 160, 90), 12);
  EXPECT_EQ(suggested_edge_threshold(o, 40, 30), 3);  // never below 3
  EXPECT_EQ(suggested_edge_threshold(o, 0, 0), 0);
  OrbOptions small = o;
  small.edge_threshold = 19;
  EXPECT_EQ(suggested_edge_threshold(small, 240, 135), 0);
  small.edge_threshold = 3;
  EXPECT_EQ(suggested_edge_threshold(small, 10, 10), 0);  // nothing smaller to suggest
}

// A flight of 240x135 frames registers whole with the suggested threshold.
TEST(Orb, SmallFramesRegisterWithTheSuggestedEdgeThreshold) {
  OrbOptions o = testing::flight_orb_options();
  o.edge_threshold = suggested_edge_threshold(o, 240, 135);
  ASSERT_GT(o.edge_threshold, 0);
  testing::score_flight(make_feature_extractor(o, Backend::Cpu), "240x135", 20, 240, 135);
}

TEST(Orb, BrightonFrameSpreadsOverTheFrame) {
  const std::string p = testing::shared_data("brighton-2.7k/DJI_0024.jpg");
  if (p.empty()) GTEST_SKIP() << "../shared/data/brighton-2.7k not present";
  const cv::Mat g = cv::imread(p, cv::IMREAD_GRAYSCALE);
  OrbOptions o;
  o.max_features = 5000;
  Features f;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), f);
  EXPECT_GT(f.size(), 4000u);
  EXPECT_GE(occupied_cells(f, 8, 6), 44);
  o.threads = 4;
  Features banded;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), banded);
  EXPECT_GE(banded.size() * 10, f.size() * 9);
  EXPECT_GE(occupied_cells(banded, 8, 6), 44);
}

}  // namespace
}  // namespace aeromosaic
