// aeromosaic-render-flight: renders a synthetic flight over a procedural
// terrain (or a given map image) with its exact ground truth.
//
//   aeromosaic-render-flight --out DIR [--frames N] [--size WxH] [--path line|lawnmower|circle]
//       [--map IMAGE] [--map-size WxH] [--scale S] [--step F] [--seed N] [--format jpg|png|gray|nv12]
//
// Writes DIR/frame_00000.jpg ..., DIR/truth.csv (H frame px -> map px) and
// DIR/map.jpg (the terrain, for comparison with the mosaic), and
// DIR/exposure.csv (each frame's exposure gain and the vignetting, the
// truth exposure compensation is scored against). Degradations: camera
// tilt, sensor noise, motion blur, exposure drift and per-frame jumps,
// vignetting, JPEG quality.
// --format gray or nv12 writes the frames one after another into one raw
// file instead, DIR/frames.gray or DIR/frames.nv12 (for rawvideoparse: the
// benchmarks' input with no decoding in its time).
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>
#include <filesystem>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/files.h"
#include "mosaic/canvas.h"
#include "sim/flight.h"

using namespace aeromosaic;

namespace {

void usage() {
  std::fprintf(stderr,
               "usage: aeromosaic-render-flight --out DIR [--frames N] [--size WxH]\n"
               "         [--path line|lawnmower|circle] [--map IMAGE] [--map-size WxH]\n"
               "         [--scale S] [--step F] [--row-length PX] [--yaw-jitter DEG] [--altitude-swing F]\n"
               "         [--tilt DEG] [--noise SIGMA] [--blur PX] [--exposure F] [--exposure-jitter F]\n"
               "         [--vignetting K]\n"
               "         [--jpeg-quality Q] [--seed N] [--format jpg|png|gray|nv12]\n");
}

bool parse_size(const char* s, int& w, int& h) { return std::sscanf(s, "%dx%d", &w, &h) == 2 && w > 0 && h > 0; }

}  // namespace

