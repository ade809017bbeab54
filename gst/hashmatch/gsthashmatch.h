#pragma once

#include <gst/base/gstbasetransform.h>

G_BEGIN_DECLS

#define GST_TYPE_HASH_MATCH (gst_hash_match_get_type ())
G_DECLARE_FINAL_TYPE (GstHashMatch, gst_hash_match, GST, HASH_MATCH, GstBaseTransform)

GST_ELEMENT_REGISTER_DECLARE (hashmatch);

G_END_DECLS
