// A canvas with its tiles on a device against the CPU canvas: the same
// mosaic (interpolation may differ by a grey level where a coordinate rounds
// differently), tiles moved between device, host and disk without a bit
// lost, and clear errors. Every test runs on the host emulation of the
// device (HostTiles: the kernels' per-pixel code on the CPU) and on CUDA
// (skipped without a GPU); on a GPU the two must agree bit for bit.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mosaic/canvas.h"
#include "host_tiles.h"
#include "mosaic/mosaic.h"
#include "test_util.h"
#include "mosaic/tile_device.h"

#include "gpu.h"

#ifdef AEROMOSAIC_HAVE_CUDA
#include "aeromosaic_cuda.h"
#endif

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
    if (GetParam() == Tiles::Cuda) {
      SKIP_WITHOUT_GPU();
    }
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
  for (BlendMode blend : {BlendMode::Feather, BlendMode::Overwrite, BlendMode::Nadir}) {
    CanvasOptions o = options(Backend::Cpu, 256, blend);
    // Nadir with vignetting taken out and a gain per channel, through both.
    const float gain[3] = {1.1f, 0.93f, 1.02f};
    if (blend == BlendMode::Nadir) o.vignetting = -0.3f;
    Canvas cpu(o);
    const std::unique_ptr<Canvas> dev_canvas = canvas(o);
    Canvas& gpu = *dev_canvas;
    ASSERT_EQ(gpu.backend(), Backend::Cuda);
    for (int i = 0; i < 20; ++i) {
      const View v = view(i);
      const float* g = blend == BlendMode::Nadir ? gain : nullptr;
      const WarpStats a = cpu.warp(v.bgr, v.H, g), b = gpu.warp(v.bgr, v.H, g);
      EXPECT_NEAR(b.tiles_touched, a.tiles_touched, 2) << "frame " << i;
      EXPECT_EQ(b.covered.x0, a.covered.x0);
      EXPECT_EQ(b.covered.y1, a.covered.y1);
    }
    EXPECT_EQ(gpu.tiles(), cpu.tiles()) << "the same tiles: both backends find them by one geometric test";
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

TEST_P(DeviceCanvas, RenderLeavesPixelsWithoutTilesAlone) {
  // Two patches with a gap of empty tiles between them, the first moved to
  // host memory by the second (room on the device for two tiles): a region
  // drawn over both into an image filled with a marker colour keeps the
  // marker wherever no tile lies, as the CPU canvas does.
  CanvasOptions o = options(Backend::Cpu, 128, BlendMode::Feather);
  o.device_memory_limit = 2 * 128 * 128 * 7 + 512;
  const std::unique_ptr<Canvas> dev_canvas = canvas(o);
  Canvas& dev = *dev_canvas;
  Canvas cpu(options(Backend::Cpu, 128, BlendMode::Feather));
  for (int i = 0; i < 2; ++i) {
    const cv::Mat f = testing::terrain()(cv::Rect(100 + 700 * i, 100, 150, 100)).clone();
    Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
    H(0, 2) = 700.0 * i + 10.25;
    H(1, 2) = 20.5;
    cpu.warp(f, H);
    dev.warp(f, H);
  }
  ASSERT_GT(dev.device_tiles(), 0u);
  ASSERT_LT(dev.device_tiles(), dev.tiles()) << "the first patch is drawn by the host";
  const WorldRect region{-128, -128, 1024, 384};
  for (int type : {CV_8UC3, CV_8UC4})
    for (double scale : {1.0, 0.5}) {
      const cv::Size size(int(scale * double(region.width())), int(scale * double(region.height())));
      const cv::Scalar marker(77, 88, 99, 111);
      cv::Mat a(size, type, marker), b(size, type, marker);
      cpu.render_region(region, scale, {0.0, 0.0}, a);
      dev.render_region(region, scale, {0.0, 0.0}, b);
      cv::Mat left_a, left_b;
      cv::inRange(a, marker, marker, left_a);
      cv::inRange(b, marker, marker, left_b);
      const int kept = cv::countNonZero(left_a);
      EXPECT_GT(kept, int(size.area() / 2)) << "most of the region has no tile";
      EXPECT_EQ(cv::countNonZero(left_a != left_b), 0) << "type " << type << " scale " << scale;
      EXPECT_LT(cv::norm(a, b, cv::NORM_L1) / double(a.total() * a.channels()), 0.5);
    }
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

// A grey frame of `pitch` bytes a row.
FrameView grey_view(const std::uint8_t* data, std::size_t pitch, int width, int height) {
  FrameView f = bgr_frame(data, pitch, width, height);
  f.layout = FrameLayout::Gray;
  return f;
}

// Planes of a YUV 4:2:0 frame with padded rows: luma w x h, chroma
// (w + 1) / 2 x (h + 1) / 2 each, as NV12 and as I420 of the same samples.
struct Yuv420 {
  cv::Mat y, u, v;  // padded: the frame is the top-left of each
  cv::Mat uv;       // NV12's interleaved chroma, padded
  int width, height;
  FrameView nv12(const YuvMatrix& m = {}) const {
    FrameView f;
    f.layout = FrameLayout::Nv12;
    f.plane[0] = y.data;
    f.pitch[0] = y.step;
    f.plane[1] = uv.data;
    f.pitch[1] = uv.step;
    f.width = width;
    f.height = height;
    f.yuv = m;
    return f;
  }
  FrameView i420(const YuvMatrix& m = {}) const {
    FrameView f = nv12(m);
    f.layout = FrameLayout::I420;
    f.plane[1] = u.data;
    f.pitch[1] = u.step;
    f.plane[2] = v.data;
    f.pitch[2] = v.step;
    return f;
  }
};

// Luma from the terrain's grey, chroma from its colour (so edges have
// colour), every row padded by a few bytes.
Yuv420 yuv420_of(const cv::Mat& bgr) {
  Yuv420 f;
  f.width = bgr.cols;
  f.height = bgr.rows;
  const int cw = (f.width + 1) / 2, ch = (f.height + 1) / 2;
  cv::Mat grey, small, ycrcb;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  cv::resize(bgr, small, cv::Size(cw, ch), 0, 0, cv::INTER_AREA);
  cv::cvtColor(small, ycrcb, cv::COLOR_BGR2YCrCb);
  f.y = cv::Mat(f.height, f.width + 7, CV_8UC1, cv::Scalar(99));
  f.u = cv::Mat(ch, cw + 5, CV_8UC1, cv::Scalar(7));
  f.v = cv::Mat(ch, cw + 3, CV_8UC1, cv::Scalar(250));
  f.uv = cv::Mat(ch, 2 * cw + 6, CV_8UC1, cv::Scalar(1));
  // Luma in the studio range, as cameras deliver it.
  grey.convertTo(f.y(cv::Rect(0, 0, f.width, f.height)), CV_8U, 219.0 / 255.0, 16.0);
  for (int r = 0; r < ch; ++r)
    for (int c = 0; c < cw; ++c) {
      const cv::Vec3b p = ycrcb.at<cv::Vec3b>(r, c);
      const auto studio = [](int x) { return cv::saturate_cast<std::uint8_t>(128 + (x - 128) * 224.0 / 255.0); };
      f.u.at<std::uint8_t>(r, c) = f.uv.at<std::uint8_t>(r, 2 * c) = studio(p[2]);
      f.v.at<std::uint8_t>(r, c) = f.uv.at<std::uint8_t>(r, 2 * c + 1) = studio(p[1]);
    }
  return f;
}

// The frame as BGR, pixel by pixel through frame_pixel.
cv::Mat bgr_of(const FrameView& f) {
  cv::Mat out(f.height, f.width, CV_8UC3);
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) frame_pixel(f, x, y, out.ptr<std::uint8_t>(y) + 3 * x);
  return out;
}

// Grey and YUV frames are drawn as their BGR conversion: a grey frame bit for
// bit as the GRAY2BGR frame, NV12 bit for bit as I420 of the same samples,
// and both within 2 levels of OpenCV's conversion of the frame; odd sizes
// and padded rows included.
TEST_P(DeviceCanvas, GreyAndYuvFramesDrawTheirBgrConversion) {
  const CanvasOptions o = options(Backend::Cpu, 128, BlendMode::Feather);
  for (const cv::Size size : {cv::Size(321, 203), cv::Size(320, 200)}) {
    SCOPED_TRACE(::testing::Message() << size.width << "x" << size.height);
    const View v = view(3);
    const cv::Mat bgr = v.bgr(cv::Rect(0, 0, size.width, size.height)).clone();
    // Grey, in a padded buffer.
    cv::Mat padded(size.height, size.width + 9, CV_8UC1, cv::Scalar(200)), grey3;
    const cv::Mat grey = padded(cv::Rect(0, 0, size.width, size.height));
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
    cv::cvtColor(grey, grey3, cv::COLOR_GRAY2BGR);
    const FrameView g = grey_view(grey.data, grey.step, size.width, size.height);
    const std::unique_ptr<Canvas> a = canvas(o), b = canvas(o);
    a->warp(g, v.H);
    b->warp(grey3, v.H);
    expect_identical_mosaics(*a, *b);

    const Yuv420 yuv = yuv420_of(bgr);
    const std::unique_ptr<Canvas> n = canvas(o), i = canvas(o), c = canvas(o);
    n->warp(yuv.nv12(), v.H);
    i->warp(yuv.i420(), v.H);
    expect_identical_mosaics(*n, *i);
    // Each sample converted where it is read: the frame converted first draws the same.
    const std::unique_ptr<Canvas> pre = canvas(o);
    pre->warp(bgr_of(yuv.nv12()), v.H);
    expect_identical_mosaics(*n, *pre);
    // OpenCV's BT.601 studio-range conversion of the same samples (even
    // sizes: OpenCV's 4:2:0 conversions take no odd one).
    if (size.width % 2 == 0 && size.height % 2 == 0) {
      cv::Mat planar(size.height * 3 / 2, size.width, CV_8UC1), converted;
      yuv.y(cv::Rect(0, 0, size.width, size.height)).copyTo(planar(cv::Rect(0, 0, size.width, size.height)));
      const cv::Mat u = yuv.u(cv::Rect(0, 0, size.width / 2, size.height / 2)).clone();
      const cv::Mat w = yuv.v(cv::Rect(0, 0, size.width / 2, size.height / 2)).clone();
      std::memcpy(planar.ptr(size.height), u.data, u.total());
      std::memcpy(planar.ptr(size.height) + u.total(), w.data, w.total());
      cv::cvtColor(planar, converted, cv::COLOR_YUV2BGR_I420);
      c->warp(converted, v.H);
      const Difference d = compare(c->compose(), n->compose());
      EXPECT_EQ(d.coverage_mismatch, 0.0);
      EXPECT_LT(d.mean_abs, 0.5);
      EXPECT_GT(d.within_two, 0.999);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(TileDevices, DeviceCanvas, ::testing::Values(Tiles::Host, Tiles::Cuda),
                         [](const ::testing::TestParamInfo<Tiles>& i) {
                           return std::string(i.param == Tiles::Host ? "host" : "cuda");
                         });

// The kernels compute what the host emulation computes, bit for bit (both
// built without fused multiply-adds), through eviction and rendering.
GPU_TEST(CudaCanvas, KernelsMatchTheHostEmulationExactly) {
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

// A frame in device memory (of the runtime's context, named or not) draws
// what the same frame from host memory draws, grey and NV12 alike.
GPU_TEST(CudaCanvas, FramesInDeviceMemoryDrawAsFromHostMemory) {
#ifdef AEROMOSAIC_HAVE_CUDA
  const CanvasOptions o = options(Backend::Cuda, 128, BlendMode::Feather);
  const View v = view(2);
  const cv::Mat bgr = v.bgr(cv::Rect(0, 0, 321, 203)).clone();
  cv::Mat grey;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  const Yuv420 yuv = yuv420_of(bgr);
  for (const void* context : {static_cast<const void*>(nullptr), static_cast<const void*>(cuda::runtime_context().context)}) {
    cuda::DeviceFrame g, y, uv;
    g.upload(grey.data, grey.cols, grey.rows, grey.step);
    FrameView dg = grey_view(g.data(), g.pitch(), grey.cols, grey.rows);
    dg.on_device = true;
    dg.device_context = context;
    const FrameView hg = grey_view(grey.data, grey.step, grey.cols, grey.rows);
    Canvas a(o), b(o);
    a.warp(dg, v.H);
    b.warp(hg, v.H);
    expect_identical_mosaics(a, b);

    y.upload(yuv.y.data, yuv.width, yuv.height, yuv.y.step);
    uv.upload(yuv.uv.data, 2 * ((yuv.width + 1) / 2), (yuv.height + 1) / 2, yuv.uv.step);
    FrameView dn = yuv.nv12();
    dn.plane[0] = y.data();
    dn.pitch[0] = y.pitch();
    dn.plane[1] = uv.data();
    dn.pitch[1] = uv.pitch();
    dn.on_device = true;
    dn.device_context = context;
    Canvas c(o), d(o);
    c.warp(dn, v.H);
    d.warp(yuv.nv12(), v.H);
    expect_identical_mosaics(c, d);
  }
#endif
}

// A frame handed over in device memory while its producer is still writing
// it on the default stream (a GstCuda element of GStreamer 1.22 writes
// there; the canvas's stream is non-blocking): it is drawn as written, not
// as the memory held before, here black under a 200 ms kernel.
GPU_TEST(CudaCanvas, AFrameStillBeingWrittenIsDrawnOnceWritten) {
#ifdef AEROMOSAIC_HAVE_CUDA
  const CanvasOptions o = options(Backend::Cuda, 128, BlendMode::Overwrite);
  const View v = view(2);
  const cv::Mat bgr = v.bgr(cv::Rect(0, 0, 320, 200)).clone();
  cv::Mat grey;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  cuda::DeviceFrame g;
  const cv::Mat black = cv::Mat::zeros(grey.size(), CV_8UC1);
  g.upload(black.data, black.cols, black.rows, black.step);
  // The frame's rows at the device pitch, in page-locked memory.
  std::uint8_t* staged = static_cast<std::uint8_t*>(cuda::pinned_alloc(g.pitch() * grey.rows));
  for (int r = 0; r < grey.rows; ++r) std::memcpy(staged + r * g.pitch(), grey.ptr(r), grey.cols);
  cuda::write_behind_a_long_kernel(const_cast<std::uint8_t*>(g.data()), staged, g.pitch() * grey.rows, 200.0f);
  // The race a reader that does not wait meets: the frame is still black.
  std::vector<std::uint8_t> seen(g.pitch() * grey.rows, 1);
  cuda::read_without_waiting(seen.data(), g.data(), seen.size());
  EXPECT_EQ(*std::max_element(seen.begin(), seen.end()), 0) << "the producer had finished already: no race shown";
  FrameView dg = grey_view(g.data(), g.pitch(), grey.cols, grey.rows);
  dg.on_device = true;
  Canvas a(o), b(o);
  a.warp(dg, v.H);
  b.warp(grey_view(grey.data, grey.step, grey.cols, grey.rows), v.H);
  expect_identical_mosaics(a, b);
  cuda::pinned_free(staged);
#endif
}

// The device's conversion of one YUV sample: BT.601 studio range within a
// level of OpenCV's (which rounds its fixed-point coefficients; it also
// takes luma below 16 as 16, where the standard's equations go on below
// black, so luma from 16), and the standard's equations for BT.709 and full
// range.
TEST(FramePixel, YuvOfBt601StudioRangeAsOpenCvConvertsIt) {
  cv::Mat planar(3, 2, CV_8UC1), bgr;  // a 2x2 I420 frame: 4 luma, 1 Cb, 1 Cr
  std::uint8_t y[4], u, v;
  FrameView f;
  f.layout = FrameLayout::I420;
  f.plane[0] = y;
  f.pitch[0] = 2;
  f.plane[1] = &u;
  f.plane[2] = &v;
  f.pitch[1] = f.pitch[2] = 1;
  f.width = f.height = 2;
  int worst = 0;
  for (int Y = 16; Y < 256; Y += 5)
    for (int U = 0; U < 256; U += 15)
      for (int V = 0; V < 256; V += 15) {
        y[0] = y[1] = y[2] = y[3] = std::uint8_t(Y);
        u = std::uint8_t(U);
        v = std::uint8_t(V);
        planar.setTo(Y);
        planar.at<std::uint8_t>(2, 0) = u;
        planar.at<std::uint8_t>(2, 1) = v;
        cv::cvtColor(planar, bgr, cv::COLOR_YUV2BGR_I420);
        std::uint8_t p[3];
        frame_pixel(f, 1, 1, p);
        for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(int(p[c]) - int(bgr.at<cv::Vec3b>(1, 1)[c])));
      }
  EXPECT_LE(worst, 1);
  // BT.709, full range: white, black, and pure red's Y'CbCr.
  f.yuv = YuvMatrix{0.2126f, 0.0722f, true};
  const auto at = [&](int Y, int U, int V) {
    y[3] = std::uint8_t(Y);
    u = std::uint8_t(U);
    v = std::uint8_t(V);
    std::uint8_t p[3];
    frame_pixel(f, 1, 1, p);
    return cv::Vec3b(p[0], p[1], p[2]);
  };
  EXPECT_EQ(at(255, 128, 128), cv::Vec3b(255, 255, 255));
  EXPECT_EQ(at(0, 128, 128), cv::Vec3b(0, 0, 0));
  // Red (1, 0, 0): Y = Kr, Cb = -Kr / (2 (1 - Kb)), Cr = 1/2.
  const double kr = 0.2126, kb = 0.0722;
  const cv::Vec3b red = at(int(std::lround(255 * kr)), int(std::lround(128 - 255 * kr / (2 * (1 - kb)))), 255);
  EXPECT_LE(std::abs(int(red[2]) - 255), 1);
  EXPECT_LE(int(red[1]), 1);
  EXPECT_LE(int(red[0]), 1);
}

// The CPU canvas draws BGR frames; grey and YUV are the device's.
TEST(CpuCanvas, TakesBgrFramesOnly) {
  Canvas c(options(Backend::Cpu, 64, BlendMode::Feather));
  EXPECT_TRUE(c.takes(FrameLayout::Bgr));
  EXPECT_FALSE(c.takes(FrameLayout::Gray));
  EXPECT_FALSE(c.takes(FrameLayout::Nv12));
  const cv::Mat grey(32, 32, CV_8UC1, cv::Scalar(128));
  FrameView g = grey_view(grey.data, grey.step, 32, 32);
  EXPECT_THROW(c.warp(g, Eigen::Matrix3d::Identity()), std::invalid_argument);
  EXPECT_EQ(c.tiles(), 0u);
  Canvas d(options(Backend::Cpu, 64, BlendMode::Feather), std::make_unique<testing::HostTiles>(64, 1 << 20));
  EXPECT_TRUE(d.takes(FrameLayout::Gray) && d.takes(FrameLayout::Nv12) && d.takes(FrameLayout::I420));
  // Device memory is the CUDA canvas's alone.
  EXPECT_FALSE(c.takes_device_memory());
  EXPECT_FALSE(d.takes_device_memory());
  g.on_device = true;
  EXPECT_THROW(d.warp(g, Eigen::Matrix3d::Identity()), std::invalid_argument);
  EXPECT_EQ(d.tiles(), 0u);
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
