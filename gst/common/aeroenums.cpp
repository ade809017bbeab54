#include "aeroenums.h"


namespace {

GType register_enum(const char* name, const GEnumValue* values) {
  return g_enum_register_static(name, values);
}

}  // namespace

GType gst_aero_backend_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_AERO_BACKEND_AUTO, "CUDA where a CUDA build finds a device, else CPU", "auto"},
      {GST_AERO_BACKEND_CPU, "CPU", "cpu"},
      {GST_AERO_BACKEND_CUDA, "CUDA (an error at start when unavailable)", "cuda"},
      {0, nullptr, nullptr}};
  if (g_once_init_enter(&type)) g_once_init_leave(&type, register_enum("GstAeroBackend", values));
  return type;
}

GType gst_aero_model_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_AERO_MODEL_CHOICE_RIGID, "Rotation + translation (3 dof)", "rigid"},
      {GST_AERO_MODEL_CHOICE_SIMILARITY, "Rotation, uniform scale, translation (4 dof): nadir flight", "similarity"},
      {GST_AERO_MODEL_CHOICE_AFFINE, "Affine (6 dof)", "affine"},
      {GST_AERO_MODEL_CHOICE_HOMOGRAPHY, "Homography (8 dof): tilted camera over flat ground", "homography"},
      {GST_AERO_MODEL_CHOICE_AUTO,
       "Similarity, or per frame a homography where it fits the matches significantly better (camera tilt)", "auto"},
      {0, nullptr, nullptr}};
  if (g_once_init_enter(&type)) g_once_init_leave(&type, register_enum("GstAeroModel", values));
  return type;
}

GType gst_aero_blend_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_AERO_BLEND_OVERWRITE, "Newest frame wins", "overwrite"},
      {GST_AERO_BLEND_FEATHER, "Average weighted by distance to the frame edge", "feather"},
      {GST_AERO_BLEND_NADIR, "Each pixel from the frame that sees it most directly, with narrow seams", "nadir"},
      {0, nullptr, nullptr}};
  if (g_once_init_enter(&type)) g_once_init_leave(&type, register_enum("GstAeroBlend", values));
  return type;
}

GType gst_aero_stitch_mode_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_AERO_STITCH_KEYFRAMES, "Stitch keyframes, and frames made keyframes later", "keyframes"},
      {GST_AERO_STITCH_ALL, "Stitch every registered frame", "all"},
      {0, nullptr, nullptr}};
  if (g_once_init_enter(&type)) g_once_init_leave(&type, register_enum("GstAeroStitchMode", values));
  return type;
}

aeromosaic::Backend gst_aero_backend_to_engine(GstAeroBackend backend) {
  switch (backend) {
    case GST_AERO_BACKEND_CPU: return aeromosaic::Backend::Cpu;
    case GST_AERO_BACKEND_CUDA: return aeromosaic::Backend::Cuda;
    default: return aeromosaic::Backend::Auto;
  }
}
