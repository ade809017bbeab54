// aeromosaic-soak: a long rendered flight (circles over the same ground,
// 10,000 frames by default) through appsrc ! orbextract ! hashmatch !
// mosaicstitch ! fakesink, with the process's resident memory, the canvas's
// memory and spill, and the processing time sampled through the run.
//
// With --backend cuda, extraction, matching and stitching run on the GPU and
// the device's memory in use is sampled too, under the same growth bound.
//
// Exit status 1 when a bound fails: resident memory (or device memory)
// growing by more than --max-rss-growth MiB after the first tenth of the run, the canvas above its
// memory limit, a missing trajectory line or mosaic, or a pipeline error.
// The per-window times are reported (never asserted: machines are noisy).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <gst/app/gstappsrc.h>
#include <gst/gst.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/files.h"
#include "core/backend.h"
#include "mosaic/canvas.h"

#include "sim/flight.h"
#include "io/trajectory.h"

namespace {

double rss_mib() {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmRSS:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
  return 0.0;
}

struct Options {
  int frames = 10000;
  int width = 640, height = 360;
  int memory_limit_mib = 16;
  int tile_size = 256;
  double max_rss_growth = 64.0;
  int window = 500;
  std::string out = "soak-output";
  std::string csv;
  std::string plot;
  std::string backend = "cpu";
};

void usage() {
  std::fprintf(stderr,
               "usage: aeromosaic-soak [--frames N] [--size WxH] [--memory-limit MIB] [--tile-size PX]\n"
               "         [--max-rss-growth MIB] [--window N] [--out DIR] [--csv FILE] [--plot FILE.png]\n"
               "         [--backend cpu|cuda]\n");
}

struct Sample {
  int frame;
  double rss, canvas, ms;
  double device = 0;  // MiB of device memory in use, with a CUDA backend
};

// Resident memory, canvas memory and, with a CUDA backend, device memory
// (left axis, MiB) and time per frame (right axis, ms) over the flight.
void plot(const std::vector<Sample>& samples, double limit_mib, const std::string& title, const std::string& path) {
  const int W = 960, H = 480, L = 70, R = 70, T = 76, B = 50;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double mmax = limit_mib, tmax = 0;
  bool device = false;
  for (const Sample& s : samples) {
    mmax = std::max({mmax, s.rss, s.device});
    tmax = std::max(tmax, s.ms);
    device = device || s.device > 0;
  }
  mmax *= 1.15;
  tmax *= 1.5;
  const double fmax = samples.empty() ? 1 : samples.back().frame;
  auto X = [&](double f) { return int(L + (W - L - R) * f / fmax); };
  auto Y = [&](double v, double top) { return int(H - B - (H - B - T) * v / top); };
  cv::putText(img, title, {L, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.6, {0, 0, 0}, 1);
  cv::line(img, {L, H - B}, {W - R, H - B}, {0, 0, 0}, 1);
  cv::line(img, {L, T}, {L, H - B}, {0, 0, 0}, 1);
  cv::line(img, {W - R, T}, {W - R, H - B}, {0, 0, 0}, 1);
  for (int k = 0; k <= 4; ++k) {
    const int y = Y(mmax * k / 4, mmax);
    cv::putText(img, cv::format("%.0f", mmax * k / 4), {8, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
    cv::putText(img, cv::format("%.0f", tmax * k / 4), {W - R + 8, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
    const int x = X(fmax * k / 4);
    cv::putText(img, cv::format("%.0f", fmax * k / 4), {x - 15, H - B + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  }
  cv::putText(img, "frame", {W / 2 - 20, H - 10}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {0, 0, 0}, 1);
  const cv::Scalar rss{200, 80, 40}, canvas{40, 160, 40}, ms{40, 40, 200}, lim{150, 150, 150}, dev{170, 60, 170};
  cv::line(img, {L, Y(limit_mib, mmax)}, {W - R, Y(limit_mib, mmax)}, lim, 1, cv::LINE_AA);
  for (std::size_t i = 1; i < samples.size(); ++i) {
    const Sample &a = samples[i - 1], &b = samples[i];
    cv::line(img, {X(a.frame), Y(a.rss, mmax)}, {X(b.frame), Y(b.rss, mmax)}, rss, 2, cv::LINE_AA);
    cv::line(img, {X(a.frame), Y(a.canvas, mmax)}, {X(b.frame), Y(b.canvas, mmax)}, canvas, 2, cv::LINE_AA);
    cv::line(img, {X(a.frame), Y(a.ms, tmax)}, {X(b.frame), Y(b.ms, tmax)}, ms, 2, cv::LINE_AA);
    if (device) cv::line(img, {X(a.frame), Y(a.device, mmax)}, {X(b.frame), Y(b.device, mmax)}, dev, 2, cv::LINE_AA);
  }
  const std::pair<const char*, cv::Scalar> legend[] = {{"resident memory, MiB (left)", rss},
                                                       {"canvas tiles in host memory, MiB (left)", canvas},
                                                       {"memory-limit", lim},
                                                       {"time per frame, ms (right)", ms},
                                                       {"device memory in use, MiB (left)", dev}};
  for (int i = 0; i < (device ? 5 : 4); ++i) {
    cv::line(img, {L + 10 + 240 * (i % 2), 40 + 14 * (i / 2)}, {L + 30 + 240 * (i % 2), 40 + 14 * (i / 2)},
             legend[i].second, 2);
    cv::putText(img, legend[i].first, {L + 36 + 240 * (i % 2), 44 + 14 * (i / 2)}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
                {0, 0, 0}, 1);
  }
  aeromosaic::write_image_atomic(path, img);
}

// Canvas figures from mosaicstitch's per-frame messages.
struct Canvas {
  guint64 memory = 0, tiles = 0, spilled = 0;
  gint64 frames = 0;
  int segments = 0;
};

}  // namespace

int main(int argc, char** argv) {
  gst_init(&argc, &argv);
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) {
        usage();
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--frames") o.frames = std::atoi(next());
    else if (a == "--size") {
      if (std::sscanf(next(), "%dx%d", &o.width, &o.height) != 2) return usage(), 2;
    } else if (a == "--memory-limit") o.memory_limit_mib = std::atoi(next());
    else if (a == "--tile-size") o.tile_size = std::atoi(next());
    else if (a == "--max-rss-growth") o.max_rss_growth = std::atof(next());
    else if (a == "--window") o.window = std::atoi(next());
    else if (a == "--out") o.out = next();
    else if (a == "--csv") o.csv = next();
    else if (a == "--plot") o.plot = next();
    else if (a == "--backend") o.backend = next();
    else return usage(), 2;
  }
  if (o.frames < 10 || o.window < 1 || o.memory_limit_mib < 1 || (o.backend != "cpu" && o.backend != "cuda"))
    return usage(), 2;
  const bool gpu = o.backend == "cuda";
  if (gpu && !aeromosaic::cuda_available()) {
    std::fprintf(stderr, "--backend cuda: %s\n", aeromosaic::cuda_unavailable_reason().c_str());
    return 1;
  }
  auto device_mib = [] { return double(aeromosaic::cuda_memory_used()) / (1 << 20); };
  if (std::system(("mkdir -p '" + o.out + "'").c_str()) != 0) return 2;

  const cv::Mat map = aeromosaic::make_terrain(aeromosaic::TerrainOptions{2048, 2048, 11});
  aeromosaic::FlightOptions fo;
  fo.path = aeromosaic::FlightPath::Circle;
  fo.frames = o.frames;
  fo.width = o.width;
  fo.height = o.height;
  fo.step = 0.1;
  fo.yaw_jitter_deg = 0.5;
  const auto truth = aeromosaic::plan_flight(fo, map.cols, map.rows);

  const std::string traj = o.out + "/soak.jsonl", mosaic = o.out + "/soak.png";
  const std::string launch =
      "appsrc name=src format=time block=true max-buffers=4 caps=video/x-raw,format=BGR,width=" +
      std::to_string(o.width) + ",height=" + std::to_string(o.height) +
      ",framerate=30/1 ! orbextract backend=" + o.backend + " ! hashmatch backend=" + o.backend +
      " trajectory-location=" + traj +
      " ! mosaicstitch backend=" + o.backend + " post-messages=true memory-limit=" + std::to_string(o.memory_limit_mib) +
      " tile-size=" + std::to_string(o.tile_size) + " location=" + mosaic + " ! fakesink";
  GError* err = nullptr;
  GstElement* p = gst_parse_launch(launch.c_str(), &err);
  // A missing element still gives a pipeline, with the error set: stop
  // there, or appsrc would block on a source linked to nothing.
  if (!p || err) {
    std::fprintf(stderr, "%s\n", err ? err->message : "no pipeline");
    return 1;
  }
  GstElement* src = gst_bin_get_by_name(GST_BIN(p), "src");
  GstBus* bus = gst_element_get_bus(p);
  // An error while the main thread is blocked in a full appsrc would leave
  // it waiting for ever: the pipeline is stopped from GStreamer's own thread
  // pool, so the push returns FLUSHING and the loop ends (the error itself
  // stays on the bus for poll_bus to report).
  gst_bus_set_sync_handler(
      bus,
      [](GstBus*, GstMessage* m, gpointer pipeline) {
        if (GST_MESSAGE_TYPE(m) == GST_MESSAGE_ERROR)
          gst_element_call_async(
              GST_ELEMENT(pipeline), [](GstElement* e, gpointer) { gst_element_set_state(e, GST_STATE_NULL); },
              nullptr, nullptr);
        return GST_BUS_PASS;
      },
      p, nullptr);
  if (gst_element_set_state(p, GST_STATE_PLAYING) == GST_STATE_CHANGE_FAILURE) return 1;

  std::FILE* csv = o.csv.empty() ? nullptr : std::fopen(o.csv.c_str(), "w");
  if (csv) std::fprintf(csv, "frame,rss_mib,canvas_mib,tiles,tiles_spilled,segments,ms_per_frame%s\n",
                        gpu ? ",device_mib" : "");
  Canvas canvas;
  bool failed = false;
  auto poll_bus = [&]() {
    while (GstMessage* m = gst_bus_pop(bus)) {
      if (GST_MESSAGE_TYPE(m) == GST_MESSAGE_ERROR) {
        GError* e = nullptr;
        gst_message_parse_error(m, &e, nullptr);
        std::fprintf(stderr, "error: %s\n", e ? e->message : "?");
        g_clear_error(&e);
        failed = true;
      } else if (GST_MESSAGE_TYPE(m) == GST_MESSAGE_ELEMENT) {
        const GstStructure* s = gst_message_get_structure(m);
        if (s && gst_structure_has_name(s, "aeromosaic-stitch")) {
          gst_structure_get_uint64(s, "memory-bytes", &canvas.memory);
          gst_structure_get_uint64(s, "tiles", &canvas.tiles);
          gst_structure_get_uint64(s, "tiles-spilled", &canvas.spilled);
          gst_structure_get_int64(s, "frames-stitched", &canvas.frames);
          gst_structure_get_int(s, "segments", &canvas.segments);
        }
      }
      gst_message_unref(m);
    }
  };

  std::vector<Sample> samples;
  double rss_base = 0.0, rss_max = 0.0, first_ms = 0.0, last_ms = 0.0, canvas_max = 0.0;
  double dev_base = 0.0, dev_max = 0.0;
  const std::size_t limit_bytes = static_cast<std::size_t>(o.memory_limit_mib) << 20;
  auto t0 = std::chrono::steady_clock::now();
  cv::Mat frame;
  for (int i = 0; i < o.frames && !failed; ++i) {
    aeromosaic::render_frame(map, truth[static_cast<std::size_t>(i)], o.width, o.height, frame);
    GstBuffer* b = gst_buffer_new_memdup(frame.data, frame.total() * frame.elemSize());
    GST_BUFFER_PTS(b) = static_cast<GstClockTime>(i) * GST_SECOND / 30;
    if (gst_app_src_push_buffer(GST_APP_SRC(src), b) != GST_FLOW_OK) {
      poll_bus();
      std::fprintf(stderr, "the pipeline stopped taking frames at frame %d\n", i + 1);
      failed = true;
    }
    if ((i + 1) % o.window == 0) {
      poll_bus();
      const auto now = std::chrono::steady_clock::now();
      const double ms = std::chrono::duration<double, std::milli>(now - t0).count() / o.window;
      t0 = now;
      const double rss = rss_mib();
      const double cmib = double(canvas.memory) / (1 << 20);
      canvas_max = std::max(canvas_max, cmib);
      const double dev = gpu ? device_mib() : 0.0;
      if ((i + 1) <= o.frames / 10 + o.window) {  // after warm-up: keyframes, index, tiles
        rss_base = rss;
        dev_base = dev;
      }
      rss_max = std::max(rss_max, rss);
      dev_max = std::max(dev_max, dev);
      if (first_ms == 0.0) first_ms = ms;
      samples.push_back({i + 1, rss, cmib, ms, dev});
      last_ms = ms;
      std::printf("frame %6d/%d: rss %7.1f MiB, canvas %5.1f MiB (%llu tiles, %llu on disk), %d segments, %.2f ms/frame",
                  i + 1, o.frames, rss, cmib, static_cast<unsigned long long>(canvas.tiles),
                  static_cast<unsigned long long>(canvas.spilled), canvas.segments, ms);
      if (gpu) std::printf(", device %.1f MiB", dev);
      std::printf("\n");
      std::fflush(stdout);
      if (csv) {
        std::fprintf(csv, "%d,%.1f,%.2f,%llu,%llu,%d,%.3f", i + 1, rss, cmib, static_cast<unsigned long long>(canvas.tiles),
                     static_cast<unsigned long long>(canvas.spilled), canvas.segments, ms);
        if (gpu) std::fprintf(csv, ",%.1f", dev);
        std::fprintf(csv, "\n");
        std::fflush(csv);
      }
      if (canvas.memory > limit_bytes) {
        std::fprintf(stderr, "canvas memory %llu bytes is above the limit %zu\n",
                     static_cast<unsigned long long>(canvas.memory), limit_bytes);
        failed = true;
      }
    }
  }
  gst_app_src_end_of_stream(GST_APP_SRC(src));
  GstMessage* m = failed ? nullptr
                         : gst_bus_timed_pop_filtered(bus, 600 * GST_SECOND,
                                                      static_cast<GstMessageType>(GST_MESSAGE_EOS | GST_MESSAGE_ERROR));
  if (!failed && (!m || GST_MESSAGE_TYPE(m) != GST_MESSAGE_EOS)) {
    std::fprintf(stderr, "the pipeline did not reach EOS\n");
    failed = true;
  }
  if (m) gst_message_unref(m);
  gst_element_set_state(p, GST_STATE_NULL);
  poll_bus();
  if (csv) std::fclose(csv);

  std::size_t lines = 0, lost = 0;
  try {
    const auto records = aeromosaic::read_trajectory(traj);
    lines = records.size();
    for (const auto& r : records) lost += r.status == aeromosaic::FrameStatus::Lost;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s\n", e.what());
  }
  const bool mosaic_written = std::ifstream(mosaic).good() && std::ifstream(mosaic + ".json").good();
  const double growth = rss_max - rss_base;
  std::printf("{\"frames\":%d,\"size\":\"%dx%d\",\"trajectory_lines\":%zu,\"lost\":%zu,\"frames_stitched\":%lld,"
              "\"segments\":%d,\"rss_after_warmup_mib\":%.1f,\"rss_max_mib\":%.1f,\"rss_growth_mib\":%.1f,"
              "\"canvas_max_mib\":%.2f,\"memory_limit_mib\":%d,\"tiles\":%llu,\"tiles_on_disk\":%llu,"
              "\"ms_per_frame_first_window\":%.3f,\"ms_per_frame_last_window\":%.3f,\"mosaic_written\":%s,"
              "\"backend\":\"%s\",\"device_after_warmup_mib\":%.1f,\"device_max_mib\":%.1f}\n",
              o.frames, o.width, o.height, lines, lost, static_cast<long long>(canvas.frames), canvas.segments, rss_base,
              rss_max, growth, canvas_max, o.memory_limit_mib, static_cast<unsigned long long>(canvas.tiles),
              static_cast<unsigned long long>(canvas.spilled), first_ms, last_ms, mosaic_written ? "true" : "false",
              o.backend.c_str(), dev_base, dev_max);
  if (!o.plot.empty())
    plot(samples, o.memory_limit_mib,
         cv::format("aeromosaic-soak: %d frames of %dx%d, memory-limit %d MiB", o.frames, o.width, o.height,
                    o.memory_limit_mib),
         o.plot);
  if (lines != static_cast<std::size_t>(o.frames)) {
    std::fprintf(stderr, "%zu trajectory lines for %d frames\n", lines, o.frames);
    failed = true;
  }
  if (!mosaic_written) {
    std::fprintf(stderr, "no mosaic written\n");
    failed = true;
  }
  if (growth > o.max_rss_growth) {
    std::fprintf(stderr, "resident memory grew by %.1f MiB after warm-up (bound %.1f)\n", growth, o.max_rss_growth);
    failed = true;
  }
  if (gpu && dev_max - dev_base > o.max_rss_growth) {
    std::fprintf(stderr, "device memory grew by %.1f MiB after warm-up (bound %.1f)\n", dev_max - dev_base,
                 o.max_rss_growth);
    failed = true;
  }
  gst_object_unref(bus);
  gst_object_unref(src);
  gst_object_unref(p);
  return failed ? 1 : 0;
}
