#include "canvas.h"

#include <cstdio>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "json.h"
#include "mosaic.h"
#include "test_util.h"

namespace aeromosaic {
namespace {

Eigen::Matrix3d translation(double x, double y) {
  Eigen::Matrix3d T = Eigen::Matrix3d::Identity();
  T(0, 2) = x;
  T(1, 2) = y;
  return T;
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
  Canvas c(CanvasOptions{64, std::size_t(1) << 30, BlendMode::Overwrite});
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

TEST(Canvas, MemoryLimitRefusesNewTilesAndKeepsOld) {
  CanvasOptions o;
  o.tile_size = 64;
  o.memory_limit = 4 * (64 * 64 * 7);  // four tiles
  Canvas c(o);
  const cv::Mat frame(64, 64, CV_8UC3, cv::Scalar(1, 2, 3));
  for (int i = 0; i < 10; ++i) c.warp(frame, translation(64.0 * i, 0));
  EXPECT_EQ(c.tiles(), 4u);
  EXPECT_TRUE(c.limit_reached());
  EXPECT_LE(c.memory_bytes(), o.memory_limit);
  const WarpStats s = c.warp(frame, translation(0, 0));  // an existing tile still blends
  EXPECT_EQ(s.tiles_refused, 0);
  EXPECT_EQ(s.tiles_touched, 1);
}

TEST(Canvas, FeatherBlendsAndOverwriteReplaces) {
  const cv::Mat a(100, 100, CV_8UC3, cv::Scalar(0, 0, 0)), b(100, 100, CV_8UC3, cv::Scalar(200, 200, 200));
  for (BlendMode m : {BlendMode::Overwrite, BlendMode::Feather}) {
    Canvas c(CanvasOptions{128, std::size_t(1) << 30, m});
    c.warp(a, translation(0, 0));
    c.warp(b, translation(0, 0));
    const int v = c.compose().at<cv::Vec4b>(50, 50)[0];
    EXPECT_NEAR(v, m == BlendMode::Overwrite ? 200 : 100, 2) << to_string(m);
  }
}

TEST(Canvas, PreviewFitsTheWholeMosaic) {
  Canvas c(CanvasOptions{128, std::size_t(1) << 30, BlendMode::Overwrite});
  const cv::Mat frame(100, 400, CV_8UC3, cv::Scalar(0, 255, 0));
  c.warp(frame, translation(0, 0));
  cv::Mat preview(200, 200, CV_8UC4);
  c.render_preview(preview);
  // 400 x 100 fitted into 200 x 200: 200 x 50 centred.
  EXPECT_EQ(preview.at<cv::Vec4b>(100, 100)[1], 255);
  EXPECT_EQ(preview.at<cv::Vec4b>(20, 100)[1], 0);
  EXPECT_EQ(preview.at<cv::Vec4b>(180, 100)[1], 0);
}

TEST(Mosaic, ExportIsAtomicWithSidecarAndSegmentsSideBySide) {
  Mosaic m(CanvasOptions{128, std::size_t(1) << 30, BlendMode::Feather});
  const cv::Mat frame(100, 150, CV_8UC3, cv::Scalar(9, 9, 9));
  m.add(frame, 0, Eigen::Matrix3d::Identity());
  m.add(frame, 0, translation(50, 10));
  m.add(frame, 1, Eigen::Matrix3d::Identity());  // a new segment, its own world
  EXPECT_GE(m.segment_offset(1).x(), 200.0) << "placed right of segment 0";
  const std::string path = temp_path("mosaic.png");
  ASSERT_EQ(m.export_to(path), 1.0);
  const cv::Mat img = cv::imread(path, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.channels(), 4);
  EXPECT_EQ(img.cols, m.canvas().bounds().width());
  std::ifstream in(path + ".json");
  std::stringstream s;
  s << in.rdbuf();
  JsonValue v;
  ASSERT_TRUE(parse_json(s.str(), v)) << s.str();
  EXPECT_EQ(v.find("width")->number, img.cols);
  EXPECT_EQ(v.find("segments")->array.size(), 2u);
  EXPECT_EQ(v.find("frames_stitched")->number, 3);
  std::remove(path.c_str());
  std::remove((path + ".json").c_str());
  Mosaic empty;
  EXPECT_EQ(empty.export_to(temp_path("never.png")), 0.0);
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
  std::remove(path.c_str());
  std::remove((path + ".json").c_str());
}

TEST(Canvas, AtomicWritesFailCleanly) {
  EXPECT_THROW(write_image_atomic("/nonexistent-dir/x.png", cv::Mat(4, 4, CV_8UC3)), std::runtime_error);
  EXPECT_THROW(check_writable("/nonexistent-dir/x.png"), std::runtime_error);
  EXPECT_NO_THROW(check_writable(temp_path("ok.png")));
  EXPECT_THROW(write_image_atomic(temp_path("x.unknownext"), cv::Mat(4, 4, CV_8UC3)), std::runtime_error);
}

}  // namespace
}  // namespace aeromosaic
