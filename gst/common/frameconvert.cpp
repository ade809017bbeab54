#include "frameconvert.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include <opencv2/imgproc.hpp>

#include "core/parallel.h"

namespace aeromosaic::gst {

bool has_luma_plane(GstVideoFormat f) {
  switch (f) {
    case GST_VIDEO_FORMAT_GRAY8:
    case GST_VIDEO_FORMAT_NV12:
    case GST_VIDEO_FORMAT_NV21:
    case GST_VIDEO_FORMAT_I420:
    case GST_VIDEO_FORMAT_YV12:
    case GST_VIDEO_FORMAT_Y42B:
    case GST_VIDEO_FORMAT_Y444:
      return true;
    default:
      return false;
  }
}

bool frame_view(const GstVideoFrame* frame, FrameView& view) {
  FrameLayout layout;
  switch (GST_VIDEO_FRAME_FORMAT(frame)) {
    case GST_VIDEO_FORMAT_BGR: layout = FrameLayout::Bgr; break;
    case GST_VIDEO_FORMAT_GRAY8: layout = FrameLayout::Gray; break;
    case GST_VIDEO_FORMAT_NV12: layout = FrameLayout::Nv12; break;
    case GST_VIDEO_FORMAT_I420: layout = FrameLayout::I420; break;
    default: return false;
  }
  view = FrameView{};
  view.layout = layout;
  view.width = GST_VIDEO_FRAME_WIDTH(frame);
  view.height = GST_VIDEO_FRAME_HEIGHT(frame);
  for (int i = 0; i < frame_planes(layout); ++i) {
    view.plane[i] = static_cast<const std::uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(frame, i));
    view.pitch[i] = static_cast<std::size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(frame, i));
  }
  const GstVideoColorimetry& c = GST_VIDEO_INFO_COLORIMETRY(&frame->info);
  gdouble kr, kb;
  if (gst_video_color_matrix_get_Kr_Kb(c.matrix, &kr, &kb)) {
    view.yuv.kr = static_cast<float>(kr);
    view.yuv.kb = static_cast<float>(kb);
  }
  view.yuv.full_range = c.range == GST_VIDEO_COLOR_RANGE_0_255;
  return true;
}

namespace {

// GstVideoConverter takes these to BGR by moving bytes alone (the same bytes:
// tests/gst/frameconvert_test.cpp); OpenCV's SIMD loops make the same moves
// several times faster (GRAY8 at 2704x1521: 1.5 ms against 8.8 ms on one core
// of a 2-core AMD EPYC). -1: none.
int bgr_shuffle(GstVideoFormat f) {
  switch (f) {
    case GST_VIDEO_FORMAT_GRAY8: return cv::COLOR_GRAY2BGR;
    case GST_VIDEO_FORMAT_RGB: return cv::COLOR_RGB2BGR;
    case GST_VIDEO_FORMAT_BGRx:
    case GST_VIDEO_FORMAT_BGRA: return cv::COLOR_BGRA2BGR;
    case GST_VIDEO_FORMAT_RGBx:
    case GST_VIDEO_FORMAT_RGBA: return cv::COLOR_RGBA2BGR;
    default: return -1;
  }
}

GstStructure* converter_options() {
  return gst_structure_new("options", GST_VIDEO_CONVERTER_OPT_THREADS, G_TYPE_UINT, converter_threads(), nullptr);
}

}  // namespace

// The budget (a 2.7K NV12 frame to BGR takes 13 ms on one core), up to 8,
// past which the converter's bands gain little.
guint converter_threads() { return static_cast<guint>(std::min(thread_budget(), 8)); }

void FrameConverter::reset() {
  if (mapped_) gst_video_frame_unmap(&out_frame_);
  mapped_ = false;
  if (converter_) gst_video_converter_free(converter_);
  converter_ = nullptr;
  if (buffer_) gst_buffer_unref(buffer_);
  buffer_ = nullptr;
}

