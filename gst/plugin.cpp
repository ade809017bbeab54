/* The aeromosaic plugin: real-time aerial mosaicing elements. */
#include <gst/gst.h>

#include "hashmatch/gsthashmatch.h"
#include "mosaicstitch/gstmosaicstitch.h"
#include "orbextract/gstorbextract.h"
#include "core/parallel.h"

static gboolean plugin_init(GstPlugin* plugin) {
  // The engine's thread budget, read now: one set in the environment sets
  // OpenCV's pool before any element works.
  aeromosaic::thread_budget();
  gboolean ok = FALSE;
  ok |= GST_ELEMENT_REGISTER(orbextract, plugin);
  ok |= GST_ELEMENT_REGISTER(hashmatch, plugin);
  ok |= GST_ELEMENT_REGISTER(mosaicstitch, plugin);
  return ok;
}

GST_PLUGIN_DEFINE(GST_VERSION_MAJOR, GST_VERSION_MINOR, aeromosaic,
                  "Real-time aerial mosaicing: ORB features, hash-table matching, stitching", plugin_init,
                  AEROMOSAIC_VERSION, "LGPL", "gst-aeromosaic", "https://gst-aeromosaic.invalid")
