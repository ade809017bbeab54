// The fault matrix (docs/reliability.md): each row a test with its documented
// outcome, and the same closing check everywhere: the trajectory written
// before the fault is unchanged, every frame has its line, and the mosaic is
// written with the flight's first frame where it belongs.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gst/app/gstappsrc.h>
#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sim/flight.h"
#include "io/json.h"
#include "meta/aeromosaicmeta.h"
#include "io/trajectory.h"
#include "gst_test_util.h"

namespace aeromosaic {
namespace {

using namespace gsttest;

constexpr int kW = 480, kH = 270;
constexpr GstClockTime kFrameNs = GST_SECOND / 30;

// A straight flight over the shared terrain, rendered once.
struct Flight {
  std::vector<Eigen::Matrix3d> truth;
  std::vector<cv::Mat> frames;
};

const Flight& flight() {
  static const Flight f = [] {
    FlightOptions fo;
    fo.path = FlightPath::Line;
    fo.frames = 40;
    fo.width = kW;
    fo.height = kH;
    fo.step = 0.05;
    Flight out;
    out.truth = plan_flight(fo, terrain().cols, terrain().rows);
    for (const auto& H : out.truth) {
      out.frames.emplace_back();
      render_frame(terrain(), H, kW, kH, out.frames.back());
    }
    return out;
  }();
  return f;
}

// The closing check of every row: `lines` trajectory lines numbered from 0,
// the text before `checkpoint` unchanged, and a mosaic whose first segment
// starts with the flight's frame 0 where its sidecar puts it.
void check_outputs(const std::string& traj, const std::string& mosaic, const std::string& checkpoint, int lines) {
  const std::string text = read_text(traj);
  EXPECT_EQ(text.compare(0, checkpoint.size(), checkpoint), 0) << "the trajectory before the fault changed";
  const auto records = read_trajectory(traj);
  EXPECT_EQ(static_cast<int>(records.size()), lines);
  for (std::size_t i = 0; i < records.size(); ++i) EXPECT_EQ(records[i].frame, std::int64_t(i));
  const cv::Mat m = cv::imread(mosaic, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(m.empty()) << "no mosaic written";
  const Json side = read_json_file(mosaic + ".json");
  ASSERT_FALSE(side.at("segments").empty());
  const Json& s0 = side.at("segments").front();
  ASSERT_EQ(s0.at("id"), 0);
  const int ox = int(std::lround(s0.at("offset").at(0).get<double>()));
  const int oy = int(std::lround(s0.at("offset").at(1).get<double>()));
  ASSERT_GE(ox, 0);
  ASSERT_GE(oy, 0);
  ASSERT_LE(ox + kW, m.cols);
  ASSERT_LE(oy + kH, m.rows);
  // Frame 0 is segment 0's world frame: it sits at the offset, blended with
  // its overlapping neighbours but the same ground.
  cv::Mat bgr;
  cv::cvtColor(m(cv::Rect(ox, oy, kW, kH)), bgr, cv::COLOR_BGRA2BGR);
  cv::Mat diff;
  cv::absdiff(bgr, flight().frames[0], diff);
  const cv::Scalar mean = cv::mean(diff);
  EXPECT_LT((mean[0] + mean[1] + mean[2]) / 3.0, 8.0) << "frame 0 is not where the sidecar puts it";
}

struct BusMessage {
  GstMessageType type;
  std::string name;  // element message structure name, or the error/warning text
  GstStructure* s = nullptr;
};

// The documented pipeline in a harness: orbextract ! hashmatch ! mosaicstitch
// (every registered frame stitched), a trajectory and a mosaic in a folder of
// its own, a bus to read back what the elements said.
class Rig {
 public:
  // cv::ORB by default, so that the faults meet the same features on every
  // host (backend=auto is the CUDA extractor where a GPU is present).
  explicit Rig(const std::string& name, const std::string& chain = "orbextract backend=cpu ! ") : dir_(temp_dir(name)) {
    const std::string launch = chain + "hashmatch trajectory-location=" + trajectory_path() +
                               " ! mosaicstitch stitch-mode=all location=" + mosaic_path();
    h_ = harness_with_bus(launch.c_str());
    gst_harness_set_sink_caps_str(h_, "video/x-raw,format=BGRx,width=160,height=90");
    set_caps("BGR", kW, kH);
  }
  ~Rig() {
    teardown();
    for (auto& m : messages_)
      if (m.s) gst_structure_free(m.s);
    if (!std::getenv("AEROMOSAIC_KEEP")) std::filesystem::remove_all(dir_);
  }
  GstHarness* harness() { return h_; }
  std::string trajectory_path() const { return dir_ + "/t.jsonl"; }
  std::string mosaic_path() const { return dir_ + "/m.png"; }

  void set_caps(const char* format, int w, int h) {
    format_ = format;
    gst_harness_set_src_caps_str(h_, caps_string(format, w, h).c_str());
  }
  // Pushes an image in the current format and drops the previews.
  GstFlowReturn push(const cv::Mat& bgr, GstClockTime pts) {
    GstVideoInfo info;
    GstCaps* caps = gst_caps_from_string(caps_string(format_.c_str(), bgr.cols, bgr.rows).c_str());
    gst_video_info_from_caps(&info, caps);
    gst_caps_unref(caps);
    GstBuffer* b = buffer_from(bgr, &info);
    GST_BUFFER_PTS(b) = pts;
    return push(b);
  }
  GstFlowReturn push(GstBuffer* b) {
    const GstFlowReturn r = gst_harness_push(h_, b);
    while (GstBuffer* out = gst_harness_try_pull(h_)) gst_buffer_unref(out);
    ++pushed_;
    return r;
  }
  GstFlowReturn push_frame(int i) { return push(flight().frames[static_cast<std::size_t>(i)], GstClockTime(i) * kFrameNs); }
  void push_frames(int from, int to) {
    for (int i = from; i < to; ++i) ASSERT_EQ(push_frame(i), GST_FLOW_OK) << "frame " << i;
  }
  void eos() { EXPECT_TRUE(gst_harness_push_event(h_, gst_event_new_eos())); }
  void teardown() {
    if (!h_) return;
    drain();
    gst_harness_teardown(h_);
    h_ = nullptr;
  }
  int pushed() const { return pushed_; }

  std::vector<TrajectoryRecord> trajectory() const { return read_trajectory(trajectory_path()); }
  // Marks the trajectory as it is now: closing_check() proves it unchanged.
  void checkpoint() { checkpoint_ = read_text(trajectory_path()); }

  // Messages so far, oldest first.
  const std::vector<BusMessage>& messages() {
    drain();
    return messages_;
  }
  // "event@frame" for every aeromosaic-tracking message.
  std::vector<std::string> tracking_events() {
    std::vector<std::string> out;
    for (const auto& m : messages()) {
      if (m.name != "aeromosaic-tracking") continue;
      gint64 frame = -1;
      gst_structure_get_int64(m.s, "frame", &frame);
      out.push_back(std::string(gst_structure_get_string(m.s, "event")) + "@" + std::to_string(frame));
    }
    return out;
  }
  bool said(GstMessageType type, const std::string& text) {
    for (const auto& m : messages())
      if (m.type == type && m.name.find(text) != std::string::npos) return true;
    return false;
  }

  // The closing check of every row (check_outputs). Call after EOS or teardown.
  void closing_check(int expected_lines = -1) {
    check_outputs(trajectory_path(), mosaic_path(), checkpoint_, expected_lines < 0 ? pushed_ : expected_lines);
  }

 private:
  void drain() {
    if (!h_) return;
    GstBus* bus = gst_element_get_bus(h_->element);
    if (!bus) return;
    while (GstMessage* msg = gst_bus_pop(bus)) {
      BusMessage m{GST_MESSAGE_TYPE(msg), "", nullptr};
      if (m.type == GST_MESSAGE_ERROR || m.type == GST_MESSAGE_WARNING || m.type == GST_MESSAGE_INFO) {
        GError* err = nullptr;
        gchar* dbg = nullptr;
        if (m.type == GST_MESSAGE_ERROR) gst_message_parse_error(msg, &err, &dbg);
        else if (m.type == GST_MESSAGE_WARNING) gst_message_parse_warning(msg, &err, &dbg);
        else gst_message_parse_info(msg, &err, &dbg);
        m.name = err ? err->message : "";
        g_clear_error(&err);
        g_free(dbg);
        messages_.push_back(m);
      } else if (m.type == GST_MESSAGE_ELEMENT && gst_message_get_structure(msg)) {
        m.s = gst_structure_copy(gst_message_get_structure(msg));
        m.name = gst_structure_get_name(m.s);
        messages_.push_back(m);
      }
      gst_message_unref(msg);
    }
    gst_object_unref(bus);
  }

  std::string dir_;
  GstHarness* h_ = nullptr;
  std::string format_;
  std::string checkpoint_;
  int pushed_ = 0;
  std::vector<BusMessage> messages_;
};

// Rows 1-3: a black, a saturated and a featureless stretch (lens cap, sun,
// open water): lost frames, then recovery in the same segment.
class BadFrames : public ::testing::TestWithParam<const char*> {};

TEST_P(BadFrames, AreLostThenTrackingRecoversInTheSameSegment) {
  const std::string kind = GetParam();
  cv::Mat bad(kH, kW, CV_8UC3, cv::Scalar::all(kind == "black" ? 0 : kind == "saturated" ? 255 : 128));
  if (kind == "featureless") {
    cv::Mat noise(kH, kW, CV_8UC3);
    cv::randn(noise, cv::Scalar::all(0), cv::Scalar::all(2));  // sensor noise, no texture
    bad += noise;
  }
  Rig rig("bad-" + kind);
  rig.push_frames(0, 10);
  rig.checkpoint();
  for (int i = 0; i < 4; ++i) ASSERT_EQ(rig.push(bad, GstClockTime(10 + i) * kFrameNs), GST_FLOW_OK);
  rig.push_frames(10, 16);
  const auto t = rig.trajectory();
  for (int i = 10; i < 14; ++i) EXPECT_EQ(t[static_cast<std::size_t>(i)].status, FrameStatus::Lost) << i;
  EXPECT_EQ(t[14].status, FrameStatus::Ok);
  EXPECT_EQ(t[14].segment, 0);
  EXPECT_TRUE(t[14].recovered);
  EXPECT_EQ(t[14].lost_run, 4);
  EXPECT_EQ(rig.tracking_events(), (std::vector<std::string>{"lost@10", "recovered@14"}));
  rig.eos();
  rig.closing_check();
}

INSTANTIATE_TEST_SUITE_P(Faults, BadFrames, ::testing::Values("black", "saturated", "featureless"));

// Row 4: one frame from somewhere else entirely (a glitch, a wrong file).
TEST(Faults, ATeleportFrameIsLostAndTheFlightGoesOn) {
  Rig rig("teleport");
  rig.push_frames(0, 10);
  rig.checkpoint();
  ASSERT_EQ(rig.push(texture(kW, kH, 1400, 1500), 10 * kFrameNs), GST_FLOW_OK);
  rig.push_frames(10, 16);
  const auto t = rig.trajectory();
  EXPECT_EQ(t[10].status, FrameStatus::Lost);
  EXPECT_EQ(t[11].status, FrameStatus::Ok);
  EXPECT_EQ(t[11].segment, 0);
  EXPECT_TRUE(t[11].recovered);
  rig.eos();
  rig.closing_check();
}

// Rows 5-6: a frame delivered twice, frames dropped in between.
TEST(Faults, DuplicatedAndDroppedFramesRegister) {
  Rig rig("dup-drop");
  rig.push_frames(0, 6);
  ASSERT_EQ(rig.push_frame(5), GST_FLOW_OK);
  ASSERT_EQ(rig.push_frame(5), GST_FLOW_OK);
  rig.push_frames(9, 16);  // 6, 7, 8 dropped
  const auto t = rig.trajectory();
  for (const auto& r : t) EXPECT_NE(r.status, FrameStatus::Lost) << "frame " << r.frame;
  for (int d : {6, 7}) {
    EXPECT_FALSE(t[static_cast<std::size_t>(d)].keyframe);
    EXPECT_LT(corner_error(from_row_major(*t[static_cast<std::size_t>(d)].H_world), from_row_major(*t[5].H_world), kW, kH), 1.0)
        << "a duplicate lands on its original";
  }
  // Frame 9 (pushed 8th) against the truth.
  const Eigen::Matrix3d truth = flight().truth[0].inverse() * flight().truth[9];
  EXPECT_LT(corner_error(from_row_major(*t[8].H_world), truth, kW, kH), 4.0);
  rig.eos();
  rig.closing_check();
}

// Row 7: timestamps are reported, never trusted for registration.
TEST(Faults, TimestampsThatJumpRepeatOrGoMissingChangeNothing) {
  Rig rig("pts");
  const std::vector<GstClockTime> pts = {0, kFrameNs, 3600 * GST_SECOND, 3600 * GST_SECOND, GST_CLOCK_TIME_NONE,
                                         5 * kFrameNs, 2 * kFrameNs, GST_CLOCK_TIME_NONE};
  for (std::size_t i = 0; i < pts.size(); ++i)
    ASSERT_EQ(rig.push(flight().frames[i], pts[i]), GST_FLOW_OK);
  const auto t = rig.trajectory();
  for (std::size_t i = 0; i < pts.size(); ++i) {
    EXPECT_NE(t[i].status, FrameStatus::Lost) << i;
    if (GST_CLOCK_TIME_IS_VALID(pts[i])) {
      ASSERT_TRUE(t[i].pts.has_value()) << i;
      EXPECT_EQ(*t[i].pts, static_cast<std::int64_t>(pts[i]));
    } else {
      EXPECT_FALSE(t[i].pts.has_value()) << "missing pts is null, frame " << i;
    }
  }
  rig.eos();
  rig.closing_check();
}

// Row 8: the resolution changes mid-stream (a camera mode switch):
// registration goes on at the first frame's scale, the mosaic with it.
TEST(Faults, AResolutionChangeMidStreamKeepsTracking) {
  Rig rig("resize");
  rig.push_frames(0, 10);
  rig.checkpoint();
  rig.set_caps("BGR", kW / 2, kH / 2);
  for (int i = 10; i < 16; ++i) {
    cv::Mat half;
    cv::resize(flight().frames[static_cast<std::size_t>(i)], half, cv::Size(kW / 2, kH / 2), 0, 0, cv::INTER_AREA);
    ASSERT_EQ(rig.push(half, GstClockTime(i) * kFrameNs), GST_FLOW_OK);
  }
  const auto t = rig.trajectory();
  for (int i = 10; i < 16; ++i) {
    const auto& r = t[static_cast<std::size_t>(i)];
    ASSERT_EQ(r.status, FrameStatus::Ok) << i;
    EXPECT_EQ(r.segment, 0);
    // H_world maps the half-size frame's own pixels.
    const Eigen::Matrix3d S = Eigen::Vector3d(2.0, 2.0, 1.0).asDiagonal();
    const Eigen::Matrix3d truth = flight().truth[0].inverse() * flight().truth[static_cast<std::size_t>(i)] * S;
    EXPECT_LT(corner_error(from_row_major(*r.H_world), truth, kW / 2, kH / 2), 4.0) << i;
  }
  rig.eos();
  rig.closing_check();
}

// Row 9: the pixel format changes mid-stream.
TEST(Faults, AFormatChangeMidStreamKeepsTracking) {
  Rig rig("format");
  rig.push_frames(0, 6);
  rig.checkpoint();
  rig.set_caps("I420", kW, kH);
  rig.push_frames(6, 10);
  rig.set_caps("GRAY8", kW, kH);
  rig.push_frames(10, 14);
  for (const auto& r : rig.trajectory()) EXPECT_NE(r.status, FrameStatus::Lost) << "frame " << r.frame;
  rig.eos();
  rig.closing_check();
}

// Row 10: a buffer without the features meta reaches hashmatch (orbextract
// missing on one branch): an error naming orbextract; what was registered and
// stitched before it is written when the pipeline stops.
TEST(Faults, ABufferWithoutFeaturesIsAnErrorAndKeepsWhatWasDone) {
  Rig rig("nometa", "");
  GstHarness* orb = gst_harness_new("orbextract");
  gst_harness_set_src_caps_str(orb, caps_string("BGR", kW, kH).c_str());
  for (int i = 0; i < 6; ++i) {
    GstBuffer* b = push_pull(orb, flight().frames[static_cast<std::size_t>(i)], "BGR");
    ASSERT_NE(b, nullptr);
    ASSERT_EQ(rig.push(b), GST_FLOW_OK);
  }
  gst_harness_teardown(orb);
  rig.checkpoint();
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, kW, kH);
  EXPECT_EQ(rig.push(buffer_from(flight().frames[6], &info)), GST_FLOW_ERROR);
  EXPECT_TRUE(rig.said(GST_MESSAGE_ERROR, "orbextract"));
  rig.teardown();  // the application stops the pipeline on the error
  rig.closing_check(6);
}

// Runs a launch line to EOS or error; returns the error text ("" at EOS).
std::string run_pipeline(const std::string& launch) {
  GError* err = nullptr;
  GstElement* p = gst_parse_launch(launch.c_str(), &err);
  EXPECT_NE(p, nullptr) << (err ? err->message : "");
  if (!p) return "no pipeline";
  EXPECT_NE(gst_element_set_state(p, GST_STATE_PLAYING), GST_STATE_CHANGE_FAILURE);
  GstBus* bus = gst_element_get_bus(p);
  GstMessage* m = gst_bus_timed_pop_filtered(bus, 120 * GST_SECOND,
                                             static_cast<GstMessageType>(GST_MESSAGE_EOS | GST_MESSAGE_ERROR));
  std::string text = m ? "" : "timed out";
  if (m && GST_MESSAGE_TYPE(m) == GST_MESSAGE_ERROR) {
    GError* e = nullptr;
    gst_message_parse_error(m, &e, nullptr);
    text = e ? e->message : "error";
    g_clear_error(&e);
  }
  if (m) gst_message_unref(m);
  gst_object_unref(bus);
  gst_element_set_state(p, GST_STATE_NULL);  // the stop writes what the EOS did not
  gst_object_unref(p);
  return text;
}

// Rows 11-12: a JPEG sequence with a truncated file and two corrupted ones
// (real headers, noise for image data). jpegdec (1.22) decodes the truncated
// one with its missing part grey, drops one corrupted file and decodes the
// other into garbage, and after the error also drops the last frames of the
// stream: upstream losses this test allows. Everything that reaches hashmatch
// has its line, the flight goes on in segment 0, the mosaic is intact.
TEST(Faults, TruncatedAndCorruptedFilesUpstream) {
  const std::string dir = temp_dir("files");
  char name[64];
  for (int i = 0; i < 20; ++i) {
    std::snprintf(name, sizeof name, "/f_%05d.jpg", i);
    cv::imwrite(dir + name, flight().frames[static_cast<std::size_t>(i)], {cv::IMWRITE_JPEG_QUALITY, 90});
  }
  const std::string truncated = dir + "/f_00008.jpg";
  std::filesystem::resize_file(truncated, std::filesystem::file_size(truncated) / 2);
  std::mt19937 rng(7);
  for (const char* corrupted : {"/f_00012.jpg", "/f_00013.jpg"}) {
    std::string bytes = read_text(dir + corrupted);
    for (std::size_t i = 700; i < bytes.size(); ++i) bytes[i] = static_cast<char>(rng() & 0xff);
    std::ofstream(dir + corrupted, std::ios::binary | std::ios::trunc) << bytes;
  }
  const std::string traj = dir + "/t.jsonl", loc = dir + "/m.png";
  EXPECT_EQ(run_pipeline("multifilesrc location=" + dir +
                         "/f_%05d.jpg stop-index=19 caps=image/jpeg,framerate=30/1 ! jpegdec ! videoconvert ! "
                         "orbextract ! hashmatch trajectory-location=" + traj +
                         " ! mosaicstitch stitch-mode=all location=" + loc + " ! fakesink"),
            "");
  const auto t = read_trajectory(traj);
  ASSERT_GE(t.size(), 14u);
  ASSERT_LE(t.size(), 19u) << "the corrupted file that cannot be decoded is dropped";
  for (std::size_t i = 1; i < t.size(); ++i) EXPECT_GT(*t[i].pts, *t[i - 1].pts);
  EXPECT_EQ(t.back().status, FrameStatus::Ok) << "the flight goes on after them";
  EXPECT_EQ(t.back().segment, 0);
  check_outputs(traj, loc, "", static_cast<int>(t.size()));
  std::filesystem::remove_all(dir);
}

// Row 13: a flushing seek back along a recording: the frames after it are
// re-localised among the kept keyframes, in the same segment.
TEST(Faults, AFlushingSeekBackRelocalisesInTheSameSegment) {
  Rig rig("seek");
  rig.push_frames(0, 30);
  rig.checkpoint();
  GstHarness* h = rig.harness();
  ASSERT_TRUE(gst_harness_push_event(h, gst_event_new_flush_start()));
  ASSERT_TRUE(gst_harness_push_event(h, gst_event_new_flush_stop(TRUE)));
  GstSegment seg;
  gst_segment_init(&seg, GST_FORMAT_TIME);
  ASSERT_TRUE(gst_harness_push_event(h, gst_event_new_segment(&seg)));
  rig.push_frames(3, 8);
  const auto t = rig.trajectory();
  ASSERT_EQ(t.size(), 35u);
  EXPECT_EQ(t[30].status, FrameStatus::Ok);
  EXPECT_EQ(t[30].segment, 0);
  EXPECT_TRUE(t[30].recovered) << "found among older keyframes";
  const Eigen::Matrix3d truth = flight().truth[0].inverse() * flight().truth[3];
  EXPECT_LT(corner_error(from_row_major(*t[30].H_world), truth, kW, kH), 4.0);
  rig.eos();
  rig.closing_check();
}

// Row 14: an application sets the pipeline to NULL mid-flight and back to
// PLAYING. The mosaic is written at the stop either way. By default the
// stop frees the flight (tracker, keyframes, mosaic) and the next start is
// a new one: frames numbered from 0, the trajectory and the mosaic written
// anew. With resume-flight on both elements the flight continues instead
// (frame numbers, keyframes, the same trajectory file, the same mosaic),
// also with another hashmatch n-threads (a speed setting, not a matching one).
// Which elements keep the flight across the stop: neither, both, or only
// mosaicstitch (hashmatch then starts a new flight under the kept mosaic,
// whose segments go beside the earlier ones, with a warning).
enum class Kept { Nothing, Both, MosaicOnly };

class NullAndBack : public ::testing::TestWithParam<Kept> {};

TEST_P(NullAndBack, FreesTheFlightOrWithResumeFlightContinuesIt) {
  const Kept kept = GetParam();
  const bool resume = kept == Kept::Both;
  const std::string dir = temp_dir(kept == Kept::Both ? "null-and-back-resume"
                                   : kept == Kept::MosaicOnly ? "null-and-back-mosaic" : "null-and-back");
  const std::string traj = dir + "/t.jsonl", loc = dir + "/m.png";
  const std::string keep = resume ? " resume-flight=true" : "";
  const std::string keep_mosaic = kept == Kept::Nothing ? "" : " resume-flight=true";
  const std::string launch = "appsrc name=src format=time caps=" + caps_string("BGR", kW, kH) +
                             " ! orbextract ! hashmatch name=hm trajectory-location=" + traj + keep +
                             " ! mosaicstitch stitch-mode=all location=" + loc + keep_mosaic + " ! fakesink";
  GError* err = nullptr;
  GstElement* p = gst_parse_launch(launch.c_str(), &err);
  ASSERT_NE(p, nullptr) << (err ? err->message : "");
  GstElement* src = gst_bin_get_by_name(GST_BIN(p), "src");
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, kW, kH);
  auto run = [&](int from, int to, bool eos) {
    ASSERT_NE(gst_element_set_state(p, GST_STATE_PLAYING), GST_STATE_CHANGE_FAILURE);
    for (int i = from; i < to; ++i) {
      GstBuffer* b = buffer_from(flight().frames[static_cast<std::size_t>(i)], &info);
      GST_BUFFER_PTS(b) = GstClockTime(i) * kFrameNs;
      ASSERT_EQ(gst_app_src_push_buffer(GST_APP_SRC(src), b), GST_FLOW_OK);
    }
    if (eos) {
      gst_app_src_end_of_stream(GST_APP_SRC(src));
      GstBus* bus = gst_element_get_bus(p);
      GstMessage* m = gst_bus_timed_pop_filtered(bus, 60 * GST_SECOND,
                                                 static_cast<GstMessageType>(GST_MESSAGE_EOS | GST_MESSAGE_ERROR));
      ASSERT_NE(m, nullptr);
      EXPECT_EQ(GST_MESSAGE_TYPE(m), GST_MESSAGE_EOS);
      gst_message_unref(m);
      gst_object_unref(bus);
    } else {
      // Wait until the frames have gone through, as a live flight would.
      for (int tries = 0; tries < 600; ++tries) {
        std::ifstream in(traj);
        int lines = 0;
        for (std::string l; std::getline(in, l);) ++lines;
        if (lines >= to) break;
        g_usleep(50000);
      }
    }
    gst_element_set_state(p, GST_STATE_NULL);
  };
  run(0, 12, false);
  const std::string first_part = read_text(traj);
  EXPECT_EQ(read_json_file(loc + ".json").at("frames_stitched"), 12) << "written at the stop";
  GstElement* hm = gst_bin_get_by_name(GST_BIN(p), "hm");
  g_object_set(hm, "n-threads", 2u, nullptr);
  gst_object_unref(hm);
  run(12, 24, true);
  const auto t = read_trajectory(traj);
  const Json side = read_json_file(loc + ".json");
  if (resume) {
    EXPECT_EQ(read_text(traj).compare(0, first_part.size(), first_part), 0) << "appended, not truncated";
    ASSERT_EQ(t.size(), 24u);
    for (std::size_t i = 0; i < t.size(); ++i) {
      EXPECT_EQ(t[i].frame, std::int64_t(i));
      EXPECT_EQ(t[i].segment, 0) << "the same flight, frame " << i;
      EXPECT_NE(t[i].status, FrameStatus::Lost);
    }
    EXPECT_EQ(side.at("frames_stitched"), 24) << "both parts in one mosaic";
  } else {
    ASSERT_EQ(t.size(), 12u) << "a new trajectory for the new flight";
    for (std::size_t i = 0; i < t.size(); ++i) {
      EXPECT_EQ(t[i].frame, std::int64_t(i)) << "numbered from 0 again";
      EXPECT_EQ(t[i].segment, 0);
      EXPECT_NE(t[i].status, FrameStatus::Lost);
    }
    EXPECT_TRUE(t[0].keyframe) << "the new flight's first keyframe: nothing of the old one was kept";
    if (kept == Kept::Nothing) {
      EXPECT_EQ(side.at("frames_stitched"), 12) << "a new mosaic of the second part";
    } else {
      // The kept mosaic holds both flights, the second in a segment of its own.
      EXPECT_EQ(side.at("frames_stitched"), 24);
      ASSERT_EQ(side.at("segments").size(), 2u);
      EXPECT_EQ(side.at("segments")[0].at("frames"), 12);
      EXPECT_EQ(side.at("segments")[1].at("frames"), 12);
    }
  }
  gst_object_unref(src);
  gst_object_unref(p);
  std::filesystem::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Faults, NullAndBack, ::testing::Values(Kept::Nothing, Kept::Both, Kept::MosaicOnly),
                         [](const ::testing::TestParamInfo<Kept>& i) {
                           return i.param == Kept::Both ? "ResumeFlight" : i.param == Kept::MosaicOnly ? "MosaicOnly" : "Default";
                         });

}  // namespace
}  // namespace aeromosaic
