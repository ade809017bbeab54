#pragma once

#include <gst/video/gstvideofilter.h>

G_BEGIN_DECLS

#define GST_TYPE_ORB_EXTRACT (gst_orb_extract_get_type ())
G_DECLARE_FINAL_TYPE (GstOrbExtract, gst_orb_extract, GST, ORB_EXTRACT, GstVideoFilter)

GST_ELEMENT_REGISTER_DECLARE (orbextract);

G_END_DECLS