void FrameConverter::set_allocator(GstAllocator* allocator) {
  if (allocator == allocator_) return;
  reset();
  if (allocator_) gst_object_unref(allocator_);
  allocator_ = allocator ? GST_ALLOCATOR(gst_object_ref(allocator)) : nullptr;
}

cv::Mat FrameConverter::view(const GstVideoFrame* frame, GstVideoFormat format) {
  const GstVideoInfo* info = &frame->info;
  const int w = GST_VIDEO_INFO_WIDTH(info), h = GST_VIDEO_INFO_HEIGHT(info);
  const GstVideoFormat in_format = GST_VIDEO_INFO_FORMAT(info);
  if (format == GST_VIDEO_FORMAT_GRAY8 && has_luma_plane(in_format)) {
    return cv::Mat(h, w, CV_8UC1, GST_VIDEO_FRAME_PLANE_DATA(frame, 0),
                   static_cast<std::size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(frame, 0)));
  }
  if (format == GST_VIDEO_FORMAT_BGR && in_format == GST_VIDEO_FORMAT_BGR) {
    return cv::Mat(h, w, CV_8UC3, GST_VIDEO_FRAME_PLANE_DATA(frame, 0),
                   static_cast<std::size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(frame, 0)));
  }
  if (mapped_) {
    gst_video_frame_unmap(&out_frame_);
    mapped_ = false;
  }
  if (!buffer_ || !gst_video_info_is_equal(&in_, info) || GST_VIDEO_INFO_FORMAT(&out_) != format) {
    reset();
    in_ = *info;
    gst_video_info_set_format(&out_, format, static_cast<guint>(w), static_cast<guint>(h));
    // The converter only converts pixels: rate and aspect must match its input.
    GST_VIDEO_INFO_FPS_N(&out_) = GST_VIDEO_INFO_FPS_N(&in_);
    GST_VIDEO_INFO_FPS_D(&out_) = GST_VIDEO_INFO_FPS_D(&in_);
    GST_VIDEO_INFO_PAR_N(&out_) = GST_VIDEO_INFO_PAR_N(&in_);
    GST_VIDEO_INFO_PAR_D(&out_) = GST_VIDEO_INFO_PAR_D(&in_);
    shuffle_ = format == GST_VIDEO_FORMAT_BGR ? bgr_shuffle(in_format) : -1;
    if (shuffle_ < 0) converter_ = gst_video_converter_new(&in_, &out_, converter_options());
    if (shuffle_ < 0 && !converter_)
      throw std::runtime_error(std::string("cannot convert ") + gst_video_format_to_string(in_format) + " to " +
                               gst_video_format_to_string(format));
    buffer_ = gst_buffer_new_allocate(allocator_, GST_VIDEO_INFO_SIZE(&out_), nullptr);
    if (!buffer_) throw std::runtime_error("cannot allocate the conversion buffer");
  }
  if (!gst_video_frame_map(&out_frame_, &out_, buffer_, GST_MAP_READWRITE))
    throw std::runtime_error("cannot map the conversion buffer");
  mapped_ = true;
  cv::Mat out(h, w, format == GST_VIDEO_FORMAT_GRAY8 ? CV_8UC1 : CV_8UC3, GST_VIDEO_FRAME_PLANE_DATA(&out_frame_, 0),
              static_cast<std::size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(&out_frame_, 0)));
  if (shuffle_ >= 0) {
    // Packed formats: the bytes of a pixel are its channels.
    const cv::Mat in(h, w, CV_MAKETYPE(CV_8U, GST_VIDEO_FRAME_COMP_PSTRIDE(frame, 0)), GST_VIDEO_FRAME_PLANE_DATA(frame, 0),
                     static_cast<std::size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(frame, 0)));
    cv::cvtColor(in, out, shuffle_);
    // Same size and type, so cvtColor wrote into the buffer rather than its own.
    if (out.data != GST_VIDEO_FRAME_PLANE_DATA(&out_frame_, 0)) throw std::logic_error("conversion left its buffer");
  } else {
    gst_video_converter_frame(converter_, frame, &out_frame_);
  }
  return out;
}

}  // namespace aeromosaic::gst
