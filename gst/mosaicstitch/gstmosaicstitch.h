#pragma once

#include <gst/base/gstbasetransform.h>

G_BEGIN_DECLS

#define GST_TYPE_MOSAIC_STITCH (gst_mosaic_stitch_get_type ())
G_DECLARE_FINAL_TYPE (GstMosaicStitch, gst_mosaic_stitch, GST, MOSAIC_STITCH, GstBaseTransform)

GST_ELEMENT_REGISTER_DECLARE (mosaicstitch);

G_END_DECLS
