#include "deviceframemeta.h"

#include <gst/video/video.h>

namespace {

struct DeviceFrameMeta {
  GstMeta meta;
  std::shared_ptr<const aeromosaic::FrameView>* frame;
};

gboolean device_frame_init(GstMeta* meta, gpointer, GstBuffer*) {
  reinterpret_cast<DeviceFrameMeta*>(meta)->frame = nullptr;
  return TRUE;
}

void device_frame_free(GstMeta* meta, GstBuffer*) {
  auto* m = reinterpret_cast<DeviceFrameMeta*>(meta);
  delete m->frame;
  m->frame = nullptr;
}

gboolean device_frame_transform(GstBuffer* dest, GstMeta* meta, GstBuffer*, GQuark type, gpointer data) {
  const auto* src = reinterpret_cast<const DeviceFrameMeta*>(meta);
  if (!GST_META_TRANSFORM_IS_COPY(type) || static_cast<GstMetaTransformCopy*>(data)->region || !src->frame)
    return FALSE;
  if (!gst_buffer_is_writable(dest)) return FALSE;
  gst_buffer_add_aero_device_frame_meta(dest, *src->frame);
  return TRUE;
}

const GstMetaInfo* device_frame_meta_info() {
  static const GstMetaInfo* info = nullptr;
  if (g_once_init_enter(&info)) {
    const GstMetaInfo* i = gst_meta_register(GST_AERO_DEVICE_FRAME_META_API_TYPE, "GstAeroDeviceFrameMeta",
                                             sizeof(DeviceFrameMeta), device_frame_init, device_frame_free,
                                             device_frame_transform);
    g_once_init_leave(&info, i);
  }
  return info;
}

}  // namespace

GType gst_aero_device_frame_meta_api_get_type() {
  static GType type = 0;
  static const gchar* tags[] = {GST_META_TAG_MEMORY_STR, GST_META_TAG_VIDEO_STR, nullptr};
  if (g_once_init_enter(&type)) {
    const GType t = gst_meta_api_type_register("GstAeroDeviceFrameMetaAPI", tags);
    g_once_init_leave(&type, t);
  }
  return type;
}

void gst_buffer_add_aero_device_frame_meta(GstBuffer* buffer, std::shared_ptr<const aeromosaic::FrameView> frame) {
  auto* m = reinterpret_cast<DeviceFrameMeta*>(gst_buffer_add_meta(buffer, device_frame_meta_info(), nullptr));
  if (m) m->frame = new std::shared_ptr<const aeromosaic::FrameView>(std::move(frame));
}

std::shared_ptr<const aeromosaic::FrameView> gst_buffer_get_aero_device_frame(GstBuffer* buffer) {
  const auto* m = reinterpret_cast<const DeviceFrameMeta*>(gst_buffer_get_meta(buffer, GST_AERO_DEVICE_FRAME_META_API_TYPE));
  return m && m->frame ? *m->frame : nullptr;
}
