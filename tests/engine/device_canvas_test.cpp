// A canvas with its tiles on a device against the CPU canvas: the same
// mosaic (interpolation may differ by a grey level where a coordinate rounds
// differently), tiles moved between device, host and disk without a bit
// lost, and clear errors. Every test runs on the host emulation of the
// device (HostTiles: the kernels' per-pixel code on the CPU) and on CUDA
// (skipped without a GPU); on a GPU the two must agree bit for bit.
#include <cmath>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

#include "canvas.h"
#include "host_tiles.h"
#include "mosaic.h"
#include "test_util.h"

namespace aeromosaic {
namespace {

CanvasOptions options(Backend backend, int tile, BlendMode blend) {
  CanvasOptions o;
  o.backend = backend;
  o.tile_size = tile;
  o.blend = blend;
  o.spill_dir = ::testing::TempDir();
  return o;
}

// Frame i of a flight over the shared terrain: a 640 x 360 view moving
// right and down, turning and zooming a little, so warps are not integer shifts.
struct View {
  cv::Mat bgr;
  Eigen::Matrix3d H;
};

View view(int i) {
  const double angle = 0.05 * i, scale = 1.0 + 0.01 * (i % 7);
  const double x = 300.0 + 90.0 * i, y = 200.0 + 35.0 * (i % 9);
  View v;
  v.bgr = testing::terrain()(cv::Rect(int(x), int(y), 640, 360)).clone();
  v.H << scale * std::cos(angle), -scale * std::sin(angle), x, scale * std::sin(angle), scale * std::cos(angle), y,
      0.0, 0.0, 1.0;
  v.H(2, 0) = 1e-6 * (i % 3);  // a little perspective too
  return v;
}

struct Difference {
  double coverage_mismatch = 0;  // share of pixels covered in one image only
  double mean_abs = 0;           // over pixels covered in both
  double within_two = 0;         // share of those within 2 grey levels
};

Difference compare(const cv::Mat& a, const cv::Mat& b) {
  EXPECT_EQ(a.size(), b.size());
  Difference d;
  std::size_t both = 0, one = 0, close = 0;
  double sum = 0;
  for (int y = 0; y < std::min(a.rows, b.rows); ++y)
    for (int x = 0; x < std::min(a.cols, b.cols); ++x) {
      const cv::Vec4b p = a.at<cv::Vec4b>(y, x), q = b.at<cv::Vec4b>(y, x);
      if ((p[3] != 0) != (q[3] != 0)) ++one;
      if (!p[3] || !q[3]) continue;
      ++both;
      int worst = 0;
      for (int c = 0; c < 3; ++c) {
        const int e = std::abs(int(p[c]) - int(q[c]));
        sum += e;
        worst = std::max(worst, e);
      }
      if (worst <= 2) ++close;
    }
  d.coverage_mismatch = double(one) / double(a.total());
  d.mean_abs = both ? sum / double(3 * both) : 0;
  d.within_two = both ? double(close) / double(both) : 0;
  return d;
}

// The same tiles and the same full-resolution image, bit for bit.
void expect_identical_mosaics(const Canvas& a, const Canvas& b) {
  EXPECT_EQ(b.tiles(), a.tiles());
  const cv::Mat ia = a.compose(), ib = b.compose();
  ASSERT_EQ(ia.size(), ib.size());
  EXPECT_EQ(cv::norm(ia, ib, cv::NORM_INF), 0.0);
}

enum class Tiles { Host, Cuda };

class DeviceCanvas : public ::testing::TestWithParam<Tiles> {
 protected:
  void SetUp() override {
    if (GetParam() == Tiles::Cuda) SKIP_WITHOUT_GPU();
  }
  // A canvas whose tiles are on this test's device.
  std::unique_ptr<Canvas> canvas(CanvasOptions o) const {
    if (GetParam() == Tiles::Host)
      return std::make_unique<Canvas>(o, std::make_unique<testing::HostTiles>(o.tile_size, o.device_memory_limit));
    o.backend = Backend::Cuda;
    return std::make_unique<Canvas>(o);
  }
  std::unique_ptr<Mosaic> mosaic(CanvasOptions o) const {
    if (GetParam() == Tiles::Host)
      return std::make_unique<Mosaic>(o, std::make_unique<testing::HostTiles>(o.tile_size, o.device_memory_limit));
    o.backend = Backend::Cuda;
    return std::make_unique<Mosaic>(o);
  }
};

TEST_P(DeviceCanvas, SameMosaicAsTheCpuCanvas) {
  for (BlendMode blend : {BlendMode::Feather, BlendMode::Overwrite}) {
    Canvas cpu(options(Backend::Cpu, 256, blend));
    const std::unique_ptr<Canvas> dev_canvas = canvas(options(Backend::Cpu, 256, blend));
    Canvas& gpu = *dev_canvas;
    ASSERT_EQ(gpu.backend(), Backend::Cuda);
    for (int i = 0; i < 20; ++i) {
      const View v = view(i);
      const WarpStats a = cpu.warp(v.bgr, v.H), b = gpu.warp(v.bgr, v.H);
      EXPECT_NEAR(b.tiles_touched, a.tiles_touched, 2) << "frame " << i;
      EXPECT_EQ(b.covered.x0, a.covered.x0);
      EXPECT_EQ(b.covered.y1, a.covered.y1);
    }
    EXPECT_EQ(gpu.tiles(), cpu.tiles()) << "the same tiles, found by geometry instead of warped weights";
    EXPECT_EQ(gpu.device_tiles(), gpu.tiles());
    EXPECT_GT(gpu.device_bytes(), 0u);
    const Difference d = compare(cpu.compose(), gpu.compose());
    // The preview, rendered on the device, against the host's.
    cv::Mat pc(360, 640, CV_8UC4), pg(360, 640, CV_8UC4);
    cpu.render_preview(pc);
    gpu.render_preview(pg);
    const double preview = cv::norm(pc, pg, cv::NORM_L1) / double(pc.total() * 4);
    std::printf("[ device canvas ] %s, %s: covered on one side only %.4f %%, mean difference %.4f, within 2: %.4f %%, "
                "preview mean difference %.2f\n",
                GetParam() == Tiles::Host ? "host" : "cuda", to_string(blend), 100.0 * d.coverage_mismatch, d.mean_abs,
                100.0 * d.within_two, preview);
    // Measured on the host emulation: no pixel covered on one side only, a
    // mean difference of 0.006 grey levels, every pixel within 2.
    EXPECT_LT(d.coverage_mismatch, 0.0005) << to_string(blend);
    EXPECT_LT(d.mean_abs, 0.05) << to_string(blend);
    EXPECT_GT(d.within_two, 0.999) << to_string(blend);
    EXPECT_LT(preview, 3.0) << to_string(blend);
  }
}

TEST_P(DeviceCanvas, DeviceLimitMovesTilesToHostAndDiskLosingNothing) {
  // The same flight out and back with room on the device for every tile,
  // and with room for eight (and host memory for four; a frame reaches at
  // most six): the second moves tiles device -> host -> disk and back, and
  // must end bit-identical.
  const std::unique_ptr<Canvas> roomy_canvas = canvas(options(Backend::Cpu, 128, BlendMode::Feather));
  Canvas& roomy = *roomy_canvas;
  CanvasOptions o = options(Backend::Cpu, 128, BlendMode::Feather);
  const std::size_t tile_bytes = 128 * 128 * 7;
  o.device_memory_limit = 8 * tile_bytes + 512;
  o.memory_limit = 4 * tile_bytes + 4096;
  const std::unique_ptr<Canvas> tight_canvas = canvas(o);
  Canvas& tight = *tight_canvas;
  int evicted = 0, spilled = 0, loaded = 0;
  for (int k = 0; k < 24; ++k) {
    const int i = k < 12 ? k : 23 - k;
    const cv::Mat f = testing::terrain()(cv::Rect(100 + 60 * i, 100 + 20 * (i % 3), 150, 100)).clone();
    Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
    H(0, 2) = 60.0 * i + 0.25;
    H(1, 2) = 20.0 * (i % 3) + 0.5;
    roomy.warp(f, H);
    const WarpStats s = tight.warp(f, H);
    evicted += s.tiles_evicted;
    spilled += s.tiles_spilled;
    loaded += s.tiles_loaded;
    ASSERT_LE(tight.device_tiles(), 8u);
    ASSERT_LE(tight.memory_bytes(), o.memory_limit);
  }
  EXPECT_GT(evicted, 0);
  EXPECT_GT(spilled, 0);
  EXPECT_GT(loaded, 0) << "the way back lands on tiles that left the device";
  expect_identical_mosaics(roomy, tight);
  // A preview drawn partly by the device, partly by the host.
  cv::Mat pa(200, 400, CV_8UC3), pb(200, 400, CV_8UC3);
  roomy.render_preview(pa);
  tight.render_preview(pb);
  EXPECT_LT(cv::norm(pa, pb, cv::NORM_L1) / double(pa.total() * 3), 8.0);
}

TEST_P(DeviceCanvas, AFrameBeyondTheDeviceLimitIsAClearError) {
  CanvasOptions o = options(Backend::Cpu, 64, BlendMode::Feather);
  o.device_memory_limit = 2 * 64 * 64 * 7 + 1024;
  const std::unique_ptr<Canvas> canvas_ptr = canvas(o);
  Canvas& c = *canvas_ptr;
  const cv::Mat small = testing::terrain()(cv::Rect(0, 0, 40, 40)).clone();
  c.warp(small, Eigen::Matrix3d::Identity());
  const cv::Mat big = testing::terrain()(cv::Rect(0, 0, 300, 300)).clone();
  try {
    c.warp(big, Eigen::Matrix3d::Identity());
    FAIL() << "a 300 px frame needs 25 tiles of 64 px";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("device memory limit"), std::string::npos) << e.what();
  }
  EXPECT_EQ(c.compose().at<cv::Vec4b>(20, 20)[3], 255) << "what was stitched is still there";
}

TEST_P(DeviceCanvas, MosaicExportFromDeviceTiles) {
  const CanvasOptions o = options(Backend::Cpu, 256, BlendMode::Feather);
  const std::unique_ptr<Mosaic> dev_mosaic = mosaic(o);
  Mosaic& gpu = *dev_mosaic;
  Mosaic cpu(o);
  for (int i = 0; i < 8; ++i) {
    const View v = view(i);
    gpu.add(v.bgr, i < 4 ? 0 : 1, v.H);
    cpu.add(v.bgr, i < 4 ? 0 : 1, v.H);
  }
  ASSERT_EQ(gpu.width(), cpu.width());
  ASSERT_EQ(gpu.height(), cpu.height());
  const Difference d = compare(cpu.compose(), gpu.compose());
  EXPECT_LT(d.coverage_mismatch, 0.0005);
  EXPECT_LT(d.mean_abs, 0.05);
}

INSTANTIATE_TEST_SUITE_P(TileDevices, DeviceCanvas, ::testing::Values(Tiles::Host, Tiles::Cuda),
                         [](const ::testing::TestParamInfo<Tiles>& i) {
                           return std::string(i.param == Tiles::Host ? "host" : "cuda");
                         });

// The kernels compute what the host emulation computes, bit for bit (both
// built without fused multiply-adds), through eviction and rendering.
TEST(CudaCanvas, KernelsMatchTheHostEmulationExactly) {
  SKIP_WITHOUT_GPU();
  CanvasOptions o = options(Backend::Cpu, 128, BlendMode::Feather);
  o.device_memory_limit = 20 * 128 * 128 * 7;  // under the flight's tiles: some move to host memory
  Canvas host(o, std::make_unique<testing::HostTiles>(o.tile_size, o.device_memory_limit));
  o.backend = Backend::Cuda;
  Canvas gpu(o);
  for (int i = 0; i < 12; ++i) {
    const View v = view(i);
    const cv::Mat f = v.bgr(cv::Rect(0, 0, 320, 200)).clone();
    host.warp(f, v.H);
    gpu.warp(f, v.H);
  }
  EXPECT_EQ(gpu.device_tiles(), host.device_tiles());
  expect_identical_mosaics(host, gpu);
  cv::Mat pa(300, 500, CV_8UC4), pb(300, 500, CV_8UC4);
  host.render_preview(pa);
  gpu.render_preview(pb);
  EXPECT_EQ(cv::norm(pa, pb, cv::NORM_INF), 0.0);
}

// Every build: without a device the CUDA canvas is a clear error.
TEST(CudaCanvas, WithoutADeviceTheCudaCanvasIsAClearError) {
  EXPECT_EQ(Canvas(options(Backend::Auto, 64, BlendMode::Feather)).backend(),
            cuda_available() ? Backend::Cuda : Backend::Cpu);
  if (cuda_available()) GTEST_SKIP() << "a CUDA device is present";
  try {
    Canvas c(options(Backend::Cuda, 64, BlendMode::Feather));
    FAIL() << "no CUDA device";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("CUDA mosaic unavailable"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace aeromosaic
