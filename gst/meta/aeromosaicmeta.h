/* gst-aeromosaic buffer metas: ORB features and frame transforms.
 *
 * C-callable and installed with a pkg-config file (gstreamer-aeromosaic-meta-1.0)
 * so that applications can read what orbextract and hashmatch attach.
 *
 * Both metas are tagged "video", "size" and "orientation": they are copied on
 * a whole-buffer copy, rescaled by a video scale transform that keeps the
 * display aspect ratio, and dropped by one that changes it and by any other
 * transform (rather than kept wrong).
 *
 * The functions are real exported symbols with GObject-introspection
 * annotations: the library's GstAeromosaic-1.0 typelib lets Python and other
 * bindings read the metas (tests/gst/follow_flight.py).
 */
#ifndef __GST_AEROMOSAIC_META_H__
#define __GST_AEROMOSAIC_META_H__

#include <gst/gst.h>

G_BEGIN_DECLS

/**
 * GstAeroKeypoint:
 * @x: column in pixels of the frame the features were computed at
 * @y: row in pixels
 * @size: diameter of the described patch, pixels
 * @angle: orientation in degrees, [0, 360)
 * @response: corner strength (Harris score)
 * @octave: pyramid level the keypoint was detected on (0 = full resolution)
 */
typedef struct {
  gfloat x;
  gfloat y;
  gfloat size;
  gfloat angle;
  gfloat response;
  gint32 octave;
} GstAeroKeypoint;

/**
 * GstAeroMemoryType:
 * @GST_AERO_MEMORY_SYSTEM: keypoints and descriptors are in system memory
 * @GST_AERO_MEMORY_CUDA: the descriptors are also in CUDA device memory, at
 *     @device_descriptors (the system memory copy stays valid)
 */
typedef enum {
  GST_AERO_MEMORY_SYSTEM = 0,
  GST_AERO_MEMORY_CUDA = 1,
} GstAeroMemoryType;

#define GST_AERO_DESCRIPTOR_BYTES 32

/**
 * GstAeroFeaturesMeta:
 * @meta: parent #GstMeta
 * @frame_id: 0-based index of the frame in the stream, as counted by orbextract
 * @width: width in pixels of the frame the features were computed at
 * @height: height in pixels of that frame
 * @n_features: number of keypoints and descriptors
 * @keypoints: flat array of @n_features keypoints
 * @descriptors: contiguous block of @n_features x 32 bytes (ORB, 256 bits
 *     each), aligned to 64 bytes so it can be read as 64-bit words
 * @memory_type: where a further copy lives (see #GstAeroMemoryType)
 * @device_descriptors: when @memory_type is CUDA, the same @n_features x 32
 *     bytes in device memory of the CUDA runtime's device 0 (its primary
 *     context), valid as long as the meta; else NULL
 *
 * ORB features of one frame, attached by orbextract. The system memory
 * arrays are always filled; orbextract backend=cuda also leaves the
 * descriptors on the device, where hashmatch backend=cuda reads them without
 * an upload.
 */
typedef struct {
  GstMeta meta;

  guint64 frame_id;
  guint width;
  guint height;
  guint n_features;
  GstAeroKeypoint *keypoints;
  guint8 *descriptors;

  GstAeroMemoryType memory_type;
  gpointer device_descriptors;

  /*< private >*/
  gpointer _storage;
  gpointer _device_owner;
  gpointer _reserved[GST_PADDING - 1];
} GstAeroFeaturesMeta;

/**
 * GstAeroTransformStatus:
 * @GST_AERO_TRANSFORM_OK: registered to a keyframe of the current segment
 * @GST_AERO_TRANSFORM_LOST: not registered; the matrices are not valid
 * @GST_AERO_TRANSFORM_NEW_SEGMENT: first keyframe of a new segment
 */
typedef enum {
  GST_AERO_TRANSFORM_OK = 0,
  GST_AERO_TRANSFORM_LOST = 1,
  GST_AERO_TRANSFORM_NEW_SEGMENT = 2,
} GstAeroTransformStatus;

