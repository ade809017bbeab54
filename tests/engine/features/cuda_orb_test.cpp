// The CUDA ORB extractor against the portable one, whose stages it runs:
// the same keypoints, the same descriptors (a pattern point on a rounding
// boundary of the angle may flip a bit), frames on the device alike, and a
// flight registered as well as with cv::ORB. Skips without a GPU.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <random>
#include <set>

#include "core/backend.h"
#include "flight_score.h"
#include "features/orb.h"
#include "same_features.h"
#include "test_util.h"

#include "gpu.h"

#ifdef AEROMOSAIC_HAVE_CUDA
#include "aeromosaic_cuda.h"
#include "cuda_orb.h"
#endif

namespace aeromosaic {
namespace {

#ifdef AEROMOSAIC_HAVE_CUDA

struct Case {
  const char* name;
  int x, y, w, h;
  OrbOptions options;
};

std::vector<Case> cases() {
  std::vector<Case> c;
  c.push_back({"640x360", 100, 200, 640, 360, {}});
  c.push_back({"1001x563 odd", 900, 300, 1001, 563, {}});
  c.push_back({"1920x1080", 200, 900, 1920, 1080, {}});
  OrbOptions no_grid;
  no_grid.grid = false;
  no_grid.max_features = 5000;
  c.push_back({"1280x720 no grid", 400, 100, 1280, 720, no_grid});
  OrbOptions one_level;
  one_level.n_levels = 1;
  one_level.fast_threshold = 12;
  c.push_back({"800x600 one level", 1500, 1500, 800, 600, one_level});
  OrbOptions fine;
  fine.scale_factor = 1.1f;
  fine.n_levels = 12;
  fine.max_features = 3000;
  fine.grid_cols = 16;
  fine.grid_rows = 9;
  c.push_back({"1600x900 12 levels", 50, 50, 1600, 900, fine});
  return c;
}

GPU_TEST(CudaOrb, SameFeaturesAsThePortableExtractor) {
  for (const Case& c : cases()) {
    const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(c.x, c.y, c.w, c.h)));
    Features cpu, gpu;
    make_portable_orb_extractor(c.options)->extract(testing::gray_view(g), cpu);
    auto ex = make_feature_extractor(c.options, Backend::Cuda);
    ASSERT_EQ(ex->backend(), Backend::Cuda);
    ex->extract(testing::gray_view(g), gpu);
    expect_same_features(cpu, gpu, c.name);
    // Again on the same extractor: buffers reused, the same result.
    Features again;
    ex->extract(testing::gray_view(g), again);
    ASSERT_EQ(again.descriptor_words, gpu.descriptor_words) << c.name;
  }
}

// A patch repeated over the frame: every repeat's corners have the same
// Harris responses, so the caps cut through runs of equal strength (one
// strength bin holding hundreds of equal candidates) and row and column
// decide, as on the host.
GPU_TEST(CudaOrb, EqualResponsesAreCutAsOnTheHost) {
  const cv::Mat patch = testing::to_gray(testing::terrain()(cv::Rect(600, 400, 64, 48)));
  cv::Mat tiled;
  cv::repeat(patch, 24, 24, tiled);  // 1536x1152
  Features cpu, gpu;
  make_portable_orb_extractor(OrbOptions{})->extract(testing::gray_view(tiled), cpu);
  make_feature_extractor(OrbOptions{}, Backend::Cuda)->extract(testing::gray_view(tiled), gpu);
  ASSERT_GT(cpu.size(), 1000u);
  expect_same_features(cpu, gpu, "repeated patch");
}

// A small patch repeated over the frame puts thousands of equal responses
// into one strength bin, more than the caps' sort has places for at first:
// the frame is sorted again with room, gives the host's features, and so
// does a frame after it.
GPU_TEST(CudaOrb, ACrowdedStrengthBinIsSortedAgain) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(700, 700, 1280, 720)));
  const cv::Mat patch = testing::to_gray(testing::terrain()(cv::Rect(600, 400, 16, 16)));
  cv::Mat tiled;
  cv::repeat(patch, 96, 128, tiled);  // 2048x1536: 12288 repeats
  CudaOrb orb{OrbOptions{}};
  Features first, crowded, after, cpu;
  orb.extract(g.data, g.cols, g.rows, g.step[0], false, first);
  const int places = orb.device().sort_places();
  ASSERT_GT(places, 0);
  orb.extract(tiled.data, tiled.cols, tiled.rows, tiled.step[0], false, crowded);
  EXPECT_GT(orb.device().sort_places(), places);
  make_portable_orb_extractor(OrbOptions{})->extract(testing::gray_view(tiled), cpu);
  ASSERT_GT(cpu.size(), 1000u);
  expect_same_features(cpu, crowded, "crowded bin");
  orb.extract(g.data, g.cols, g.rows, g.step[0], false, after);
  EXPECT_EQ(first.descriptor_words, after.descriptor_words);
  ASSERT_EQ(first.size(), after.size());
}

