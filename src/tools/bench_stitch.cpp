// Stitching a long survey on the CPU canvas, as mosaicstitch stitches it:
// frames of the procedural terrain placed on a lawnmower grid (half a frame
// of overlap each way), each warped and blended into the mosaic's tiles,
// then a 1280x720 preview of the whole mosaic rendered, as mosaicstitch
// renders one after every stitched frame. Per block of frames: the mosaic's
// tiles and megapixels at the block's end, and the median warp and preview
// times in the block (wall clock), so the table shows how the two grow with
// the mosaic.
// --blend and --exposure stitch with that blend mode and exposure
// compensation (mosaicstitch's blend and exposure-compensation).
//   aeromosaic-bench-stitch [--frames N] [--size WxH] [--blocks K] [--blend MODE] [--exposure]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include <opencv2/core.hpp>

#include "bench_util.h"
#include "sim/flight.h"
#include "mosaic/mosaic.h"

using namespace aeromosaic;

namespace {

int usage(const char* argv0) {
  std::fprintf(stderr, "usage: %s [--frames N] [--size WxH] [--blocks K] [--blend overwrite|feather|nadir] [--exposure]\n",
               argv0);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 2000, width = 1280, height = 720, blocks = 5;
  CanvasOptions options;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--frames") && i + 1 < argc) {
      frames = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--size") && i + 1 < argc) {
      if (std::sscanf(argv[++i], "%dx%d", &width, &height) != 2) return usage(argv[0]);
    } else if (!std::strcmp(argv[i], "--blocks") && i + 1 < argc) {
      blocks = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--blend") && i + 1 < argc) {
      try {
        options.blend = blend_mode_from_string(argv[++i]);
      } catch (const std::invalid_argument&) {
        return usage(argv[0]);
      }
    } else if (!std::strcmp(argv[i], "--exposure")) {
      options.compensate_exposure = true;
    } else {
      return usage(argv[0]);
    }
  }
  if (frames < 1 || blocks < 1 || blocks > frames || width < 16 || height < 16 || width > 8192 || height > 8192)
    return usage(argv[0]);

  // The frames' pixels: crops of one terrain, moved along with the grid
  // (the timing does not depend on the ground matching between frames).
  const cv::Mat map = make_terrain(TerrainOptions{std::max(4096, 2 * width), std::max(4096, 2 * height), 11});
  const int columns = std::max(1, static_cast<int>(std::lround(std::sqrt(double(frames) * height / width))));
  Mosaic mosaic{options};
  cv::Mat preview(720, 1280, CV_8UC3), bgr;
  std::printf("| frames | tiles | mosaic Mpx | warp + blend ms | preview 1280x720 ms |\n");
  std::printf("| --- | --- | --- | --- | --- |\n");
  std::vector<double> warp, render;
  int block = 0;
  for (int i = 0; i < frames; ++i) {
    // Down one column and up the next, half a frame apart each way.
    const int col = i / columns, step = i % columns, row = col % 2 ? columns - 1 - step : step;
    const double x = 0.5 * width * col, y = 0.5 * height * row;
    const int cx = static_cast<int>(x) % (map.cols - width), cy = static_cast<int>(y) % (map.rows - height);
    map(cv::Rect(cx, cy, width, height)).copyTo(bgr);
    Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
    H(0, 2) = x;
    H(1, 2) = y;
    const auto t0 = Clock::now();
    mosaic.add(bgr, 0, H);
    warp.push_back(ms_since(t0));
    const auto t1 = Clock::now();
    mosaic.render_preview(preview);
    render.push_back(ms_since(t1));
    if (i + 1 == static_cast<int>(static_cast<long long>(frames) * (block + 1) / blocks)) {
      ++block;
      const double mpx = double(mosaic.canvas().tiles()) * mosaic.canvas().options().tile_size *
                         mosaic.canvas().options().tile_size / 1e6;
      std::printf("| %d | %zu | %.0f | %.2f | %.2f |\n", i + 1, mosaic.canvas().tiles(), mpx, median(warp),
                  median(render));
      std::fflush(stdout);
      warp.clear();
      render.clear();
    }
  }
  return 0;
}
