// FrameConverter against GstVideoConverter as videoconvert runs it (defaults,
// one thread): the same bytes for every input format the elements take.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>

#include <gst/video/video.h>
#include <gtest/gtest.h>

#include "core/parallel.h"
#include "frameconvert.h"

namespace aeromosaic::gst {
namespace {

// A frame of random bytes in `format`, its rows padded as GStreamer pads them.
struct RandomFrame {
  GstVideoInfo info{};
  GstBuffer* buffer = nullptr;
  GstVideoFrame frame{};

  RandomFrame(GstVideoFormat format, int w, int h, unsigned seed, const char* colorimetry = nullptr) {
    gst_video_info_set_format(&info, format, static_cast<guint>(w), static_cast<guint>(h));
    if (colorimetry) {
      EXPECT_TRUE(gst_video_colorimetry_from_string(&info.colorimetry, colorimetry)) << colorimetry;
    }
    buffer = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&info), nullptr);
    GstMapInfo map;
    gst_buffer_map(buffer, &map, GST_MAP_WRITE);
    std::mt19937 rng(seed);
    for (gsize i = 0; i < map.size; ++i) map.data[i] = static_cast<guint8>(rng());
    gst_buffer_unmap(buffer, &map);
    gst_video_frame_map(&frame, &info, buffer, GST_MAP_READ);
  }
  ~RandomFrame() {
    gst_video_frame_unmap(&frame);
    gst_buffer_unref(buffer);
  }
};

// The rows of `format` as videoconvert's defaults would write them.
std::vector<guint8> reference(const GstVideoFrame* in, GstVideoFormat format, int& stride) {
  GstVideoInfo out_info;
  gst_video_info_set_format(&out_info, format, GST_VIDEO_FRAME_WIDTH(in), GST_VIDEO_FRAME_HEIGHT(in));
  GstVideoConverter* c = gst_video_converter_new(const_cast<GstVideoInfo*>(&in->info), &out_info, nullptr);
  EXPECT_NE(c, nullptr);
  GstBuffer* b = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&out_info), nullptr);
  GstVideoFrame out;
  gst_video_frame_map(&out, &out_info, b, GST_MAP_WRITE);
  gst_video_converter_frame(c, in, &out);
  stride = GST_VIDEO_FRAME_PLANE_STRIDE(&out, 0);
  const guint8* p = static_cast<const guint8*>(GST_VIDEO_FRAME_PLANE_DATA(&out, 0));
  std::vector<guint8> bytes(p, p + std::size_t(stride) * GST_VIDEO_FRAME_HEIGHT(in));
  gst_video_frame_unmap(&out);
  gst_buffer_unref(b);
  gst_video_converter_free(c);
  return bytes;
}

// The converter's threads come from the engine's one thread budget (up to
// 8), not from the cores: a process limited to one thread converts on one.
TEST(FrameConverter, ThreadsFollowTheEnginesBudget) {
  const int saved = thread_budget();
  for (const int budget : {1, 2, 5, 12}) {
    set_thread_budget(budget);
    EXPECT_EQ(converter_threads(), static_cast<guint>(std::min(budget, 8))) << "budget " << budget;
  }
  set_thread_budget(saved);
}

TEST(FrameConverter, GivesVideoconvertsBytesForEveryInputFormat) {
  const GstVideoFormat formats[] = {GST_VIDEO_FORMAT_GRAY8, GST_VIDEO_FORMAT_RGB,  GST_VIDEO_FORMAT_BGR,
                                    GST_VIDEO_FORMAT_BGRx,  GST_VIDEO_FORMAT_BGRA, GST_VIDEO_FORMAT_RGBx,
                                    GST_VIDEO_FORMAT_RGBA,  GST_VIDEO_FORMAT_xRGB, GST_VIDEO_FORMAT_ABGR,
                                    GST_VIDEO_FORMAT_I420,  GST_VIDEO_FORMAT_NV12, GST_VIDEO_FORMAT_YUY2};
  FrameConverter converter;
  unsigned seed = 1;
  // An odd width pads every row; 64 rows split over the converter's threads.
  for (const int w : {37, 130}) {
    for (const GstVideoFormat f : formats) {
      for (const GstVideoFormat target : {GST_VIDEO_FORMAT_BGR, GST_VIDEO_FORMAT_GRAY8}) {
        SCOPED_TRACE(std::string(gst_video_format_to_string(f)) + " -> " + gst_video_format_to_string(target) +
                     " at width " + std::to_string(w));
        RandomFrame in(f, w, 64, seed++);
        int stride = 0;
        const std::vector<guint8> want = reference(&in.frame, target, stride);
        const cv::Mat got = converter.view(&in.frame, target);
        ASSERT_EQ(got.cols, w);
        ASSERT_EQ(got.rows, 64);
        const int bytes = w * (target == GST_VIDEO_FORMAT_BGR ? 3 : 1);
        int differing_rows = 0;
        for (int y = 0; y < 64; ++y)
          differing_rows += std::memcmp(got.ptr(y), want.data() + std::size_t(y) * stride, bytes) != 0;
        EXPECT_EQ(differing_rows, 0);
      }
    }
  }
}