GPU_TEST(CudaOrb, RowStrideIsHonoured) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(300, 300, 1100, 700)));
  cv::Mat wide(g.rows, g.cols + 37, CV_8UC1, cv::Scalar(0));
  g.copyTo(wide(cv::Rect(0, 0, g.cols, g.rows)));
  const GrayView padded{wide.data, g.cols, g.rows, wide.step[0]};
  Features cpu, gpu;
  make_portable_orb_extractor(OrbOptions{})->extract(testing::gray_view(g), cpu);
  make_feature_extractor(OrbOptions{}, Backend::Cuda)->extract(padded, gpu);
  expect_same_features(cpu, gpu, "stride");
}

// A frame already on the device gives the same features as from the host,
// and the descriptors left on the device feed the CUDA matcher directly.
GPU_TEST(CudaOrb, FrameAndDescriptorsStayOnTheDevice) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(700, 700, 1280, 720)));
  CudaOrb orb{OrbOptions{}};
  Features from_host, from_device;
  orb.extract(g.data, g.cols, g.rows, g.step[0], false, from_host);
  cuda::DeviceFrame frame;
  frame.upload(g.data, g.cols, g.rows, g.step[0]);
  orb.extract(frame.data(), g.cols, g.rows, frame.pitch(), true, from_device);
  ASSERT_EQ(from_host.descriptor_words, from_device.descriptor_words);
  ASSERT_EQ(from_host.size(), from_device.size());
  for (std::size_t i = 0; i < from_host.size(); ++i) {
    ASSERT_EQ(from_host.keypoints[i].x, from_device.keypoints[i].x);
    ASSERT_EQ(from_host.keypoints[i].angle, from_device.keypoints[i].angle);
  }
  cuda::DeviceMatcher resident, uploaded;
  resident.train(from_device.device.words, from_device.size(), 8, true);
  uploaded.train(from_device.descriptor_words.data(), from_device.size(), 8);
  std::vector<std::uint32_t> o1, i1, o2, i2;
  resident.download_tables(o1, i1);
  uploaded.download_tables(o2, i2);
  EXPECT_EQ(o1, o2);
  EXPECT_EQ(i1, i2);
  std::vector<cuda::Nearest> a, b;
  resident.search_hash(from_device.device.words, from_device.size(), a, true);
  uploaded.search_hash(from_device.descriptor_words.data(), from_device.size(), b);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t q = 0; q < a.size(); ++q) {
    ASSERT_EQ(a[q].index1, b[q].index1);
    ASSERT_EQ(a[q].distance1, 0) << "a descriptor is its own nearest";
  }
}

// A frame handed over in device memory while its producer is still writing
// it on the default stream (where a GstCuda element of GStreamer 1.22
// writes; the extractor's stream is non-blocking): the features are those of
// the frame as written, not of the black it held under a 200 ms kernel.
GPU_TEST(CudaOrb, AFrameStillBeingWrittenIsReadOnceWritten) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(300, 500, 1280, 720)));
  auto extractor = make_feature_extractor(OrbOptions{}, Backend::Cuda);
  Features expected, got;
  extractor->extract(testing::gray_view(g), expected);
  ASSERT_GT(expected.size(), 1000u);
  cuda::DeviceFrame frame;
  const cv::Mat black = cv::Mat::zeros(g.size(), CV_8UC1);
  frame.upload(black.data, black.cols, black.rows, black.step[0]);
  std::uint8_t* staged = static_cast<std::uint8_t*>(cuda::pinned_alloc(frame.pitch() * g.rows));
  for (int r = 0; r < g.rows; ++r) std::memcpy(staged + r * frame.pitch(), g.ptr(r), g.cols);
  cuda::write_behind_a_long_kernel(const_cast<std::uint8_t*>(frame.data()), staged, frame.pitch() * g.rows, 200.0f);
  // The race a reader that does not wait meets: the frame is still black.
  std::vector<std::uint8_t> seen(frame.pitch() * g.rows, 1);
  cuda::read_without_waiting(seen.data(), frame.data(), seen.size());
  EXPECT_EQ(*std::max_element(seen.begin(), seen.end()), 0) << "the producer had finished already: no race shown";
  extractor->extract_device({frame.data(), g.cols, g.rows, frame.pitch()}, nullptr, got);
  cuda::pinned_free(staged);
  expect_same_features(expected, got, "written behind a long kernel");
}

