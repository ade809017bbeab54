/* The device copy of a frame, from orbextract to mosaicstitch.
 *
 * orbextract backend=cuda uploads a grey, NV12 or I420 frame in system
 * memory once (the whole frame, its features from the luma of that copy) and
 * attaches this meta when downstream asked for it (mosaicstitch backend=cuda
 * does, in its allocation answer); mosaicstitch then draws from the copy and
 * uploads nothing. Plugin-internal: not in the installed meta library.
 * Tagged "memory" and "video": a transform that changes the pixels drops
 * it, as does every transform but a whole-buffer copy (which shares it). An
 * element that draws into the frame in place between the two (an overlay)
 * would leave the copy behind: docs/gpu.md says where such elements go. */
#pragma once

#include <memory>

#include <gst/gst.h>

#include "core/image.h"

GType gst_aero_device_frame_meta_api_get_type();
#define GST_AERO_DEVICE_FRAME_META_API_TYPE (gst_aero_device_frame_meta_api_get_type())

// Attaches `frame` (in device memory, held while the meta lives) to `buffer`.
void gst_buffer_add_aero_device_frame_meta(GstBuffer* buffer, std::shared_ptr<const aeromosaic::FrameView> frame);
// The device copy of `buffer`'s frame, or null.
std::shared_ptr<const aeromosaic::FrameView> gst_buffer_get_aero_device_frame(GstBuffer* buffer);
