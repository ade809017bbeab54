/* gst-aeromosaic buffer metas. */
#include "aeromosaicmeta.h"

#include <math.h>
#include <string.h>

#include <gst/video/video.h>

static const gchar *meta_tags[] = { GST_META_TAG_VIDEO_STR,
  GST_META_TAG_VIDEO_SIZE_STR, GST_META_TAG_VIDEO_ORIENTATION_STR, NULL
};

/* ---- scaling ---- */

/* The scale factors of a video scale transform for a meta whose coordinates
 * are pixels of a width x height frame, or FALSE where the meta cannot
 * follow the transform and is to be dropped.
 *
 * videoscale and videoconvertscale (GStreamer 1.22) call the transform with
 * nothing but the input and output video infos. When the display aspect
 * ratio (width x par_n / par_d over height) of the two differs, they
 * letterbox the picture into a centred part of the output by default
 * (add-borders=true, borders computed from the two ratios), and stretch it
 * over the whole output with add-borders=false: the infos are the same
 * either way, so the transform cannot tell where the picture went. Scaling
 * by out/in per axis would be wrong in the first case, offsetting by the
 * borders wrong in the second; so such a scale drops the metas ("a meta is
 * dropped rather than wrong"), and hashmatch and mosaicstitch say so when a
 * frame comes without them. The ratios are compared as the scaler compares
 * them, reduced fractions, equal or not; when they are equal it adds no
 * borders and the picture fills the output, so out/in per axis is exact
 * (with the same ratio but other pixels, 640x360 at 1:1 to 640x640 at 16:9,
 * the two factors differ, and that is still exact). */
static gboolean
scale_factors (const GstVideoMetaTransform * t, guint width, guint height,
    gdouble * sx, gdouble * sy)
{
  const GstVideoInfo *in = t->in_info, *out = t->out_info;
  gint in_n, in_d, out_n, out_d;

  if (width == 0 || height == 0)
    return FALSE;
  if (!gst_util_fraction_multiply (GST_VIDEO_INFO_WIDTH (in),
          GST_VIDEO_INFO_HEIGHT (in), GST_VIDEO_INFO_PAR_N (in),
          GST_VIDEO_INFO_PAR_D (in), &in_n, &in_d)
      || !gst_util_fraction_multiply (GST_VIDEO_INFO_WIDTH (out),
          GST_VIDEO_INFO_HEIGHT (out), GST_VIDEO_INFO_PAR_N (out),
          GST_VIDEO_INFO_PAR_D (out), &out_n, &out_d))
    return FALSE;               /* no ratio to compare: cannot tell */
  if (in_n != out_n || in_d != out_d)
    return FALSE;
  *sx = (gdouble) GST_VIDEO_INFO_WIDTH (out) / width;
  *sy = (gdouble) GST_VIDEO_INFO_HEIGHT (out) / height;
  return TRUE;
}

gdouble
gst_aero_keypoint_scale_size (gdouble size, gdouble sx, gdouble sy)
{
  return size * sqrt (sx * sy);
}

/* ---- features meta ---- */

GType
gst_aero_features_meta_api_get_type (void)
{
  static GType type = 0;
  if (g_once_init_enter (&type)) {
    GType t = gst_meta_api_type_register ("GstAeroFeaturesMetaAPI", meta_tags);
    g_once_init_leave (&type, t);
  }
  return type;
}

static gboolean
features_init (GstMeta * meta, gpointer params, GstBuffer * buffer)
{
  GstAeroFeaturesMeta *m = (GstAeroFeaturesMeta *) meta;
  (void) params;
  (void) buffer;
  m->frame_id = 0;
  m->width = m->height = 0;
  m->n_features = 0;
  m->keypoints = NULL;
  m->descriptors = NULL;
  m->memory_type = GST_AERO_MEMORY_SYSTEM;
  m->device_descriptors = NULL;
  m->_storage = NULL;
  m->_device_owner = NULL;
  memset (m->_reserved, 0, sizeof (m->_reserved));
  return TRUE;
}