/**
 * GstAeroTransformModel:
 * @GST_AERO_MODEL_RIGID: rotation + translation
 * @GST_AERO_MODEL_SIMILARITY: rotation, uniform scale, translation
 * @GST_AERO_MODEL_AFFINE: general affine
 * @GST_AERO_MODEL_HOMOGRAPHY: planar projective
 */
typedef enum {
  GST_AERO_MODEL_RIGID = 0,
  GST_AERO_MODEL_SIMILARITY = 1,
  GST_AERO_MODEL_AFFINE = 2,
  GST_AERO_MODEL_HOMOGRAPHY = 3,
} GstAeroTransformModel;

/**
 * GstAeroTransformMeta:
 * @meta: parent #GstMeta
 * @frame_id: 0-based index of the frame as counted by hashmatch
 * @ref_frame_id: @frame_id of the keyframe this frame was registered to
 * @segment_id: segment id (a new segment starts after tracking is lost),
 *     -1 before the first segment
 * @is_keyframe: this frame became a keyframe
 * @status: see #GstAeroTransformStatus
 * @model: the model that was fitted
 * @width: frame width in pixels the matrices refer to
 * @height: frame height in pixels
 * @n_matches: descriptor matches against the reference keyframe
 * @n_inliers: matches consistent with the fitted model
 * @H_ref: row-major 3x3, frame px -> reference keyframe px
 * @H_world: row-major 3x3, frame px -> px of the segment's first keyframe
 *
 * Where a frame sits in the mosaic, attached by hashmatch.
 */
typedef struct {
  GstMeta meta;

  guint64 frame_id;
  guint64 ref_frame_id;
  gint segment_id;
  gboolean is_keyframe;
  GstAeroTransformStatus status;
  GstAeroTransformModel model;
  guint width;
  guint height;
  guint n_matches;
  guint n_inliers;
  gdouble H_ref[9];
  gdouble H_world[9];

  /*< private >*/
  gpointer _reserved[GST_PADDING];
} GstAeroTransformMeta;

GType gst_aero_features_meta_api_get_type (void);
const GstMetaInfo *gst_aero_features_meta_get_info (void);
#define GST_AERO_FEATURES_META_API_TYPE (gst_aero_features_meta_api_get_type ())
#define GST_AERO_FEATURES_META_INFO (gst_aero_features_meta_get_info ())

GType gst_aero_transform_meta_api_get_type (void);
const GstMetaInfo *gst_aero_transform_meta_get_info (void);
#define GST_AERO_TRANSFORM_META_API_TYPE (gst_aero_transform_meta_api_get_type ())
#define GST_AERO_TRANSFORM_META_INFO (gst_aero_transform_meta_get_info ())

/**
 * gst_buffer_add_aero_features_meta: (skip)
 * @buffer: a writable #GstBuffer
 * @frame_id: frame index
 * @width: frame width the features were computed at
 * @height: frame height
 * @n_features: number of features
 * @keypoints: (nullable): @n_features keypoints to copy, or NULL to leave them zeroed
 * @descriptors: (nullable): @n_features x 32 bytes to copy, or NULL to leave them zeroed
 *
 * Adds a features meta owning one allocation that holds both arrays. Not
 * introspected: the length of @descriptors, @n_features x 32, has no
 * annotation (bindings read features metas; orbextract makes them).
 *
 * Returns: (transfer none): the new meta
 */
GstAeroFeaturesMeta *gst_buffer_add_aero_features_meta (GstBuffer * buffer,
    guint64 frame_id, guint width, guint height, guint n_features,
    const GstAeroKeypoint * keypoints, const guint8 * descriptors);

/**
 * gst_aero_features_meta_set_device_descriptors: (skip)
 * @meta: a features meta
 * @device_descriptors: a device copy of the meta's descriptors
 *     (@n_features x 32 bytes, see #GstAeroFeaturesMeta)
 * @owner: (transfer full): a reference to whatever keeps @device_descriptors
 *     allocated; the meta drops it when freed
 * @owner_ref: takes one more reference to @owner (a copied meta holds one)
 * @owner_unref: drops a reference to @owner
 *
 * Records a device copy of the descriptors: @memory_type becomes CUDA. The
 * copy is shared, not duplicated, when the buffer or the meta is copied.
 * Not introspected: device memory and its owner's functions are for C.
 */
