#include "core/files.h"
#include "mosaic/canvas.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "io/json.h"
#include "mosaic/mosaic.h"
#include "test_util.h"
#include "mosaic/tile_device.h"

namespace aeromosaic {
namespace {

using testing::translation;

CanvasOptions opts(int tile, std::size_t limit, BlendMode blend) {
  CanvasOptions o;
  o.tile_size = tile;
  o.memory_limit = limit;
  o.blend = blend;
  return o;
}

std::string temp_path(const std::string& name) {
  return ::testing::TempDir() + "aeromosaic-" + std::to_string(::getpid()) + "-" + name;
}

TEST(Canvas, MemoryFollowsCoveredAreaNotBoundingBox) {
  CanvasOptions o;
  o.tile_size = 256;
  Canvas c(o);
  const cv::Mat frame(200, 200, CV_8UC3, cv::Scalar(10, 20, 30));
  c.warp(frame, translation(10, 10));
  c.warp(frame, translation(256 * 400 + 10, 256 * 200 + 10));  // far away, diagonal
  EXPECT_EQ(c.tiles(), 2u) << "two small frames, two tiles, whatever the box";
  EXPECT_EQ(c.bounds().width(), 256 * 400 + 200);
}

TEST(Canvas, WarpPlacesPixelsExactlyAndNegativeCoordinatesWork) {
  Canvas c(opts(64, std::size_t(1) << 30, BlendMode::Overwrite));
  cv::Mat frame(50, 80, CV_8UC3, cv::Scalar(0, 0, 0));
  frame(cv::Rect(10, 20, 5, 5)).setTo(cv::Scalar(255, 255, 255));
  c.warp(frame, translation(-100, -37));
  const WorldRect b = c.bounds();
  EXPECT_EQ(b.x0, -100);
  EXPECT_EQ(b.y0, -37);
  const cv::Mat img = c.compose();
  ASSERT_EQ(img.cols, 80);
  ASSERT_EQ(img.rows, 50);
  EXPECT_EQ(img.at<cv::Vec4b>(22, 12), cv::Vec4b(255, 255, 255, 255));
  EXPECT_EQ(img.at<cv::Vec4b>(5, 5), cv::Vec4b(0, 0, 0, 255));
}

// A textured frame, so that a wrong tile read back would show.
cv::Mat texture(int w, int h, int seed) {
  cv::Mat m(h, w, CV_8UC3);
  cv::RNG rng(static_cast<std::uint64_t>(seed));
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

// One frame on an empty canvas, against cv::warpPerspective of the frame
// and of its feather weights over the whole box at once: every pixel whose
// weight reaches the blend's 0.5 is covered with the warped colour, every
// other one not. The canvas warps each tile only where the frame can reach
// it, so the frames are turned, tilted and magnified (a world pixel smaller
// than a frame pixel) to press on that reach.
TEST(Canvas, EachTileGetsWhatAWarpOfTheWholeBoxGives) {
  const cv::Mat terrain = testing::terrain();
  for (const double magnify : {1.0, 3.3})
    for (const double tilt : {0.0, 4e-4}) {
      const cv::Mat frame = terrain(cv::Rect(500, 400, 160, 120)).clone();
      const double a = 0.6;
      Eigen::Matrix3d H;
      H << magnify * std::cos(a), -magnify * std::sin(a), 300.3, magnify * std::sin(a), magnify * std::cos(a), 17.7,
          tilt, 0.5 * tilt, 1.0;
      Canvas c(opts(64, std::size_t(1) << 30, BlendMode::Feather));
      ASSERT_GT(c.warp(frame, H).tiles_touched, 0);
      const WorldRect b = c.bounds();
      const cv::Mat got = c.compose();
      // The same box by one warp.
      Eigen::Matrix3d shift = Eigen::Matrix3d::Identity();
      shift(0, 2) = -double(b.x0);
      shift(1, 2) = -double(b.y0);
      const Eigen::Matrix3d M = shift * H;
      cv::Mat Mcv(3, 3, CV_64F);
      for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 3; ++k) Mcv.at<double>(r, k) = M(r, k);
      cv::Mat weights(frame.size(), CV_32FC1);
      for (int y = 0; y < frame.rows; ++y)
        for (int x = 0; x < frame.cols; ++x)
          weights.at<float>(y, x) = 1.f + float(std::min({x, y, frame.cols - 1 - x, frame.rows - 1 - y}));
      cv::Mat colour, weight;
      cv::warpPerspective(frame, colour, Mcv, got.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
      cv::warpPerspective(weights, weight, Mcv, got.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
      int covered = 0, coverage_differs = 0, colour_differs = 0;
      for (int y = 0; y < got.rows; ++y)
        for (int x = 0; x < got.cols; ++x) {
          const bool expect = weight.at<float>(y, x) >= 0.5f;
          const cv::Vec4b g = got.at<cv::Vec4b>(y, x);
          covered += expect;
          if (expect != (g[3] != 0)) ++coverage_differs;
          const cv::Vec3b e = colour.at<cv::Vec3b>(y, x);
          if (expect && g[3] && cv::Vec3b(g[0], g[1], g[2]) != e) ++colour_differs;
        }
      std::printf("[ whole box ] magnify %.1f tilt %g: %d covered, coverage differs at %d, colour at %d\n", magnify, tilt, covered, coverage_differs, colour_differs);
      EXPECT_GT(covered, int(0.7 * magnify * magnify * double(frame.total())));
      // Measured: not a pixel differs. A coordinate that rounds the other
      // way to 1/32 px (the tile's own origin shifts the arithmetic) could
      // flip a pixel on the rim or its colour by a level: no more than that.
      EXPECT_LE(coverage_differs, covered / 20000 + 1) << "magnify " << magnify << " tilt " << tilt;
      EXPECT_LE(colour_differs, covered / 20000 + 1) << "magnify " << magnify << " tilt " << tilt;
    }
}

TEST(Canvas, MemoryLimitSpillsToDiskAndLosesNothing) {
  // The same flight on an unlimited canvas and on one that holds four tiles:
  // the second spills and reads back, and must end bit-identical.
  Canvas full(opts(64, std::size_t(1) << 30, BlendMode::Feather));
  CanvasOptions o = opts(64, 4 * (64 * 64 * 7) + 4096, BlendMode::Feather);
  o.spill_dir = ::testing::TempDir();
  Canvas small(o);
  int spilled = 0, loaded = 0;
  for (int i = 0; i < 40; ++i) {
    // Out along a line and back over the same ground.
    const double x = 37.0 * (i < 20 ? i : 40 - i), y = 11.0 * (i % 5);
    const cv::Mat f = texture(90, 70, i);
    full.warp(f, translation(x, y));
    const WarpStats s = small.warp(f, translation(x, y));
    spilled += s.tiles_spilled;
    loaded += s.tiles_loaded;
    ASSERT_LE(small.memory_bytes(), o.memory_limit) << "frame " << i;
  }
  EXPECT_GT(spilled, 0);
  EXPECT_GT(loaded, 0) << "the way back lands on spilled tiles";
  EXPECT_TRUE(small.limit_reached());
  EXPECT_EQ(small.tiles(), full.tiles());
  EXPECT_GT(small.spilled_tiles(), 0u);
  const cv::Mat a = full.compose(), b = small.compose();
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << "spilled tiles come back exactly";
  cv::Mat pa(120, 160, CV_8UC3), pb(120, 160, CV_8UC3);
  full.render_preview(pa);
  small.render_preview(pb);
  EXPECT_EQ(cv::norm(pa, pb, cv::NORM_INF), 0.0) << "preview with tiles read back";
  // At 1/10 and 1/40 the spilled tiles are drawn from the thumbnails they
  // kept (1/8 of their side and below), at 1/3 and 0.6 from their pixels
  // read back and halved: either way the very levels a resident tile draws
  // from.
  for (double scale : {0.6, 0.3, 0.1, 0.025}) {
    const cv::Size size(int(full.bounds().width() * scale), int(full.bounds().height() * scale));
    cv::Mat ta(size, CV_8UC3, cv::Scalar::all(0)), tb(size, CV_8UC3, cv::Scalar::all(0));
    full.render_region(full.bounds(), scale, cv::Point2d(0, 0), ta);
    small.render_region(small.bounds(), scale, cv::Point2d(0, 0), tb);
    EXPECT_EQ(cv::norm(ta, tb, cv::NORM_INF), 0.0) << "preview of spilled tiles, " << scale;
  }
}

TEST(Canvas, SpillToAnUnusableFolderIsAClearError) {
  CanvasOptions o = opts(64, 64 * 64 * 7 + 1024, BlendMode::Overwrite);
  o.spill_dir = "/nonexistent-dir";
  Canvas c(o);
  const cv::Mat f = texture(64, 64, 1);
  c.warp(f, translation(0, 0));
  try {
    c.warp(f, translation(1000, 0));
    FAIL() << "no spill file can be made there";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir"), std::string::npos) << e.what();
  }
  EXPECT_EQ(c.compose().at<cv::Vec4b>(5, 5)[3], 255) << "what was stitched is still there";
}

TEST(Canvas, FeatherBlendsAndOverwriteReplaces) {
  const cv::Mat a(100, 100, CV_8UC3, cv::Scalar(0, 0, 0)), b(100, 100, CV_8UC3, cv::Scalar(200, 200, 200));
  for (BlendMode m : {BlendMode::Overwrite, BlendMode::Feather}) {
    Canvas c(opts(128, std::size_t(1) << 30, m));
    c.warp(a, translation(0, 0));
    c.warp(b, translation(0, 0));
    const int v = c.compose().at<cv::Vec4b>(50, 50)[0];
    EXPECT_NEAR(v, m == BlendMode::Overwrite ? 200 : 100, 2) << to_string(m);
  }
}

// The row blend the CPU canvas uses (16 pixels at a time where it can) is
// blend_pixel to the bit: every byte and weight alike, on rows of every
// length around the vector width, with empty pixels, samples under the 0.5
// cut, exactly at it, and weights at the cap.
TEST(Canvas, RowBlendIsBlendPixelToTheBit) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> byte(0, 255), pick(0, 9);
  std::uniform_real_distribution<float> real(0.f, 400.f);
  for (const BlendMode mode : {BlendMode::Feather, BlendMode::Overwrite, BlendMode::Nadir}) {
    for (int n = 0; n <= 70; ++n) {
      std::vector<std::uint8_t> colour(3 * n), sample(3 * n);
      std::vector<float> weight(n), a(n);
      for (auto& c : colour) c = static_cast<std::uint8_t>(byte(rng));
      for (auto& c : sample) c = static_cast<std::uint8_t>(byte(rng));
      for (int i = 0; i < n; ++i) {
        const int w = pick(rng), k = pick(rng);
        weight[i] = w < 3 ? 0.f : w == 3 ? 1e6f : w == 4 ? 1e-3f : real(rng);
        // Nadir: scores close to the tile's too (inside the seam band).
        a[i] = k == 0 ? 0.f : k == 1 ? 0.49999f : k == 2 ? 0.5f : k == 3 ? 1.f
             : k == 4 ? weight[i] + (real(rng) - 200.f) / 8.f : real(rng);
      }
      std::vector<std::uint8_t> c_row = colour, c_px = colour;
      std::vector<float> w_row = weight, w_px = weight;
      blend_row(c_row.data(), w_row.data(), sample.data(), a.data(), n, mode);
      for (int i = 0; i < n; ++i) blend_pixel(&c_px[3 * i], w_px[i], &sample[3 * i], a[i], mode);
      ASSERT_EQ(c_row, c_px) << "row of " << n << ", " << to_string(mode);
      for (int i = 0; i < n; ++i)
        ASSERT_EQ(std::memcmp(&w_row[i], &w_px[i], sizeof(float)), 0) << "weight " << i << " of a row of " << n;
    }
  }
}

TEST(Canvas, RowMapIsWarpPointToTheBit) {
  // Tile px -> frame px: shifts by fractions of 1/32 px, rotation and
  // scale, tilt, and a tilt whose horizon crosses the rows (Z <= 0 there).
  std::vector<Eigen::Matrix3d> maps;
  maps.push_back(translation(-3.015625, 2.5));
  maps.push_back(translation(-40.0, -7.3));
  for (const double tilt : {0.0, 3e-3, -2e-2}) {
    Eigen::Matrix3d m;
    m << 0.83 * std::cos(0.7), -0.83 * std::sin(0.7), 21.7, 0.83 * std::sin(0.7), 0.83 * std::cos(0.7), -9.1, tilt,
        0.4 * tilt, 1.0;
    maps.push_back(m);
  }
  int drawn = 0, outside = 0;
  for (const cv::Size frame : {cv::Size(160, 120), cv::Size(37, 5)}) {
    for (const Eigen::Matrix3d& M : maps) {
      double m[9];
      for (int i = 0; i < 9; ++i) m[i] = M(i / 3, i % 3);
      for (int n = 0; n <= 70; n += 7) {
        for (int y = -3; y < 130; y += 11) {
          const int x = -19 + y % 5;
          std::vector<std::int16_t> xy(2 * n);
          std::vector<std::uint16_t> a(n);
          std::vector<float> weight(n);
          const bool counts = map_row(m, x, y, n, frame.width, frame.height, xy.data(), a.data(), weight.data());
          bool expect_counts = false;
          for (int i = 0; i < n; ++i) {
            long long qx, qy;
            float expect = 0.f;
            if (warp_point(m, x + i, y, frame.width, frame.height, qx, qy)) {
              int x0, y0;
              float w4[4];
              bilinear_taps(qx, qy, x0, y0, w4);
              expect = feather_sample(x0, y0, w4, frame.width, frame.height);
              ASSERT_EQ(xy[2 * i], x0) << "pixel " << i << " of row " << y;
              ASSERT_EQ(xy[2 * i + 1], y0) << "pixel " << i << " of row " << y;
              ASSERT_EQ(a[i], ((qy & 31) << 5) | (qx & 31)) << "pixel " << i << " of row " << y;
              ++drawn;
            } else {
              // Two pixels outside: its colour is the remap's border, 0.
              ASSERT_EQ(xy[2 * i], -2);
              ASSERT_EQ(xy[2 * i + 1], -2);
              ++outside;
            }
            ASSERT_EQ(std::memcmp(&weight[i], &expect, sizeof(float)), 0)
                << "pixel " << i << " of row " << y << ": " << weight[i] << " against " << expect;
            expect_counts = expect_counts || expect >= 0.5f;
          }
          EXPECT_EQ(counts, expect_counts) << "row " << y << " of " << n;
        }
      }
    }
  }
  EXPECT_GT(drawn, 1000);
  EXPECT_GT(outside, 1000);
}

TEST(Canvas, PreviewFitsTheWholeMosaic) {
  Canvas c(opts(128, std::size_t(1) << 30, BlendMode::Overwrite));
  const cv::Mat frame(100, 400, CV_8UC3, cv::Scalar(0, 255, 0));
  c.warp(frame, translation(0, 0));
  cv::Mat preview(200, 200, CV_8UC4);
  c.render_preview(preview);
  // 400 x 100 fitted into 200 x 200: 200 x 50 centred.
  EXPECT_EQ(preview.at<cv::Vec4b>(100, 100)[1], 255);
  EXPECT_EQ(preview.at<cv::Vec4b>(20, 100)[1], 0);
  EXPECT_EQ(preview.at<cv::Vec4b>(180, 100)[1], 0);
}

// The preview is drawn from each tile's preview levels (1/2, 1/4, 1/8) at
// small scales: at every scale it shows what cv::resize of the frame shows,
// and a tile drawn over after a render shows its new pixels in the next one.
TEST(Canvas, PreviewAtEveryScaleShowsTheMosaicAndWhatWasDrawnLast) {
  Canvas c(opts(64, std::size_t(1) << 30, BlendMode::Overwrite));
  const cv::Mat frame = testing::terrain()(cv::Rect(300, 200, 256, 192)).clone();
  c.warp(frame, translation(0, 0));  // exactly 4 x 3 tiles
  auto render = [&](double scale) {
    cv::Mat out(int(std::floor(192 * scale)), int(std::floor(256 * scale)), CV_8UC3, cv::Scalar::all(0));
    c.render_region(c.bounds(), scale, cv::Point2d(0, 0), out);
    return out;
  };
  for (double scale : {0.75, 0.5, 0.3, 0.2, 0.125, 0.1, 0.05}) {
    const cv::Mat out = render(scale);
    cv::Mat expected;
    cv::resize(frame, expected, out.size(), 0, 0, cv::INTER_AREA);
    // Per-tile resizing leaves a level or so at the seams (as drawing from
    // the full tiles does: 0 to 3.8 here).
    EXPECT_LT(cv::norm(out, expected, cv::NORM_L1) / double(out.total() * 3), 4.0) << "scale " << scale;
  }
  // Drawn over after those renders: tile (1, 1) red, tile (2, 1) blue.
  c.warp(cv::Mat(64, 64, CV_8UC3, cv::Scalar(0, 0, 255)), translation(64, 64));
  c.warp(cv::Mat(64, 64, CV_8UC3, cv::Scalar(255, 0, 0)), translation(128, 64));
  for (double scale : {0.3, 0.1, 0.04}) {
    const cv::Mat out = render(scale);
    const cv::Point red(int(96 * scale), int(96 * scale)), blue(int(160 * scale), int(96 * scale));
    EXPECT_EQ(out.at<cv::Vec3b>(red), cv::Vec3b(0, 0, 255)) << "scale " << scale;
    EXPECT_EQ(out.at<cv::Vec3b>(blue), cv::Vec3b(255, 0, 0)) << "scale " << scale;
  }
}

// Previews between frames remake the levels only where a frame drew since:
// after every frame the renders at every scale are the very pixels of a
// canvas that drew the same frames and renders only once, at the end (its
// levels made whole). Turned frames at odd offsets cover tiles in part;
// coarse scales come before fine ones so that a level made is left older
// and remade later.
TEST(Canvas, LevelsRemadeWhereFramesDrewAreTheLevelsMadeWhole) {
  Canvas live(opts(128, std::size_t(1) << 30, BlendMode::Feather));
  Canvas fresh(opts(128, std::size_t(1) << 30, BlendMode::Feather));
  const cv::Mat terrain = testing::terrain();
  auto render = [](const Canvas& c, double scale) {
    const WorldRect b = c.bounds();
    cv::Mat out(int(double(b.height()) * scale) + 1, int(double(b.width()) * scale) + 1, CV_8UC3, cv::Scalar::all(0));
    c.render_region(b, scale, cv::Point2d(0, 0), out);
    return out;
  };
  const double scales[] = {0.03, 0.2, 0.1, 0.3, 0.05, 0.13};
  for (int i = 0; i < 12; ++i) {
    const double a = 0.07 * i;
    Eigen::Matrix3d H;
    H << std::cos(a), -std::sin(a), 37.3 * i + 5.5, std::sin(a), std::cos(a), 19.1 * (i % 4) + 3.25, 0, 0, 1;
    const cv::Mat f = terrain(cv::Rect(40 * i, 30 * (i % 5), 150 + 7 * i, 110)).clone();
    live.warp(f, H);
    fresh.warp(f, H);
    // Two of the scales after each frame, in turn.
    for (int k = 0; k < 2; ++k) render(live, scales[(2 * i + k) % 6]);
  }
  for (double scale : scales) {
    const cv::Mat a = render(live, scale), b = render(fresh, scale);
    EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << "scale " << scale;
  }
}

TEST(Mosaic, ExportIsAtomicWithSidecarAndSegmentsSideBySide) {
  Mosaic m(opts(128, std::size_t(1) << 30, BlendMode::Feather));
  const cv::Mat frame(100, 150, CV_8UC3, cv::Scalar(9, 9, 9));
  m.add(frame, 0, Eigen::Matrix3d::Identity());
  m.add(frame, 0, translation(50, 10));
  m.add(frame, 1, Eigen::Matrix3d::Identity());  // a new segment, its own world
  EXPECT_GE(m.segment_offset(1).x(), 200.0) << "placed right of segment 0";
  EXPECT_EQ(m.width(), 200 + 64 + 150);
  EXPECT_EQ(m.height(), 110);
  const std::string path = temp_path("mosaic.png");
  ASSERT_EQ(m.export_to(path), 1.0);
  const cv::Mat img = cv::imread(path, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.channels(), 4);
  EXPECT_EQ(img.cols, m.width());
  const Json v = read_json_file(path + ".json");
  EXPECT_EQ(v.at("width"), img.cols);
  EXPECT_EQ(v.at("segments").size(), 2u);
  EXPECT_EQ(v.at("frames_stitched"), 3);
  std::remove(path.c_str());
  std::remove((path + ".json").c_str());
  Mosaic empty;
  EXPECT_EQ(empty.export_to(temp_path("never.png")), 0.0);
}

TEST(Mosaic, ASegmentThatGrowsLaterNeverCoversAnother) {
  Mosaic m(opts(64, std::size_t(1) << 30, BlendMode::Overwrite));
  const cv::Mat red(50, 50, CV_8UC3, cv::Scalar(0, 0, 255)), blue(50, 50, CV_8UC3, cv::Scalar(255, 0, 0));
  m.add(red, 0, Eigen::Matrix3d::Identity());
  m.add(blue, 1, Eigen::Matrix3d::Identity());
  // Segment 0 rejoined: it grows right, where segment 1 stood.
  for (int i = 1; i <= 6; ++i) m.add(red, 0, translation(40.0 * i, 0));
  const cv::Mat img = m.compose();
  ASSERT_EQ(img.cols, 290 + 64 + 50);
  const Eigen::Vector2d b = m.segment_offset(1);
  EXPECT_EQ(b.x(), 290 + 64);
  EXPECT_EQ(img.at<cv::Vec4b>(25, int(b.x()) + 25), cv::Vec4b(255, 0, 0, 255)) << "segment 1 intact";
  EXPECT_EQ(img.at<cv::Vec4b>(25, 280), cv::Vec4b(0, 0, 255, 255)) << "segment 0 grown";
  EXPECT_EQ(img.at<cv::Vec4b>(25, 300)[3], 0) << "the gap";
}

TEST(Mosaic, AKeptPreviewRedrawnWhereFramesDrewIsTheWholeRender) {
  // Three mosaics fed the same survey (two columns, then a second
  // segment; a memory limit that spills): one previews after every frame,
  // one every fifth, one only at the end. A preview redrawn where frames
  // drew since the last is the preview drawn whole, whatever the history.
  const cv::Mat terrain = testing::terrain();
  const CanvasOptions o = opts(64, std::size_t(1) << 20, BlendMode::Feather);
  Mosaic every(o), fifth(o), last(o);
  cv::Mat a(180, 320, CV_8UC3), b(180, 320, CV_8UC3), c(180, 320, CV_8UC3);
  int kept_layout = 0, frames = 0;
  std::int64_t w = 0, h = 0;
  for (int seg = 0; seg < 2; ++seg) {
    for (int i = 0; i < 24; ++i, ++frames) {
      const int col = i / 12, row = col % 2 ? 11 - i % 12 : i % 12;
      const cv::Mat frame = terrain(cv::Rect(40 + 60 * col + 300 * seg, 30 + 35 * row, 120, 90)).clone();
      Eigen::Matrix3d H = translation(60.3 * col, 35.7 * row);
      H.topLeftCorner<2, 2>() << std::cos(0.02 * i), -std::sin(0.02 * i), std::sin(0.02 * i), std::cos(0.02 * i);
      for (Mosaic* m : {&every, &fifth, &last}) m->add(frame, seg, H);
      kept_layout += every.width() == w && every.height() == h;
      w = every.width();
      h = every.height();
      every.render_preview(a);
      if (frames % 5 == 4) {
        fifth.render_preview(b);
        ASSERT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << "frame " << frames;
      }
    }
  }
  fifth.render_preview(b);
  last.render_preview(c);
  EXPECT_TRUE(every.canvas().limit_reached()) << "spilled tiles are drawn from their thumbnails";
  // Frames inside the mosaic's bounds, where the kept preview is redrawn.
  EXPECT_GE(kept_layout, 12);
  EXPECT_GT(cv::countNonZero(c.reshape(1)), int(c.total()));
  EXPECT_EQ(cv::norm(a, c, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(b, c, cv::NORM_INF), 0.0);
  // A new output size is drawn whole.
  cv::Mat small(90, 160, CV_8UC4), small_ref(90, 160, CV_8UC4);
  every.render_preview(small);
  last.render_preview(small_ref);
  EXPECT_EQ(cv::norm(small, small_ref, cv::NORM_INF), 0.0);
}

TEST(Mosaic, ABrokenTransformDrawsNothing) {
  Mosaic m;
  const cv::Mat f(50, 50, CV_8UC3, cv::Scalar(1, 2, 3));
  EXPECT_EQ(m.add(f, 0, translation(1e9, 0)).tiles_touched, 0);
  Eigen::Matrix3d nan = Eigen::Matrix3d::Identity();
  nan(0, 2) = std::nan("");
  EXPECT_EQ(m.add(f, 0, nan).tiles_touched, 0);
  EXPECT_EQ(m.frames(), 0);
  EXPECT_THROW(m.add(f, -1, Eigen::Matrix3d::Identity()), std::invalid_argument);
}

// Regression: two far-apart frames make a huge bounding box with few tiles;
// the export must not allocate the box at full resolution past the limit.
TEST(Mosaic, ExportOfAHugeBoxIsScaledToTheMemoryLimit) {
  CanvasOptions o;
  o.tile_size = 64;
  o.memory_limit = std::size_t(8) << 20;
  Mosaic m(o);
  const cv::Mat frame(64, 64, CV_8UC3, cv::Scalar(50, 100, 150));
  m.add(frame, 0, Eigen::Matrix3d::Identity());
  m.add(frame, 0, translation(64.0 * 300, 64.0 * 200));
  const double expected = m.export_scale();
  EXPECT_LT(expected, 0.5);
  const std::string path = temp_path("huge.png");
  EXPECT_DOUBLE_EQ(m.export_to(path), expected);
  const cv::Mat img = cv::imread(path, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(img.empty());
  EXPECT_LE(double(img.total()) * 4, double(o.memory_limit) * 1.01);
  EXPECT_EQ(img.at<cv::Vec4b>(1, 1), cv::Vec4b(50, 100, 150, 255)) << "covered pixels keep their colour";
  EXPECT_EQ(img.at<cv::Vec4b>(img.rows / 2, img.cols / 2)[3], 0) << "the gap stays uncovered";
  // The full resolution is not lost: the pieces hold both frames exactly.
  const Json v = read_json_file(path + ".json");
  const Json& files = v.at("full_resolution_pieces").at("files");
  ASSERT_EQ(files.size(), 2u) << "one piece per covered area, none for the empty gap";
  for (const Json& f : files) {
    const std::string file = path + ".tiles/" + f.at("file").get<std::string>();
    const cv::Mat piece = cv::imread(file, cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(piece.empty()) << file;
    const int lx = (64 * 300 + 64 - 1) - f.at("x").get<int>(), ly = (64 * 200 + 64 - 1) - f.at("y").get<int>();
    const int px = lx >= 0 && lx < piece.cols ? lx : 0, py = ly >= 0 && ly < piece.rows ? ly : 0;
    EXPECT_EQ(piece.at<cv::Vec4b>(py, px), cv::Vec4b(50, 100, 150, 255)) << file;
    std::remove(file.c_str());
  }
  ::rmdir((path + ".tiles").c_str());
  std::remove(path.c_str());
  std::remove((path + ".json").c_str());
}

TEST(Canvas, AtomicWritesFailCleanly) {
  EXPECT_THROW(write_image_atomic("/nonexistent-dir/x.png", cv::Mat(4, 4, CV_8UC3)), std::runtime_error);
  EXPECT_THROW(check_writable("/nonexistent-dir/x.png"), std::runtime_error);
  EXPECT_NO_THROW(check_writable(temp_path("ok.png")));
  EXPECT_THROW(write_image_atomic(temp_path("x.unknownext"), cv::Mat(4, 4, CV_8UC3)), std::runtime_error);
}

TEST(Canvas, ARescuedFileKeepsItsNameInTheTemporaryFolder) {
  const char* old = std::getenv("TMPDIR");
  const std::string saved = old ? old : "";
  const std::string pid = std::to_string(::getpid());
  ::setenv("TMPDIR", "/var/rescue", 1);
  EXPECT_EQ(temp_folder(), "/var/rescue");
  EXPECT_EQ(rescue_path("out/survey.v2.png"), "/var/rescue/survey.v2-" + pid + ".png");
  EXPECT_EQ(rescue_path("m.tif"), "/var/rescue/m-" + pid + ".tif");
  EXPECT_EQ(rescue_path("/data/mosaic"), "/var/rescue/mosaic-" + pid);
  ::unsetenv("TMPDIR");
  EXPECT_EQ(rescue_path("a/b/m.png"), "/tmp/m-" + pid + ".png");
  if (old) ::setenv("TMPDIR", saved.c_str(), 1);
}

TEST(Canvas, APathSplitsIntoFolderNameAndExtension) {
  const PathParts a = split_path("out/run.1/survey.v2.png");
  EXPECT_EQ(a.dir, "out/run.1/");
  EXPECT_EQ(a.base, "survey.v2.png");
  EXPECT_EQ(a.ext, ".png");
  const PathParts b = split_path("mosaic");
  EXPECT_EQ(b.dir, "");
  EXPECT_EQ(b.base, "mosaic");
  EXPECT_EQ(b.ext, "");
  const PathParts c = split_path("/m.tif");
  EXPECT_EQ(c.dir, "/");
  EXPECT_EQ(c.base, "m.tif");
  EXPECT_EQ(c.ext, ".tif");
}

}  // namespace
}  // namespace aeromosaic
