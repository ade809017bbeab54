// A flight through the documented pipeline, twice through NULL -> PLAYING ->
// NULL, then gst_deinit(): run under valgrind (tests/gst/meson.build) to show
// that a state cycle leaks nothing. Exits non-zero when the pipeline fails.
#include <cstdio>
#include <string>

#include <gst/app/gstappsrc.h>
#include <gst/gst.h>
#include <gst/video/video.h>
#include <opencv2/core.hpp>

#include "sim/flight.h"

int main(int argc, char** argv) {
  gst_init(&argc, &argv);
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s OUTPUT_DIR\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  constexpr int w = 320, h = 180, frames = 6;
  const cv::Mat map = aeromosaic::make_terrain(aeromosaic::TerrainOptions{1024, 1024, 5});
  aeromosaic::FlightOptions fo;
  fo.path = aeromosaic::FlightPath::Line;
  fo.frames = 2 * frames;
  fo.width = w;
  fo.height = h;
  fo.step = 0.08;
  const auto truth = aeromosaic::plan_flight(fo, map.cols, map.rows);
  const std::string launch = "appsrc name=src format=time caps=video/x-raw,format=BGR,width=" + std::to_string(w) +
                             ",height=" + std::to_string(h) + ",framerate=30/1 ! orbextract ! hashmatch "
                             "trajectory-location=" + dir + "/cycle.jsonl ! mosaicstitch location=" + dir +
                             "/cycle.png ! fakesink";
  GError* err = nullptr;
  GstElement* p = gst_parse_launch(launch.c_str(), &err);
  if (!p) {
    std::fprintf(stderr, "%s\n", err ? err->message : "no pipeline");
    g_clear_error(&err);
    return 1;
  }
  GstElement* src = gst_bin_get_by_name(GST_BIN(p), "src");
  GstBus* bus = gst_element_get_bus(p);
  int status = 0;
  cv::Mat frame;
  for (int cycle = 0; cycle < 2 && status == 0; ++cycle) {
    if (gst_element_set_state(p, GST_STATE_PLAYING) == GST_STATE_CHANGE_FAILURE) status = 1;
    for (int i = cycle * frames; i < (cycle + 1) * frames && status == 0; ++i) {
      aeromosaic::render_frame(map, truth[static_cast<std::size_t>(i)], w, h, frame);
      GstBuffer* b = gst_buffer_new_memdup(frame.data, frame.total() * frame.elemSize());
      GST_BUFFER_PTS(b) = static_cast<GstClockTime>(i) * GST_SECOND / 30;
      if (gst_app_src_push_buffer(GST_APP_SRC(src), b) != GST_FLOW_OK) status = 1;
    }
    gst_app_src_end_of_stream(GST_APP_SRC(src));
    GstMessage* m = gst_bus_timed_pop_filtered(bus, 600 * GST_SECOND,
                                               static_cast<GstMessageType>(GST_MESSAGE_EOS | GST_MESSAGE_ERROR));
    if (!m || GST_MESSAGE_TYPE(m) != GST_MESSAGE_EOS) {
      std::fprintf(stderr, "cycle %d did not reach EOS\n", cycle);
      status = 1;
    }
    if (m) gst_message_unref(m);
    gst_element_set_state(p, GST_STATE_NULL);
  }
  gst_object_unref(bus);
  gst_object_unref(src);
  gst_object_unref(p);
  gst_deinit();
  if (status == 0) std::printf("two NULL -> PLAYING -> NULL cycles, %d frames\n", 2 * frames);
  return status;
}