int main(int argc, char** argv) {
  std::string out, map_path, format = "jpg";
  FlightOptions f;
  TerrainOptions t;
  Degradation deg;
  int quality = 92;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto next = [&]() -> const char* {
        if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
        return argv[++i];
      };
      if (a == "--out") out = next();
      else if (a == "--frames") f.frames = std::atoi(next());
      else if (a == "--size") { if (!parse_size(next(), f.width, f.height)) throw std::invalid_argument("bad --size"); }
      else if (a == "--map-size") { if (!parse_size(next(), t.width, t.height)) throw std::invalid_argument("bad --map-size"); }
      else if (a == "--path") f.path = flight_path_from_string(next());
      else if (a == "--map") map_path = next();
      else if (a == "--scale") f.ground_scale = std::atof(next());
      else if (a == "--step") f.step = std::atof(next());
      else if (a == "--row-length") f.row_length = std::atof(next());
      else if (a == "--yaw-jitter") f.yaw_jitter_deg = std::atof(next());
      else if (a == "--altitude-swing") f.altitude_swing = std::atof(next());
      else if (a == "--tilt") f.tilt_deg = std::atof(next());
      else if (a == "--noise") deg.noise_sigma = std::atof(next());
      else if (a == "--blur") deg.blur_px = std::atoi(next());
      else if (a == "--exposure") deg.exposure_swing = std::atof(next());
      else if (a == "--exposure-jitter") deg.exposure_jitter = std::atof(next());
      else if (a == "--vignetting") deg.vignetting = std::atof(next());
      else if (a == "--jpeg-quality") quality = std::atoi(next());
      else if (a == "--seed") f.seed = t.seed = deg.seed = std::strtoull(next(), nullptr, 10);
      else if (a == "--format") format = next();
      else if (a == "-h" || a == "--help") { usage(); return 0; }
      else throw std::invalid_argument("unknown argument " + a);
    }
    if (out.empty()) throw std::invalid_argument("--out is required");
    if (!(deg.exposure_jitter >= 0 && deg.exposure_jitter <= 0.9)) throw std::invalid_argument("--exposure-jitter must be in [0, 0.9]");
    if (!(deg.vignetting >= -0.9 && deg.vignetting <= 2)) throw std::invalid_argument("--vignetting must be in [-0.9, 2]");
    const bool raw = format == "gray" || format == "nv12";
    if (format != "jpg" && format != "png" && !raw) throw std::invalid_argument("--format must be jpg, png, gray or nv12");
    if (format == "nv12" && (f.width % 2 || f.height % 2)) throw std::invalid_argument("--format nv12 needs an even size");
    std::filesystem::create_directories(out);
    cv::Mat map;
    if (!map_path.empty()) {
      map = cv::imread(map_path, cv::IMREAD_COLOR);
      if (map.empty()) throw std::runtime_error("cannot read map image " + map_path);
    } else {
      map = make_terrain(t);
    }
    const auto truth = plan_flight(f, map.cols, map.rows);
    cv::Mat frame, planar;
    char name[64];
    const bool tty = ::isatty(2);
    const std::string raw_path = out + "/frames." + format;
    std::FILE* raw_file = raw ? std::fopen(raw_path.c_str(), "wb") : nullptr;
    if (raw && !raw_file) throw std::runtime_error("cannot create " + raw_path);
    for (std::size_t i = 0; i < truth.size(); ++i) {
      render_frame(map, truth[i], f.width, f.height, frame);
      degrade(frame, deg, static_cast<int>(i), f.frames);
      if (raw) {
        if (format == "gray") {
          cv::cvtColor(frame, planar, cv::COLOR_BGR2GRAY);
        } else {
          // I420 from OpenCV, its two chroma planes interleaved into NV12's one.
          cv::cvtColor(frame, planar, cv::COLOR_BGR2YUV_I420);
          const std::size_t luma = std::size_t(f.width) * f.height, quarter = luma / 4;
          std::vector<std::uint8_t> uv(2 * quarter);
          for (std::size_t k = 0; k < quarter; ++k) {
            uv[2 * k] = planar.data[luma + k];
            uv[2 * k + 1] = planar.data[luma + quarter + k];
          }
          std::memcpy(planar.data + luma, uv.data(), uv.size());
        }
        if (std::fwrite(planar.data, 1, planar.total(), raw_file) != planar.total())
          throw std::runtime_error("cannot write " + raw_path);
      } else {
        std::snprintf(name, sizeof name, "/frame_%05zu.%s", i, format.c_str());
        write_image_atomic(out + name, frame, {cv::IMWRITE_JPEG_QUALITY, quality});
      }
      if ((i + 1) % 50 == 0 || i + 1 == truth.size())
        std::fprintf(stderr, "%s%zu/%zu frames rendered", tty ? "\r" : "", i + 1, truth.size());
      if (!tty && ((i + 1) % 50 == 0 || i + 1 == truth.size())) std::fprintf(stderr, "\n");
    }
    if (tty) std::fprintf(stderr, "\n");
    if (raw_file && std::fclose(raw_file) != 0) throw std::runtime_error("cannot write " + raw_path);
    write_truth_csv(out + "/truth.csv", truth);
    write_exposure_csv(out + "/exposure.csv", deg, f.frames);
    write_image_atomic(out + "/map.jpg", map);
    if (raw)
      std::printf("%s: %d frames of %dx%d, %s, path %s; truth in %s/truth.csv\n", raw_path.c_str(), f.frames, f.width,
                  f.height, format.c_str(), to_string(f.path), out.c_str());
    else
      std::printf("%s/frame_%%05d.%s: %d frames of %dx%d, path %s; truth in %s/truth.csv\n", out.c_str(),
                  format.c_str(), f.frames, f.width, f.height, to_string(f.path), out.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "aeromosaic-render-flight: %s\n", e.what());
    usage();
    return 2;
  }
}