void gst_aero_features_meta_set_device_descriptors (GstAeroFeaturesMeta * meta,
    gpointer device_descriptors, gpointer owner, GBoxedCopyFunc owner_ref,
    GDestroyNotify owner_unref);

/**
 * gst_buffer_get_aero_features_meta:
 * @buffer: a #GstBuffer
 *
 * Finds the features meta orbextract attached to @buffer.
 *
 * Returns: (transfer none) (nullable): the features meta of @buffer, or NULL
 *     where it has none
 */
GstAeroFeaturesMeta *gst_buffer_get_aero_features_meta (GstBuffer * buffer);

/**
 * gst_aero_features_meta_get_keypoints:
 * @meta: a features meta
 * @n_keypoints: (out): where to store the number of keypoints, @n_features
 *
 * The keypoints as an array, for bindings that cannot follow the
 * @keypoints pointer of the struct.
 *
 * Returns: (transfer none) (array length=n_keypoints): the meta's keypoints,
 *     valid as long as the meta
 */
const GstAeroKeypoint *gst_aero_features_meta_get_keypoints (const
    GstAeroFeaturesMeta * meta, guint * n_keypoints);

/**
 * gst_aero_features_meta_get_descriptors:
 * @meta: a features meta
 * @n_bytes: (out): where to store the size of the block, @n_features x 32
 *
 * The descriptors as one block of bytes, descriptor i at i x 32, for
 * bindings that cannot follow the @descriptors pointer of the struct.
 *
 * Returns: (transfer none) (array length=n_bytes): the meta's descriptors,
 *     valid as long as the meta
 */
const guint8 *gst_aero_features_meta_get_descriptors (const
    GstAeroFeaturesMeta * meta, gsize * n_bytes);

/**
 * gst_aero_keypoint_scale_size:
 * @size: a keypoint's @size (patch diameter), pixels
 * @sx: horizontal scale factor
 * @sy: vertical scale factor
 *
 * The one rule for a keypoint's size when its frame is scaled by @sx
 * horizontally and @sy vertically: a patch of diameter @size becomes an
 * ellipse of axes @sx x @size and @sy x @size, and the size kept is the
 * diameter of the circle of the same area, sqrt (@sx x @sy) x @size. For a
 * uniform scale that is @sx x @size.
 * The metas' scale transform and hashmatch (which registers frames of a
 * stream whose size changes at its first frame's size) both use it.
 *
 * Returns: the scaled size, pixels
 */
gdouble gst_aero_keypoint_scale_size (gdouble size, gdouble sx, gdouble sy);

/**
 * gst_buffer_add_aero_transform_meta:
 * @buffer: a writable #GstBuffer
 *
 * Adds a transform meta with identity matrices and status LOST; the caller
 * fills in the fields.
 *
 * Returns: (transfer none): the new meta
 */
GstAeroTransformMeta *gst_buffer_add_aero_transform_meta (GstBuffer * buffer);

/**
 * gst_buffer_get_aero_transform_meta:
 * @buffer: a #GstBuffer
 *
 * Finds the transform meta hashmatch attached to @buffer.
 *
 * Returns: (transfer none) (nullable): the transform meta of @buffer, or NULL
 *     where it has none
 */
GstAeroTransformMeta *gst_buffer_get_aero_transform_meta (GstBuffer * buffer);

/**
 * gst_aero_transform_status_to_string:
 * @status: a #GstAeroTransformStatus
 *
 * Returns: the status's name as the trajectory file writes it: "ok", "lost",
 *     "new-segment"
 */
const gchar *gst_aero_transform_status_to_string (GstAeroTransformStatus status);

/**
 * gst_aero_transform_model_to_string:
 * @model: a #GstAeroTransformModel
 *
 * Returns: the model's name as the trajectory file writes it: "rigid",
 *     "similarity", "affine", "homography"
 */
const gchar *gst_aero_transform_model_to_string (GstAeroTransformModel model);

G_END_DECLS

#endif /* __GST_AEROMOSAIC_META_H__ */