/* What keeps a device copy alive, and how to share it. */
typedef struct {
  gpointer owner;
  GBoxedCopyFunc ref;
  GDestroyNotify unref;
} DeviceOwner;

static void
features_free (GstMeta * meta, GstBuffer * buffer)
{
  GstAeroFeaturesMeta *m = (GstAeroFeaturesMeta *) meta;
  DeviceOwner *d = m->_device_owner;
  (void) buffer;
  g_free (m->_storage);
  m->_storage = NULL;
  if (d) {
    d->unref (d->owner);
    g_free (d);
    m->_device_owner = NULL;
  }
}

void
gst_aero_features_meta_set_device_descriptors (GstAeroFeaturesMeta * meta,
    gpointer device_descriptors, gpointer owner, GBoxedCopyFunc owner_ref,
    GDestroyNotify owner_unref)
{
  DeviceOwner *d;
  g_return_if_fail (meta != NULL);
  g_return_if_fail (device_descriptors != NULL && owner_ref != NULL
      && owner_unref != NULL);
  d = meta->_device_owner;
  if (d)
    d->unref (d->owner);
  else
    d = meta->_device_owner = g_new0 (DeviceOwner, 1);
  d->owner = owner;
  d->ref = owner_ref;
  d->unref = owner_unref;
  meta->device_descriptors = device_descriptors;
  meta->memory_type = GST_AERO_MEMORY_CUDA;
}

/* A copy of src's features meta on dest, sharing its device copy. */
static GstAeroFeaturesMeta *
features_copy (GstBuffer * dest, const GstAeroFeaturesMeta * src, guint width,
    guint height)
{
  const DeviceOwner *d = src->_device_owner;
  GstAeroFeaturesMeta *dst = gst_buffer_add_aero_features_meta (dest,
      src->frame_id, width, height, src->n_features, src->keypoints,
      src->descriptors);
  if (dst && d)
    gst_aero_features_meta_set_device_descriptors (dst,
        src->device_descriptors, d->ref (d->owner), d->ref, d->unref);
  return dst;
}

/* One block: keypoints, then descriptors at a 64-byte boundary. */
static void
features_allocate (GstAeroFeaturesMeta * m, guint n)
{
  gsize kp_bytes = (gsize) n * sizeof (GstAeroKeypoint);
  gsize desc_off = (kp_bytes + 63) & ~(gsize) 63;
  guint8 *block = g_malloc0 (desc_off + (gsize) n * GST_AERO_DESCRIPTOR_BYTES + 64);
  guint8 *aligned = (guint8 *) (((guintptr) block + 63) & ~(guintptr) 63);
  m->_storage = block;
  m->n_features = n;
  m->keypoints = (GstAeroKeypoint *) aligned;
  m->descriptors = aligned + desc_off;
}

static gboolean
features_transform (GstBuffer * dest, GstMeta * meta, GstBuffer * buffer,
    GQuark type, gpointer data)
{
  GstAeroFeaturesMeta *src = (GstAeroFeaturesMeta *) meta;
  GstAeroFeaturesMeta *dst;
  (void) buffer;

  if (!gst_buffer_is_writable (dest))
    return FALSE;
  if (GST_META_TRANSFORM_IS_COPY (type)) {
    GstMetaTransformCopy *copy = data;
    if (copy->region)
      return FALSE;             /* a part of the buffer: features may not apply */
    dst = features_copy (dest, src, src->width, src->height);
    return dst != NULL;
  }
  if (GST_VIDEO_META_TRANSFORM_IS_SCALE (type)) {
    GstVideoMetaTransform *t = data;
    gdouble sx, sy;
    guint i;
    if (!scale_factors (t, src->width, src->height, &sx, &sy))
      return FALSE;
    dst = features_copy (dest, src, GST_VIDEO_INFO_WIDTH (t->out_info),
        GST_VIDEO_INFO_HEIGHT (t->out_info));
    if (dst == NULL)
      return FALSE;             /* dest not writable */
    for (i = 0; i < dst->n_features; i++) {
      GstAeroKeypoint *k = &dst->keypoints[i];
      k->x = (gfloat) (k->x * sx);
      k->y = (gfloat) (k->y * sy);
      k->size = (gfloat) gst_aero_keypoint_scale_size (k->size, sx, sy);
    }
    return TRUE;
  }
  return FALSE;
}

