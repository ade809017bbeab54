// Helpers shared by the element and fault tests: inputs they make themselves,
// buffers laid out as GStreamer lays them out, and bus readers.
#pragma once

#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "sim/flight.h"

namespace aeromosaic::gsttest {

// A file's whole text; empty where it cannot be read.
inline std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

inline const cv::Mat& terrain() {
  static const cv::Mat map = make_terrain(TerrainOptions{2048, 2048, 3});
  return map;
}

// A textured GRAY8 or BGR image of the given size, from the terrain.
inline cv::Mat texture(int w, int h, int x = 100, int y = 100) { return terrain()(cv::Rect(x, y, w, h)).clone(); }

// A buffer holding `img` laid out as `info` says (strides padded as GStreamer pads them).
inline GstBuffer* buffer_from(const cv::Mat& bgr, const GstVideoInfo* info) {
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(info), nullptr);
  GstVideoFrame f;
  EXPECT_TRUE(gst_video_frame_map(&f, info, buf, GST_MAP_WRITE));
  const GstVideoFormat fmt = GST_VIDEO_INFO_FORMAT(info);
  if (fmt == GST_VIDEO_FORMAT_GRAY8 || fmt == GST_VIDEO_FORMAT_I420 || fmt == GST_VIDEO_FORMAT_NV12) {
    cv::Mat g;
    cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
    cv::Mat y(bgr.rows, bgr.cols, CV_8UC1, GST_VIDEO_FRAME_PLANE_DATA(&f, 0), GST_VIDEO_FRAME_PLANE_STRIDE(&f, 0));
    g.copyTo(y);
    for (guint p = 1; p < GST_VIDEO_FRAME_N_PLANES(&f); ++p)
      std::memset(GST_VIDEO_FRAME_PLANE_DATA(&f, p), 128,
                  GST_VIDEO_FRAME_PLANE_STRIDE(&f, p) * GST_VIDEO_FRAME_COMP_HEIGHT(&f, p));
  } else {
    cv::Mat out(bgr.rows, bgr.cols, CV_8UC3, GST_VIDEO_FRAME_PLANE_DATA(&f, 0), GST_VIDEO_FRAME_PLANE_STRIDE(&f, 0));
    if (fmt == GST_VIDEO_FORMAT_RGB) cv::cvtColor(bgr, out, cv::COLOR_BGR2RGB);
    else bgr.copyTo(out);
  }
  gst_video_frame_unmap(&f);
  GST_BUFFER_PTS(buf) = 0;
  return buf;
}

inline std::string caps_string(const char* format, int w, int h) {
  return "video/x-raw,format=" + std::string(format) + ",width=" + std::to_string(w) + ",height=" + std::to_string(h) +
         ",framerate=30/1";
}

inline GstBuffer* push_pull(GstHarness* h, const cv::Mat& img, const char* format) {
  GstVideoInfo info;
  GstCaps* caps = gst_caps_from_string(caps_string(format, img.cols, img.rows).c_str());
  gst_video_info_from_caps(&info, caps);
  gst_caps_unref(caps);
  EXPECT_EQ(gst_harness_push(h, buffer_from(img, &info)), GST_FLOW_OK);
  return gst_harness_pull(h);
}

inline std::string temp_dir(const std::string& name) {
  const std::string d = ::testing::TempDir() + "aeromosaic-gst-" + std::to_string(::getpid()) + "-" + name;
  std::filesystem::create_directories(d);
  return d;
}

// The text of the first error (or warning) message on a harness's bus-less element.
inline std::string pop_error(GstElement* element, GstMessageType type = GST_MESSAGE_ERROR) {
  GstBus* bus = gst_element_get_bus(element);
  std::string text;
  if (bus) {
    GstMessage* m = gst_bus_pop_filtered(bus, type);
    if (m) {
      GError* err = nullptr;
      gchar* dbg = nullptr;
      if (type == GST_MESSAGE_ERROR) gst_message_parse_error(m, &err, &dbg);
      else gst_message_parse_warning(m, &err, &dbg);
      text = err ? err->message : "";
      g_clear_error(&err);
      g_free(dbg);
      gst_message_unref(m);
    }
    gst_object_unref(bus);
  }
  return text;
}

// Sets one property, starts the element and returns the error it posted:
// settings and locations are checked at start, before any frame.
template <typename V>
inline std::string start_error(const char* factory, const char* prop, V value) {
  GstElement* e = gst_element_factory_make(factory, nullptr);
  EXPECT_NE(e, nullptr);
  g_object_set(e, prop, value, nullptr);
  GstBus* bus = gst_bus_new();
  gst_element_set_bus(e, bus);
  EXPECT_EQ(gst_element_set_state(e, GST_STATE_PAUSED), GST_STATE_CHANGE_FAILURE);
  const std::string err = pop_error(e);
  gst_element_set_state(e, GST_STATE_NULL);
  gst_object_unref(bus);
  gst_object_unref(e);
  return err;
}

// Harness with a bus so element errors can be read back.
inline GstHarness* harness_with_bus(const char* launch) {
  GstHarness* h = gst_harness_new_parse(launch);
  GstBus* bus = gst_bus_new();
  gst_element_set_bus(h->element, bus);
  gst_object_unref(bus);
  return h;
}

}  // namespace aeromosaic::gsttest
