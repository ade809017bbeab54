// Issue 36: orbextract ! hashmatch ! mosaicstitch under a comma-decimal
// locale, as `LC_ALL=de_DE.UTF-8 gst-launch-1.0 ...` runs them (it calls
// setlocale(LC_ALL, "")): the trajectory and the sidecar are the bytes the
// same flight gives under "C", valid JSON, and read back with the values
// the elements computed.
#include <array>
#include <cmath>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "io/json.h"
#include "io/trajectory.h"
#include "sim/flight.h"
#include "gst_test_util.h"
#include "../engine/numeric_locale.h"

namespace aeromosaic {
namespace {

using namespace gsttest;

constexpr int kW = 480, kH = 270, kFrames = 16;

// What the elements said on the bus: each frame's H_world (hashmatch) and
// the frames stitched (mosaicstitch).
struct Said {
  std::map<std::int64_t, std::array<double, 9>> h_world;
  int stitched = 0;
};

// A straight flight through the documented pipeline into `dir`: t.jsonl and
// m.png, the mosaic past a memory limit of 1 MiB, so written scaled (a
// scale with a fraction in the sidecar) with its pieces.
Said run_flight(const std::string& dir) {
  FlightOptions fo;
  fo.path = FlightPath::Line;
  fo.frames = kFrames;
  fo.width = kW;
  fo.height = kH;
  fo.step = 0.1;
  const std::vector<Eigen::Matrix3d> truth = plan_flight(fo, terrain().cols, terrain().rows);
  const std::string launch = "orbextract backend=cpu ! hashmatch post-messages=true trajectory-location=" + dir +
                             "/t.jsonl ! mosaicstitch post-messages=true memory-limit=1 tile-size=64 location=" + dir +
                             "/m.png";
  GstHarness* h = harness_with_bus(launch.c_str());
  gst_harness_set_src_caps_str(h, caps_string("BGR", kW, kH).c_str());
  gst_harness_set_sink_caps_str(h, "video/x-raw,format=BGRx,width=160,height=90,framerate=30/1");
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, kW, kH);
  cv::Mat frame;
  for (int i = 0; i < kFrames; ++i) {
    render_frame(terrain(), truth[std::size_t(i)], kW, kH, frame);
    GstBuffer* b = buffer_from(frame, &info);
    GST_BUFFER_PTS(b) = GstClockTime(i) * GST_SECOND / 30;
    EXPECT_EQ(gst_harness_push(h, b), GST_FLOW_OK) << "frame " << i;
    while (GstBuffer* out = gst_harness_try_pull(h)) gst_buffer_unref(out);
  }
  EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
  Said said;
  GstBus* bus = gst_element_get_bus(h->element);
  while (GstMessage* m = gst_bus_pop(bus)) {
    const GstStructure* s = gst_message_get_structure(m);
    guint64 frame_id = 0;
    if (GST_MESSAGE_TYPE(m) == GST_MESSAGE_ERROR) {
      ADD_FAILURE() << "an error on the bus";
    } else if (s && gst_structure_has_name(s, "aeromosaic-transform") &&
               gst_structure_get_uint64(s, "frame", &frame_id)) {
      const GValue* H = gst_structure_get_value(s, "H_world");
      if (H && gst_value_array_get_size(H) == 9) {
        std::array<double, 9>& a = said.h_world[std::int64_t(frame_id)];
        for (guint k = 0; k < 9; ++k) a[k] = g_value_get_double(gst_value_array_get_value(H, k));
      }
    } else if (s && gst_structure_has_name(s, "aeromosaic-stitch")) {
      ++said.stitched;
    }
    gst_message_unref(m);
  }
  gst_object_unref(bus);
  gst_harness_teardown(h);
  return said;
}

TEST(Locale, ElementsWriteTheSameFilesUnderACommaDecimalPoint) {
  const std::string c_dir = temp_dir("locale-c"), comma_dir = temp_dir("locale-comma");
  run_flight(c_dir);
  Said said;
  std::vector<TrajectoryRecord> records;
  Json side;
  {
    testing::ScopedNumericLocale comma("<U002C>");
    ASSERT_TRUE(testing::comma_decimal_point_in_force());
    said = run_flight(comma_dir);
    records = read_trajectory(comma_dir + "/t.jsonl");
    side = read_json_file(comma_dir + "/m.png.json");
  }
  EXPECT_EQ(read_text(comma_dir + "/t.jsonl"), read_text(c_dir + "/t.jsonl"));
  EXPECT_EQ(read_text(comma_dir + "/m.png.json"), read_text(c_dir + "/m.png.json"));
  // The trajectory holds what hashmatch computed, to the last bit.
  ASSERT_EQ(records.size(), std::size_t(kFrames));
  int fractional_rms = 0;
  for (const TrajectoryRecord& r : records) {
    ASSERT_NE(r.status, FrameStatus::Lost) << "frame " << r.frame;
    ASSERT_EQ(said.h_world.count(r.frame), 1u) << "frame " << r.frame;
    EXPECT_EQ(*r.H_world, said.h_world.at(r.frame)) << "frame " << r.frame;
    fractional_rms += r.rms != std::floor(r.rms);
  }
  EXPECT_GT(fractional_rms, kFrames / 2) << "numbers with fractions to write";
  // The sidecar: the scale the image was written at, the frames stitched.
  const cv::Mat img = cv::imread(comma_dir + "/m.png", cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(img.empty());
  const double scale = side.at("scale").get<double>();
  EXPECT_LT(scale, 1.0);
  EXPECT_EQ(side.at("width"), img.cols);
  EXPECT_EQ(side.at("height"), img.rows);
  EXPECT_EQ(side.at("width").get<double>(), std::ceil(side.at("full_width").get<double>() * scale));
  EXPECT_EQ(side.at("frames_stitched"), said.stitched);
  std::filesystem::remove_all(c_dir);
  std::filesystem::remove_all(comma_dir);
}

}  // namespace
}  // namespace aeromosaic