const GstMetaInfo *
gst_aero_features_meta_get_info (void)
{
  static const GstMetaInfo *info = NULL;
  if (g_once_init_enter (&info)) {
    const GstMetaInfo *i = gst_meta_register (GST_AERO_FEATURES_META_API_TYPE,
        "GstAeroFeaturesMeta", sizeof (GstAeroFeaturesMeta),
        features_init, features_free, features_transform);
    g_once_init_leave (&info, i);
  }
  return info;
}

GstAeroFeaturesMeta *
gst_buffer_add_aero_features_meta (GstBuffer * buffer, guint64 frame_id,
    guint width, guint height, guint n_features,
    const GstAeroKeypoint * keypoints, const guint8 * descriptors)
{
  GstAeroFeaturesMeta *m;
  g_return_val_if_fail (GST_IS_BUFFER (buffer), NULL);
  g_return_val_if_fail (gst_buffer_is_writable (buffer), NULL);
  m = (GstAeroFeaturesMeta *) gst_buffer_add_meta (buffer,
      GST_AERO_FEATURES_META_INFO, NULL);
  m->frame_id = frame_id;
  m->width = width;
  m->height = height;
  features_allocate (m, n_features);
  if (keypoints && n_features)
    memcpy (m->keypoints, keypoints, (gsize) n_features * sizeof (GstAeroKeypoint));
  if (descriptors && n_features)
    memcpy (m->descriptors, descriptors, (gsize) n_features * GST_AERO_DESCRIPTOR_BYTES);
  return m;
}

GstAeroFeaturesMeta *
gst_buffer_get_aero_features_meta (GstBuffer * buffer)
{
  g_return_val_if_fail (GST_IS_BUFFER (buffer), NULL);
  return (GstAeroFeaturesMeta *) gst_buffer_get_meta (buffer,
      GST_AERO_FEATURES_META_API_TYPE);
}

const GstAeroKeypoint *
gst_aero_features_meta_get_keypoints (const GstAeroFeaturesMeta * meta,
    guint * n_keypoints)
{
  g_return_val_if_fail (meta != NULL && n_keypoints != NULL, NULL);
  *n_keypoints = meta->n_features;
  return meta->keypoints;
}

const guint8 *
gst_aero_features_meta_get_descriptors (const GstAeroFeaturesMeta * meta,
    gsize * n_bytes)
{
  g_return_val_if_fail (meta != NULL && n_bytes != NULL, NULL);
  *n_bytes = (gsize) meta->n_features * GST_AERO_DESCRIPTOR_BYTES;
  return meta->descriptors;
}

/* ---- transform meta ---- */

GType
gst_aero_transform_meta_api_get_type (void)
{
  static GType type = 0;
  if (g_once_init_enter (&type)) {
    GType t = gst_meta_api_type_register ("GstAeroTransformMetaAPI", meta_tags);
    g_once_init_leave (&type, t);
  }
  return type;
}

static void
set_identity (gdouble * h)
{
  memset (h, 0, 9 * sizeof (gdouble));
  h[0] = h[4] = h[8] = 1.0;
}

static gboolean
transform_init (GstMeta * meta, gpointer params, GstBuffer * buffer)
{
  GstAeroTransformMeta *m = (GstAeroTransformMeta *) meta;
  (void) params;
  (void) buffer;
  m->frame_id = m->ref_frame_id = 0;
  m->segment_id = -1;
  m->is_keyframe = FALSE;
  m->status = GST_AERO_TRANSFORM_LOST;
  m->model = GST_AERO_MODEL_SIMILARITY;
  m->width = m->height = 0;
  m->n_matches = m->n_inliers = 0;
  set_identity (m->H_ref);
  set_identity (m->H_world);
  memset (m->_reserved, 0, sizeof (m->_reserved));
  return TRUE;
}

