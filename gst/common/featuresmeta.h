/* The features meta and the engine's Features, both ways: the one place the
 * elements translate between them, device copy of the descriptors included. */
#pragma once

#include <gst/gst.h>

#include "meta/aeromosaicmeta.h"
#include "features/orb.h"

/* Attaches `f` to `buf` as frame `frame_id`; a device copy of the descriptors
 * goes with it, kept alive by the meta (and shared by copies of it). */
GstAeroFeaturesMeta* aero_attach_features(GstBuffer* buf, guint64 frame_id, const aeromosaic::Features& f);

/* `m` into `f`, reusing its storage. A device copy of the descriptors comes
 * along borrowed (f.device has no owner): valid while the meta is, so clear
 * f.device before the buffer goes on. */
void aero_read_features(const GstAeroFeaturesMeta* m, aeromosaic::Features& f);
