// FrameConverter against GstVideoConverter as videoconvert runs it (defaults,
// one thread): the same bytes for every input format the elements take.
#include <cstring>
#include <random>

#include <gst/video/video.h>
#include <gtest/gtest.h>

#include "frameconvert.h"

namespace aeromosaic::gst {
namespace {

// A frame of random bytes in `format`, its rows padded as GStreamer pads them.
struct RandomFrame {
  GstVideoInfo info{};
  GstBuffer* buffer = nullptr;
  GstVideoFrame frame{};

  RandomFrame(GstVideoFormat format, int w, int h, unsigned seed) {
    gst_video_info_set_format(&info, format, static_cast<guint>(w), static_cast<guint>(h));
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

}  // namespace
}  // namespace aeromosaic::gst
