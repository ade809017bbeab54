/* Enum GTypes shared by the elements, so gst-inspect-1.0 lists their values. */
#pragma once

#include <glib-object.h>

G_BEGIN_DECLS

typedef enum {
  GST_AERO_BACKEND_AUTO = 0,
  GST_AERO_BACKEND_CPU = 1,
  GST_AERO_BACKEND_CUDA = 2,
} GstAeroBackend;

/* hashmatch's model property: one of the fitted models, or auto. */
typedef enum {
  GST_AERO_MODEL_CHOICE_RIGID = 0,
  GST_AERO_MODEL_CHOICE_SIMILARITY = 1,
  GST_AERO_MODEL_CHOICE_AFFINE = 2,
  GST_AERO_MODEL_CHOICE_HOMOGRAPHY = 3,
  GST_AERO_MODEL_CHOICE_AUTO = 4,
} GstAeroModelChoice;

typedef enum {
  GST_AERO_BLEND_OVERWRITE = 0,
  GST_AERO_BLEND_FEATHER = 1,
  GST_AERO_BLEND_NADIR = 2,
} GstAeroBlend;

typedef enum {
  GST_AERO_STITCH_KEYFRAMES = 0,
  GST_AERO_STITCH_ALL = 1,
} GstAeroStitchMode;

GType gst_aero_backend_get_type (void);
GType gst_aero_model_get_type (void);
GType gst_aero_blend_get_type (void);
GType gst_aero_stitch_mode_get_type (void);
#define GST_TYPE_AERO_BACKEND (gst_aero_backend_get_type ())
#define GST_TYPE_AERO_MODEL (gst_aero_model_get_type ())
#define GST_TYPE_AERO_BLEND (gst_aero_blend_get_type ())
#define GST_TYPE_AERO_STITCH_MODE (gst_aero_stitch_mode_get_type ())

G_END_DECLS

#ifdef __cplusplus
#include "core/backend.h"

/* The engine's backend for a `backend` property value. */
aeromosaic::Backend gst_aero_backend_to_engine(GstAeroBackend backend);
#endif