// The device's grid selection against the host's on random candidates:
// crowded cells and empty ones, weak corners, the limit reached in the
// first pass or the second, the grid off, counts that are no multiple of 32
// and tens of thousands of candidates.
GPU_TEST(CudaOrb, GridSelectionOnTheDeviceChoosesAsTheHost) {
  std::mt19937 rng(11);
  for (int round = 0; round < 24; ++round) {
    OrbOptions o;
    o.max_features = round % 6 == 5 ? 16 : 100 + round * 97;
    o.grid = round % 7 != 3;
    o.grid_cols = 1 + (round * 5) % 64;
    o.grid_rows = 1 + (round * 3) % 40;
    const int w = 1280 + round * 31, h = 720 + round * 17;
    const orb::Pyramid p = orb::plan_pyramid(o, w, h);
    const int n = round == 0 ? 1 : round == 1 ? 31 : 33 + int(rng() % (round % 4 == 0 ? 40000 : 6000));
    std::set<std::uint64_t> seen;
    std::vector<orb::Candidate> c;
    while (int(c.size()) < n) {
      const int level = int(rng() % unsigned(p.levels));
      // Most corners crowd a corner of the frame.
      const bool crowd = rng() % 4 != 0;
      const int lx = int(rng() % unsigned(crowd ? p.width[level] / 4 : p.width[level]));
      const int ly = int(rng() % unsigned(crowd ? p.height[level] / 4 : p.height[level]));
      if (!seen.insert((std::uint64_t(level) << 32) | (std::uint64_t(ly) << 16) | std::uint64_t(lx)).second) continue;
      const int fast = o.min_fast_threshold + 1 + int(rng() % 40);
      c.push_back(orb::make_candidate(p, level, lx, ly, fast, std::uniform_real_distribution<float>(0, 1)(rng)));
    }
    std::sort(c.begin(), c.end(), orb::stronger);
    auto key_of = [](const orb::Candidate& k) {
      std::uint32_t bits;
      std::memcpy(&bits, &k.response, 4);
      return orb::rank_key(orb::level_key(k.level, bits, k.lx, k.ly));
    };
    std::vector<std::uint64_t> keys;
    std::vector<std::uint8_t> fast;
    for (const orb::Candidate& k : c) {
      keys.push_back(key_of(k));
      fast.push_back(std::uint8_t(k.fast));
    }
    std::vector<orb::Candidate> want;
    orb::select_candidates(o, w, h, c, want);
    std::vector<std::uint64_t> got;
    cuda::select_on_device(p, orb::plan_grid(o, w, h), keys, fast, got);
    ASSERT_EQ(got.size(), want.size()) << "round " << round << ", " << n << " candidates";
    for (std::size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i], key_of(want[i])) << "round " << round << " rank " << i;
  }
}

GPU_TEST(CudaOrb, FeaturelessAndTinyFramesGiveNothing) {
  auto ex = make_feature_extractor(OrbOptions{}, Backend::Cuda);
  Features f;
  const cv::Mat black(480, 640, CV_8UC1, cv::Scalar(0));
  ex->extract(testing::gray_view(black), f);
  EXPECT_EQ(f.size(), 0u);
  const cv::Mat tiny = testing::to_gray(testing::terrain()(cv::Rect(0, 0, 40, 30)));
  ex->extract(testing::gray_view(tiny), f);
  EXPECT_EQ(f.size(), 0u);
  EXPECT_EQ(f.width, 40);
  // And a textured frame after them still works.
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(0, 0, 640, 360)));
  ex->extract(testing::gray_view(g), f);
  EXPECT_GT(f.size(), 1000u);
}

GPU_TEST(CudaOrb, RegistersAFlightAsWellAsCvOrb) {
  const testing::FlightScore cv = testing::score_flight(make_feature_extractor(testing::flight_orb_options(), Backend::Cpu), "cv::ORB");
  const testing::FlightScore ours =
      testing::score_flight(make_feature_extractor(testing::flight_orb_options(), Backend::Cuda), "CUDA ORB", 900);
  testing::expect_as_good(ours, cv);
}

#endif  // AEROMOSAIC_HAVE_CUDA

// Every build: auto is cv::ORB, and without a device the CUDA extractor is
// a clear error.
TEST(CudaOrb, AutoIsCudaWhereAvailableAndCudaWithoutADeviceIsAClearError) {
  EXPECT_EQ(make_feature_extractor(OrbOptions{}, Backend::Auto)->backend(),
            cuda_available() ? Backend::Cuda : Backend::Cpu);
  if (cuda_available()) GTEST_SKIP() << "a CUDA device is present";
  EXPECT_THROW(make_feature_extractor(OrbOptions{}, Backend::Cuda), std::runtime_error);
}

}  // namespace
}  // namespace aeromosaic