// frame_view borrows the planes of BGR, GRAY8, NV12 and I420 frames with the
// caps' Y'CbCr matrix and range, and each pixel then converts as the
// standard's equations do in double precision (within a level).
TEST(FrameConverter, FrameViewConvertsYuvByItsColorimetry) {
  struct Case {
    GstVideoFormat format;
    const char* colorimetry;
    double kr, kb;
    bool full;
  };
  const Case cases[] = {{GST_VIDEO_FORMAT_I420, "bt601", 0.299, 0.114, false},
                        {GST_VIDEO_FORMAT_NV12, "bt709", 0.2126, 0.0722, false},
                        {GST_VIDEO_FORMAT_NV12, "1:0:0:0", 0.299, 0.114, true},  // full range, no matrix named
                        {GST_VIDEO_FORMAT_I420, "1:3:5:1", 0.2126, 0.0722, true}};
  for (const Case& c : cases) {
    SCOPED_TRACE(c.colorimetry);
    RandomFrame f(c.format, 37, 23, 11, c.colorimetry);
    FrameView v;
    ASSERT_TRUE(frame_view(&f.frame, v));
    EXPECT_EQ(v.layout, c.format == GST_VIDEO_FORMAT_NV12 ? FrameLayout::Nv12 : FrameLayout::I420);
    EXPECT_EQ(v.width, 37);
    EXPECT_EQ(v.height, 23);
    for (int i = 0; i < frame_planes(v.layout); ++i) {
      EXPECT_EQ(v.plane[i], GST_VIDEO_FRAME_PLANE_DATA(&f.frame, i));
      EXPECT_EQ(v.pitch[i], std::size_t(GST_VIDEO_FRAME_PLANE_STRIDE(&f.frame, i)));
    }
    EXPECT_NEAR(v.yuv.kr, c.kr, 1e-6);
    EXPECT_NEAR(v.yuv.kb, c.kb, 1e-6);
    EXPECT_EQ(v.yuv.full_range, c.full);
    int worst = 0;
    for (int y = 0; y < 23; ++y)
      for (int x = 0; x < 37; ++x) {
        const guint8* Yp = static_cast<const guint8*>(GST_VIDEO_FRAME_PLANE_DATA(&f.frame, 0));
        const guint8* P1 = static_cast<const guint8*>(GST_VIDEO_FRAME_PLANE_DATA(&f.frame, 1));
        const guint8* P2 = static_cast<const guint8*>(GST_VIDEO_FRAME_PLANE_DATA(&f.frame, 2));
        const int s0 = GST_VIDEO_FRAME_PLANE_STRIDE(&f.frame, 0), s1 = GST_VIDEO_FRAME_PLANE_STRIDE(&f.frame, 1),
                  s2 = GST_VIDEO_FRAME_PLANE_STRIDE(&f.frame, 2);
        const int Y = Yp[y * s0 + x];
        int U, V;
        if (c.format == GST_VIDEO_FORMAT_NV12) {
          U = P1[(y / 2) * s1 + 2 * (x / 2)];
          V = P1[(y / 2) * s1 + 2 * (x / 2) + 1];
        } else {
          U = P1[(y / 2) * s1 + x / 2];
          V = P2[(y / 2) * s2 + x / 2];
        }
        const double ys = c.full ? Y : (Y - 16) * 255.0 / 219.0;
        const double cb = c.full ? U - 128 : (U - 128) * 255.0 / 224.0;
        const double cr = c.full ? V - 128 : (V - 128) * 255.0 / 224.0;
        const double kg = 1 - c.kr - c.kb;
        const double rgb[3] = {ys + 2 * (1 - c.kr) * cr,
                               ys - (2 * c.kb * (1 - c.kb) * cb + 2 * c.kr * (1 - c.kr) * cr) / kg,
                               ys + 2 * (1 - c.kb) * cb};
        guint8 bgr[3];
        frame_pixel(v, x, y, bgr);
        for (int k = 0; k < 3; ++k) {
          const int expected = int(std::lround(std::min(255.0, std::max(0.0, rgb[2 - k]))));
          worst = std::max(worst, std::abs(int(bgr[k]) - expected));
        }
      }
    EXPECT_LE(worst, 1);
  }
  // BGR and GRAY8 are borrowed too; packed YUV and RGB orders are not layouts.
  for (GstVideoFormat g : {GST_VIDEO_FORMAT_BGR, GST_VIDEO_FORMAT_GRAY8}) {
    RandomFrame f(g, 9, 5, 3);
    FrameView v;
    ASSERT_TRUE(frame_view(&f.frame, v));
    EXPECT_EQ(v.layout, g == GST_VIDEO_FORMAT_BGR ? FrameLayout::Bgr : FrameLayout::Gray);
    EXPECT_EQ(v.plane[0], GST_VIDEO_FRAME_PLANE_DATA(&f.frame, 0));
  }
  for (GstVideoFormat g : {GST_VIDEO_FORMAT_YUY2, GST_VIDEO_FORMAT_RGB, GST_VIDEO_FORMAT_NV21}) {
    RandomFrame f(g, 9, 5, 3);
    FrameView v;
    EXPECT_FALSE(frame_view(&f.frame, v));
  }
}

}  // namespace
}  // namespace aeromosaic::gst