/* H' = S H S^-1 for S = diag(sx, sy, 1): the same mapping in scaled pixels. */
static void
scale_homography (gdouble * h, gdouble sx, gdouble sy)
{
  h[1] *= sx / sy;
  h[2] *= sx;
  h[3] *= sy / sx;
  h[5] *= sy;
  h[6] /= sx;
  h[7] /= sy;
}

static gboolean
transform_transform (GstBuffer * dest, GstMeta * meta, GstBuffer * buffer,
    GQuark type, gpointer data)
{
  GstAeroTransformMeta *src = (GstAeroTransformMeta *) meta;
  GstAeroTransformMeta *dst;
  gdouble sx = 1.0, sy = 1.0;
  (void) buffer;

  if (!gst_buffer_is_writable (dest))
    return FALSE;
  if (GST_META_TRANSFORM_IS_COPY (type)) {
    GstMetaTransformCopy *copy = data;
    if (copy->region)
      return FALSE;
  } else if (!GST_VIDEO_META_TRANSFORM_IS_SCALE (type)
      || !scale_factors (data, src->width, src->height, &sx, &sy)) {
    return FALSE;
  }
  dst = gst_buffer_add_aero_transform_meta (dest);
  if (dst == NULL)
    return FALSE;               /* dest not writable */
  memcpy (((guint8 *) dst) + sizeof (GstMeta), ((guint8 *) src) + sizeof (GstMeta),
      sizeof (GstAeroTransformMeta) - sizeof (GstMeta));
  if (GST_VIDEO_META_TRANSFORM_IS_SCALE (type)) {
    GstVideoMetaTransform *t = data;
    dst->width = GST_VIDEO_INFO_WIDTH (t->out_info);
    dst->height = GST_VIDEO_INFO_HEIGHT (t->out_info);
    scale_homography (dst->H_ref, sx, sy);
    scale_homography (dst->H_world, sx, sy);
  }
  return TRUE;
}

const GstMetaInfo *
gst_aero_transform_meta_get_info (void)
{
  static const GstMetaInfo *info = NULL;
  if (g_once_init_enter (&info)) {
    const GstMetaInfo *i = gst_meta_register (GST_AERO_TRANSFORM_META_API_TYPE,
        "GstAeroTransformMeta", sizeof (GstAeroTransformMeta),
        transform_init, NULL, transform_transform);
    g_once_init_leave (&info, i);
  }
  return info;
}

GstAeroTransformMeta *
gst_buffer_add_aero_transform_meta (GstBuffer * buffer)
{
  g_return_val_if_fail (GST_IS_BUFFER (buffer), NULL);
  g_return_val_if_fail (gst_buffer_is_writable (buffer), NULL);
  return (GstAeroTransformMeta *) gst_buffer_add_meta (buffer,
      GST_AERO_TRANSFORM_META_INFO, NULL);
}

GstAeroTransformMeta *
gst_buffer_get_aero_transform_meta (GstBuffer * buffer)
{
  g_return_val_if_fail (GST_IS_BUFFER (buffer), NULL);
  return (GstAeroTransformMeta *) gst_buffer_get_meta (buffer,
      GST_AERO_TRANSFORM_META_API_TYPE);
}

const gchar *
gst_aero_transform_status_to_string (GstAeroTransformStatus status)
{
  switch (status) {
    case GST_AERO_TRANSFORM_OK:
      return "ok";
    case GST_AERO_TRANSFORM_LOST:
      return "lost";
    case GST_AERO_TRANSFORM_NEW_SEGMENT:
      return "new-segment";
  }
  return "unknown";
}

const gchar *
gst_aero_transform_model_to_string (GstAeroTransformModel model)
{
  switch (model) {
    case GST_AERO_MODEL_RIGID:
      return "rigid";
    case GST_AERO_MODEL_SIMILARITY:
      return "similarity";
    case GST_AERO_MODEL_AFFINE:
      return "affine";
    case GST_AERO_MODEL_HOMOGRAPHY:
      return "homography";
  }
  return "unknown";
}
