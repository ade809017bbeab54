// The portable ORB stages against cv::ORB and cv::FAST on the same pixels,
// and the portable extractor against the cv::ORB one on a rendered flight.
#include "features/orb_core.h"

#include <algorithm>
#include <cstring>
#include <random>
#include <set>
#include <utility>

#include <gtest/gtest.h>
#include <opencv2/features2d.hpp>

#include "sim/metrics.h"
#include "features/orb.h"
#include "features/orb_pattern.h"
#include "features/orb_select.h"
#include "flight_score.h"
#include "test_util.h"
#include "tracking/tracker.h"
#include "io/trajectory.h"

namespace aeromosaic {
namespace {

orb::Plane plane(const cv::Mat& m) { return {m.data, m.cols, m.rows, static_cast<int>(m.step[0])}; }

cv::Mat gray_crop(int x, int y, int w, int h) { return testing::to_gray(testing::terrain()(cv::Rect(x, y, w, h))); }

TEST(OrbCore, FastCornersAreCvFastCorners) {
  for (int t : {7, 20, 40}) {
    const cv::Mat g = gray_crop(200, 300, 320, 240);
    std::vector<cv::KeyPoint> kps;
    cv::FAST(g, kps, t, false);
    std::set<std::pair<int, int>> theirs, ours;
    for (const auto& k : kps) theirs.insert({int(k.pt.x), int(k.pt.y)});
    const orb::Plane p = plane(g);
    for (int y = 3; y < g.rows - 3; ++y)
      for (int x = 3; x < g.cols - 3; ++x)
        if (orb::fast_score(p, x, y, t) > 0) ours.insert({x, y});
    EXPECT_GT(ours.size(), 50u) << "threshold " << t;
    EXPECT_EQ(ours, theirs) << "threshold " << t;
  }
}

// Level-0 keypoints of cv::ORB with its Harris responses, angles and
// descriptors, for the stage-by-stage comparisons.
struct Reference {
  cv::Mat gray;
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
};

const Reference& reference() {
  static const Reference r = [] {
    Reference out;
    out.gray = gray_crop(600, 500, 640, 480);
    auto orb = cv::ORB::create(1500, 1.2f, 1, 31, 0, 2, cv::ORB::HARRIS_SCORE, 31, 20);
    orb->detectAndCompute(out.gray, cv::noArray(), out.keypoints, out.descriptors);
    return out;
  }();
  return r;
}

TEST(OrbCore, HarrisResponsesAreCvOrbs) {
  const Reference& r = reference();
  ASSERT_GT(r.keypoints.size(), 500u);
  for (const auto& k : r.keypoints) {
    const float ours = orb::harris_response(plane(r.gray), int(k.pt.x), int(k.pt.y));
    EXPECT_NEAR(ours, k.response, 1e-4 * std::abs(k.response) + 1e-12) << k.pt;
  }
}

TEST(OrbCore, IntensityCentroidAnglesAreCvOrbs) {
  const Reference& r = reference();
  const orb::CircleRows rows = orb::make_circle_rows();
  for (const auto& k : r.keypoints) {
    const float ours = orb::ic_angle(plane(r.gray), int(k.pt.x), int(k.pt.y), rows);
    float d = std::abs(ours - k.angle);
    d = std::min(d, 360.0f - d);
    EXPECT_LT(d, 0.5f) << k.pt << " (cv::ORB's atan2 is an approximation)";
  }
}

// The learned pattern, rotation and sampling: the same bits as cv::ORB on the
// same keypoint and angle (a pair whose rotated point sits on a rounding
// boundary may round the other way: allowed for one bit in a few hundred).
TEST(OrbCore, RotatedBriefIsCvOrbsBitForBit) {
  const Reference& r = reference();
  // Smoothed as cv::ORB smooths its pyramid: in place, inside a bordered
  // copy (OpenCV's in-place blur of a view differs from a plain blur by one
  // grey level here and there, which would flip comparisons).
  cv::Mat ext;
  cv::copyMakeBorder(r.gray, ext, 32, 32, 32, 32, cv::BORDER_REFLECT_101 + cv::BORDER_ISOLATED);
  cv::Mat smooth = ext(cv::Rect(32, 32, r.gray.cols, r.gray.rows));
  cv::GaussianBlur(smooth, smooth, cv::Size(7, 7), 2, 2, cv::BORDER_REFLECT_101);
  std::size_t identical = 0, differing_bits = 0;
  std::vector<int> per_pair(256, 0);
  std::uint8_t ours[32];
  for (std::size_t i = 0; i < r.keypoints.size(); ++i) {
    const cv::KeyPoint& k = r.keypoints[i];
    orb::rbrief(plane(smooth), int(k.pt.x), int(k.pt.y), k.angle, orb::kBriefPattern, ours);
    int bits = 0;
    for (int b = 0; b < 32; ++b) {
      const int x = ours[b] ^ r.descriptors.at<std::uint8_t>(int(i), b);
      bits += __builtin_popcount(x);
      for (int k = 0; k < 8; ++k)
        if (x >> k & 1) ++per_pair[b * 8 + k];
    }
    identical += bits == 0;
    differing_bits += static_cast<std::size_t>(bits);
  }
  for (int j = 0; j < 256; ++j)
    EXPECT_LT(per_pair[j], 10) << "pair " << j << " differs often: its coordinates are wrong";
  std::printf("[ rbrief ] %zu of %zu descriptors identical\n", identical, r.keypoints.size());
  EXPECT_GE(double(identical), 0.99 * double(r.keypoints.size()));
  EXPECT_LT(double(differing_bits) / double(r.keypoints.size() * 256), 1e-3);
}

// The CUDA extractor sorts candidates as 64-bit keys: sorted, they must give
// each level's run and then the whole set in `stronger` order, and decode to
// the same fields, for any responses (negative, zero, ties included).
TEST(OrbSelect, SortKeysOrderCandidatesAsStrongerDoes) {
  std::mt19937 rng(11);
  std::vector<orb::Candidate> c;
  const float some[] = {-3.5e-3f, -1e-9f, 0.0f, 1e-12f, 2.5e-4f, 2.5e-4f, 0.75f};
  for (int i = 0; i < 5000; ++i) {
    const float r = i % 3 ? std::uniform_real_distribution<float>(-1e-3f, 1e-2f)(rng) : some[rng() % 7];
    c.push_back({0, 0, int(rng() % orb::kMaxKeySide), int(rng() % orb::kMaxKeySide), int(rng() % orb::kMaxLevels), 0, r});
  }
  auto bits = [](float f) {
    std::uint32_t u;
    std::memcpy(&u, &f, 4);
    return u;
  };
  std::vector<std::pair<std::uint64_t, std::size_t>> by_level, by_rank;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const std::uint64_t k = orb::level_key(c[i].level, bits(c[i].response), c[i].lx, c[i].ly);
    by_level.push_back({k, i});
    by_rank.push_back({orb::rank_key(k), i});
    const orb::KeyFields f = orb::decode_rank_key(orb::rank_key(k));
    ASSERT_EQ(f.level, c[i].level);
    ASSERT_EQ(f.x, c[i].lx);
    ASSERT_EQ(f.y, c[i].ly);
    ASSERT_EQ(f.response_bits, bits(c[i].response));
  }
  std::sort(by_level.begin(), by_level.end());
  for (std::size_t i = 1; i < by_level.size(); ++i) {
    const orb::Candidate &a = c[by_level[i - 1].second], &b = c[by_level[i].second];
    ASSERT_LE(a.level, b.level);
    if (a.level == b.level) {
      ASSERT_FALSE(orb::stronger(b, a)) << i;
    }
  }
  std::sort(by_rank.begin(), by_rank.end());
  std::vector<orb::Candidate> expected = c;
  std::stable_sort(expected.begin(), expected.end(), orb::stronger);
  for (std::size_t i = 0; i < c.size(); ++i) {
    const orb::Candidate& got = c[by_rank[i].second];
    ASSERT_FALSE(orb::stronger(got, expected[i]) || orb::stronger(expected[i], got)) << i;
  }
}

// The whole portable extractor against the cv::ORB one: a rendered flight
// registered with each, accuracy against the truth within 10 %.
TEST(PortableOrb, RegistersAFlightAsWellAsCvOrb) {
  const testing::FlightScore cv = testing::score_flight(make_feature_extractor(testing::flight_orb_options(), Backend::Cpu), "cv::ORB");
  const testing::FlightScore ours = testing::score_flight(make_portable_orb_extractor(testing::flight_orb_options()), "portable", 900);
  testing::expect_as_good(ours, cv);
}

// The same on small frames (480x270), where the coarse levels are a few
// dozen pixels across: resampled each from the level before (as cv::ORB
// does), not all from the frame, they keep their corners in place (from the
// frame, the local p95 was 1.21 px against cv::ORB's 0.29).
TEST(PortableOrb, RegistersASmallFlightAsWellAsCvOrb) {
  const testing::FlightScore cv =
      testing::score_flight(make_feature_extractor(testing::flight_orb_options(), Backend::Cpu), "cv::ORB", 0, 480, 270);
  const testing::FlightScore ours =
      testing::score_flight(make_portable_orb_extractor(testing::flight_orb_options()), "portable", 300, 480, 270);
  testing::expect_as_good(ours, cv);
}

// The grid selection against its rule written out plainly (weak corners
// only in cells short of a quarter of their quota; up to the quota per cell
// by strength; the rest by strength; at most max_features; stronger order),
// on random candidates crowded into some cells and missing from others.
TEST(OrbSelect, GridSelectionFollowsItsRule) {
  std::mt19937 rng(5);
  for (int round = 0; round < 20; ++round) {
    OrbOptions o;
    o.max_features = 200 + round * 37;
    o.grid_cols = 1 + round % 8;
    o.grid_rows = 1 + round % 5;
    const int w = 640, h = 480;
    std::vector<orb::Candidate> c;
    const int n = 500 + int(rng() % 4000);
    for (int i = 0; i < n; ++i) {
      // A quarter of the frame holds most corners.
      const bool crowd = rng() % 4 != 0;
      const float x = std::uniform_real_distribution<float>(0, crowd ? w / 3.0f : float(w))(rng);
      const float y = std::uniform_real_distribution<float>(0, crowd ? h / 3.0f : float(h))(rng);
      const int fast = o.min_fast_threshold + 1 + int(rng() % 40);
      c.push_back({x, y, i % 997, i / 997, int(rng() % 8), fast, std::uniform_real_distribution<float>(0, 1)(rng)});
    }
    std::sort(c.begin(), c.end(), orb::stronger);
    std::vector<orb::Candidate> got;
    orb::select_candidates(o, w, h, c, got);

    const int cells = o.grid_cols * o.grid_rows, quota = std::max(1, o.max_features / cells);
    auto cell_of = [&](const orb::Candidate& k) {
      const int cx = std::min(o.grid_cols - 1, int(k.x / (float(w) / o.grid_cols)));
      const int cy = std::min(o.grid_rows - 1, int(k.y / (float(h) / o.grid_rows)));
      return cy * o.grid_cols + cx;
    };
    std::vector<int> strong(cells, 0), per_cell(cells, 0);
    for (const auto& k : c)
      if (k.fast > o.fast_threshold) ++strong[cell_of(k)];
    std::vector<orb::Candidate> admitted, want, rest;
    for (const auto& k : c)
      if (k.fast > o.fast_threshold || strong[cell_of(k)] * 4 < quota) admitted.push_back(k);
    for (const auto& k : admitted) {
      if (want.size() >= std::size_t(o.max_features)) break;
      if (per_cell[cell_of(k)] < quota) {
        ++per_cell[cell_of(k)];
        want.push_back(k);
      } else {
        rest.push_back(k);
      }
    }
    for (const auto& k : rest)
      if (want.size() < std::size_t(o.max_features)) want.push_back(k);
    std::sort(want.begin(), want.end(), orb::stronger);

    ASSERT_EQ(got.size(), want.size()) << "round " << round;
    for (std::size_t i = 0; i < got.size(); ++i) {
      ASSERT_EQ(got[i].lx, want[i].lx) << "round " << round << " rank " << i;
      ASSERT_EQ(got[i].ly, want[i].ly) << "round " << round << " rank " << i;
      ASSERT_EQ(got[i].level, want[i].level) << "round " << round << " rank " << i;
    }
    EXPECT_LE(got.size(), std::size_t(o.max_features));
  }
}

}  // namespace
}  // namespace aeromosaic
