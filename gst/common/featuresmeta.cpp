#include "featuresmeta.h"

#include <cstring>
#include <memory>

// Both directions copy keypoints as they are.
static_assert(sizeof(GstAeroKeypoint) == sizeof(aeromosaic::Keypoint), "the meta carries the engine's keypoints");

namespace {

using Owner = std::shared_ptr<const void>;

gpointer owner_ref(gpointer owner) { return new Owner(*static_cast<Owner*>(owner)); }
void owner_unref(gpointer owner) { delete static_cast<Owner*>(owner); }

}  // namespace

GstAeroFeaturesMeta* aero_attach_features(GstBuffer* buf, guint64 frame_id, const aeromosaic::Features& f) {
  GstAeroFeaturesMeta* m = gst_buffer_add_aero_features_meta(
      buf, frame_id, static_cast<guint>(f.width), static_cast<guint>(f.height), static_cast<guint>(f.size()),
      reinterpret_cast<const GstAeroKeypoint*>(f.keypoints.data()),
      reinterpret_cast<const guint8*>(f.descriptor_words.data()));
  if (m && f.device.words)
    gst_aero_features_meta_set_device_descriptors(m, const_cast<std::uint64_t*>(f.device.words),
                                                  new Owner(f.device.owner), owner_ref, owner_unref);
  return m;
}

void aero_read_features(const GstAeroFeaturesMeta* m, aeromosaic::Features& f) {
  f.width = static_cast<int>(m->width);
  f.height = static_cast<int>(m->height);
  f.resize(m->n_features);
  if (m->n_features) {
    std::memcpy(static_cast<void*>(f.keypoints.data()), m->keypoints, sizeof(GstAeroKeypoint) * m->n_features);
    std::memcpy(f.descriptor_words.data(), m->descriptors, GST_AERO_DESCRIPTOR_BYTES * m->n_features);
  }
  if (m->memory_type == GST_AERO_MEMORY_CUDA && m->device_descriptors)
    f.device.words = static_cast<const std::uint64_t*>(m->device_descriptors);
}
