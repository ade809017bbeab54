// Issue 36: under a comma-decimal locale (LC_ALL=de_DE.UTF-8 gst-launch-1.0
// ..., or an application's std::locale::global(std::locale(""))) the files
// the engine writes are the bytes it writes under "C", valid JSON and CSV,
// and its readers read them, and files written elsewhere, exactly.
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "io/json.h"
#include "io/trajectory.h"
#include "mosaic/mosaic.h"
#include "sim/flight.h"
#include "sim/metrics.h"
#include "numeric_locale.h"

namespace aeromosaic {
namespace {

using testing::comma_decimal_point_in_force;
using testing::ScopedNumericLocale;

std::string temp_path(const std::string& name) {
  return ::testing::TempDir() + "aeromosaic-locale-" + std::to_string(::getpid()) + "-" + name;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Records with a fraction in every number that can hold one, and integers
// of more than three digits (a locale's thousands separator).
std::vector<TrajectoryRecord> flight_records() {
  std::vector<TrajectoryRecord> out;
  for (int i = 0; i < 4; ++i) {
    TrajectoryRecord r;
    r.frame = 1000 + i;
    r.pts = std::int64_t(33366666) * r.frame;
    r.status = i == 0 ? FrameStatus::NewSegment : FrameStatus::Ok;
    r.keyframe = i % 2 == 0;
    r.segment = 0;
    r.ref = 1000;
    r.features = 2345;
    r.matches = 1234 - i;
    r.inliers = 1001 - i;
    r.rms = 0.83 + 0.001 * i;
    r.model = "similarity";
    r.H_ref = std::array<double, 9>{0.99951, -0.03125, 12.5 + i, 0.03125, 0.99951, -28.906 * i, 1e-7, -2.5e-8, 1.0};
    r.H_world = std::array<double, 9>{1.0 / 3.0, 0.1, 1234.5678, -0.1, 1.0 / 3.0, -0.5 * i, 0.0, 0.0, 1.0};
    out.push_back(r);
  }
  TrajectoryRecord lost;
  lost.frame = 1004;
  lost.ref = 1003;
  lost.rms = 2.75;
  out.push_back(lost);
  return out;
}

void expect_same(const TrajectoryRecord& a, const TrajectoryRecord& b) {
  SCOPED_TRACE("frame " + std::to_string(a.frame));
  EXPECT_EQ(a.frame, b.frame);
  EXPECT_EQ(a.pts, b.pts);
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.keyframe, b.keyframe);
  EXPECT_EQ(a.segment, b.segment);
  EXPECT_EQ(a.ref, b.ref);
  EXPECT_EQ(a.features, b.features);
  EXPECT_EQ(a.matches, b.matches);
  EXPECT_EQ(a.inliers, b.inliers);
  EXPECT_EQ(a.rms, b.rms);
  EXPECT_EQ(a.model, b.model);
  EXPECT_EQ(a.H_ref, b.H_ref);
  EXPECT_EQ(a.H_world, b.H_world);
}

void write_trajectory(const std::string& path, const std::vector<TrajectoryRecord>& records) {
  TrajectoryWriter w;
  w.open(path);
  for (const TrajectoryRecord& r : records) w.write(r);
}

TEST(Locale, TrajectoryIsTheSameJsonUnderACommaDecimalPoint) {
  const std::vector<TrajectoryRecord> records = flight_records();
  const std::string c_path = temp_path("c.jsonl"), comma_path = temp_path("comma.jsonl");
  write_trajectory(c_path, records);
  std::vector<TrajectoryRecord> comma_back, c_back;
  {
    ScopedNumericLocale comma("<U002C>");
    ASSERT_TRUE(comma_decimal_point_in_force());
    write_trajectory(comma_path, records);
    comma_back = read_trajectory(comma_path);
    c_back = read_trajectory(c_path);
  }
  EXPECT_EQ(read_text(comma_path), read_text(c_path));
  ASSERT_EQ(comma_back.size(), records.size());
  ASSERT_EQ(c_back.size(), records.size());
  for (std::size_t i = 0; i < records.size(); ++i) {
    expect_same(comma_back[i], records[i]);
    expect_same(c_back[i], records[i]);
  }
  std::remove(c_path.c_str());
  std::remove(comma_path.c_str());
}

// A mosaic past its memory limit: the sidecar's scale has a fraction, and
// the pieces are listed.
CanvasOptions small_memory() {
  CanvasOptions o;
  o.tile_size = 64;
  o.memory_limit = std::size_t(1) << 20;
  return o;
}

void add_frames(Mosaic& m) {
  const cv::Mat frame(200, 300, CV_8UC3, cv::Scalar(20, 120, 220));
  for (int i = 0; i < 6; ++i) {
    Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
    H(0, 2) = 101.25 * i;
    H(1, 2) = 37.5 * i;
    m.add(frame, 0, H);
  }
}

TEST(Locale, MosaicSidecarIsTheSameJsonUnderACommaDecimalPoint) {
  Mosaic m(small_memory());
  add_frames(m);
  const double scale = m.export_scale();
  ASSERT_LT(scale, 1.0);
  ASSERT_NE(scale, std::floor(scale * 1000) / 1000) << "a scale with a long fraction";
  const std::string c_dir = temp_path("c"), comma_dir = temp_path("comma");
  std::filesystem::create_directories(c_dir);
  std::filesystem::create_directories(comma_dir);
  EXPECT_EQ(m.export_to(c_dir + "/m.png"), scale);
  Json side, c_side;
  {
    ScopedNumericLocale comma("<U002C>");
    ASSERT_TRUE(comma_decimal_point_in_force());
    EXPECT_EQ(m.export_to(comma_dir + "/m.png"), scale);
    side = read_json_file(comma_dir + "/m.png.json");
    c_side = read_json_file(c_dir + "/m.png.json");
  }
  const std::string text = read_text(comma_dir + "/m.png.json");
  EXPECT_EQ(text, read_text(c_dir + "/m.png.json"));
  EXPECT_EQ(side, c_side);
  EXPECT_EQ(side.at("scale").get<double>(), scale) << text;
  const cv::Mat img = cv::imread(comma_dir + "/m.png", cv::IMREAD_UNCHANGED);
  EXPECT_EQ(side.at("width"), img.cols);
  EXPECT_EQ(side.at("height"), img.rows);
  EXPECT_EQ(side.at("full_resolution_pieces").at("files").size(),
            std::size_t(std::distance(std::filesystem::directory_iterator(comma_dir + "/m.png.tiles"), {})));
  std::filesystem::remove_all(c_dir);
  std::filesystem::remove_all(comma_dir);
}

// What aeromosaic-metrics does: a trajectory and a rendered flight's truth
// read, the trajectory scored, the report written as JSON.
TEST(Locale, MetricsReadTrajectoryAndTruthUnderACommaDecimalPoint) {
  FlightOptions fo;
  fo.path = FlightPath::Line;
  fo.frames = 6;
  fo.width = 320;
  fo.height = 180;
  fo.tilt_deg = 2.0;
  const std::vector<Eigen::Matrix3d> truth = plan_flight(fo, 2048, 2048);
  // Each frame registered to frame 0, a little off the truth.
  std::vector<TrajectoryRecord> records;
  for (int i = 0; i < fo.frames; ++i) {
    TrajectoryRecord r;
    r.frame = i;
    r.status = i == 0 ? FrameStatus::NewSegment : FrameStatus::Ok;
    r.ref = 0;
    r.segment = 0;
    r.rms = 0.25 + 0.01 * i;
    r.inliers = 1500 + i;
    Eigen::Matrix3d H = truth[0].inverse() * truth[std::size_t(i)];
    H(0, 2) += 0.3 * i;
    r.H_ref = r.H_world = to_row_major(H);
    records.push_back(r);
  }
  const std::string c_truth = temp_path("c-truth.csv"), comma_truth = temp_path("comma-truth.csv");
  const std::string trajectory = temp_path("metrics.jsonl");
  write_truth_csv(c_truth, truth);
  write_trajectory(trajectory, records);
  const std::string c_accuracy = to_json(evaluate(records, truth, fo.width, fo.height));
  const std::string c_consistency = to_json(consistency(records));
  std::vector<Eigen::Matrix3d> comma_truth_back, c_truth_back;
  std::string comma_accuracy, comma_consistency;
  {
    ScopedNumericLocale comma("<U002C>");
    ASSERT_TRUE(comma_decimal_point_in_force());
    write_truth_csv(comma_truth, truth);
    comma_truth_back = read_truth_csv(comma_truth);
    c_truth_back = read_truth_csv(c_truth);
    const std::vector<TrajectoryRecord> back = read_trajectory(trajectory);
    comma_accuracy = to_json(evaluate(back, c_truth_back, fo.width, fo.height));
    comma_consistency = to_json(consistency(back));
  }
  EXPECT_EQ(read_text(comma_truth), read_text(c_truth));
  ASSERT_EQ(comma_truth_back.size(), truth.size());
  ASSERT_EQ(c_truth_back.size(), truth.size());
  for (std::size_t i = 0; i < truth.size(); ++i) {
    EXPECT_EQ(comma_truth_back[i], truth[i]) << "frame " << i;
    EXPECT_EQ(c_truth_back[i], truth[i]) << "frame " << i;
  }
  EXPECT_EQ(comma_accuracy, c_accuracy);
  EXPECT_EQ(comma_consistency, c_consistency);
  Json report;
  ASSERT_TRUE(parse_json(comma_accuracy, report)) << comma_accuracy;
  EXPECT_GT(report.at("local_max_px").get<double>(), 0.1) << "the report has fractions to write";
  std::remove(c_truth.c_str());
  std::remove(comma_truth.c_str());
  std::remove(trajectory.c_str());
}

// glibc's fa_IR writes its decimal point as U+066B, two bytes in UTF-8. JSON
// numbers are read as JSON has them whatever the locale's decimal point.
TEST(Locale, JsonNumbersUnderAMultiByteDecimalPoint) {
  ScopedNumericLocale arabic("<U066B>", "<U066C>", "UTF-8");
  ASSERT_EQ(testing::c_printf_half(), "0\u066B5");
  Json v;
  JsonError json_err;
  ASSERT_TRUE(parse_json("[0.5,-2.25e-3,1234.5]", v, &json_err)) << json_err.what;
  EXPECT_EQ(v.at(0).get<double>(), 0.5);
  EXPECT_EQ(v.at(1).get<double>(), -2.25e-3);
  EXPECT_EQ(v.at(2).get<double>(), 1234.5);
  EXPECT_EQ(dump_json(v), "[0.5,-0.00225,1234.5]");
  std::string err;
  for (const TrajectoryRecord& r : flight_records()) {
    TrajectoryRecord back;
    ASSERT_TRUE(parse_trajectory_line(to_json_line(r), back, &err)) << err;
    expect_same(back, r);
  }
}

}  // namespace
}  // namespace aeromosaic
