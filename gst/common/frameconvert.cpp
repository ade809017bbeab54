#include "frameconvert.h"

#include <stdexcept>
#include <string>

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
  if (!converter_ || !gst_video_info_is_equal(&in_, info) || GST_VIDEO_INFO_FORMAT(&out_) != format) {
    reset();
    in_ = *info;
    gst_video_info_set_format(&out_, format, static_cast<guint>(w), static_cast<guint>(h));
    // The converter only converts pixels: rate and aspect must match its input.
    GST_VIDEO_INFO_FPS_N(&out_) = GST_VIDEO_INFO_FPS_N(&in_);
    GST_VIDEO_INFO_FPS_D(&out_) = GST_VIDEO_INFO_FPS_D(&in_);
    GST_VIDEO_INFO_PAR_N(&out_) = GST_VIDEO_INFO_PAR_N(&in_);
    GST_VIDEO_INFO_PAR_D(&out_) = GST_VIDEO_INFO_PAR_D(&in_);
    converter_ = gst_video_converter_new(&in_, &out_, nullptr);
    if (!converter_)
      throw std::runtime_error(std::string("cannot convert ") + gst_video_format_to_string(in_format) + " to " +
                               gst_video_format_to_string(format));
    buffer_ = gst_buffer_new_allocate(allocator_, GST_VIDEO_INFO_SIZE(&out_), nullptr);
    if (!buffer_) throw std::runtime_error("cannot allocate the conversion buffer");
  }
  if (!gst_video_frame_map(&out_frame_, &out_, buffer_, GST_MAP_READWRITE))
    throw std::runtime_error("cannot map the conversion buffer");
  mapped_ = true;
  gst_video_converter_frame(converter_, frame, &out_frame_);
  return cv::Mat(h, w, format == GST_VIDEO_FORMAT_GRAY8 ? CV_8UC1 : CV_8UC3,
                 GST_VIDEO_FRAME_PLANE_DATA(&out_frame_, 0),
                 static_cast<std::size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(&out_frame_, 0)));
}

}  // namespace aeromosaic::gst
