/* Converts mapped video frames of any raw format into the one format an
 * engine stage needs (GRAY8 for features, BGR for the canvas), with the
 * frame's real strides, through GstVideoConverter (its worker threads from
 * the engine's thread budget), or cv::cvtColor where the conversion only moves bytes (GRAY8 and the
 * RGB formats to BGR), which gives the same bytes. */
#pragma once

#include <gst/video/video.h>
#include <opencv2/core.hpp>

#include "mosaic/tile_device.h"

namespace aeromosaic::gst {

// The worker threads a conversion runs on: the thread budget, up to 8.
guint converter_threads();

class FrameConverter {
 public:
  FrameConverter() = default;
  FrameConverter(const FrameConverter&) = delete;
  FrameConverter& operator=(const FrameConverter&) = delete;
  ~FrameConverter() {
    reset();
    set_allocator(nullptr);
  }

  // A view of `frame` as `format` (GST_VIDEO_FORMAT_GRAY8 or _BGR). The view
  // borrows the frame itself when no conversion is needed (GRAY8 from the luma
  // plane of planar YUV), else an internal buffer valid until the next call.
  // Throws std::runtime_error when the conversion cannot be set up.
  cv::Mat view(const GstVideoFrame* frame, GstVideoFormat format);
  void reset();
  // Where the internal buffer is allocated from (null: system memory); takes
  // effect at the next conversion set-up.
  void set_allocator(GstAllocator* allocator);

 private:
  GstVideoConverter* converter_ = nullptr;
  GstVideoInfo in_{}, out_{};
  GstBuffer* buffer_ = nullptr;
  GstAllocator* allocator_ = nullptr;
  GstVideoFrame out_frame_{};
  bool mapped_ = false;
  int shuffle_ = -1;  // a cv::cvtColor code where the conversion only moves bytes
};

// Whether the format's first plane is an 8-bit luma plane usable as GRAY8.
bool has_luma_plane(GstVideoFormat format);

// The frame as the engine's FrameView when its format is one of the
// layouts (BGR, GRAY8, NV12, I420), borrowing its planes, with the
// Y'CbCr matrix and range of its caps' colorimetry (BT.601 where the caps
// name no matrix); false for any other format.
bool frame_view(const GstVideoFrame* frame, FrameView& view);

}  // namespace aeromosaic::gst
