/**
 * SECTION:element-orbextract
 * @title: orbextract
 *
 * Detects ORB features (oriented FAST corners, rotated BRIEF 256-bit
 * descriptors) in every frame and attaches them as a #GstAeroFeaturesMeta.
 * Video passes through unchanged (in place, memory is only read). Every
 * frame is processed: unlike other video filters, `qos` is off by default,
 * so a display sink that falls behind makes it drop nothing.
 *
 * Grayscale and planar or semi-planar YUV input is used as is (the luma plane,
 * with its stride); RGB input is converted to gray internally. In builds with
 * GstCuda the luma formats are also taken in CUDA memory
 * (video/x-raw(memory:CUDAMemory), from cudaupload or a hardware decoder):
 * backend=cuda reads them on the device (and offers those elements its own
 * CUDA context, so no copy between contexts is needed), backend=cpu has them
 * downloaded. For system memory, backend=cuda offers upstream page-locked
 * memory, from which a frame's upload is a direct DMA. With backend=cuda the
 * descriptors also stay on the device, recorded in the meta for hashmatch
 * backend=cuda. Where downstream asks for it (mosaicstitch backend=cuda does,
 * in its allocation answer), a grey, NV12 or I420 frame in system memory is
 * uploaded whole, once: the features come from that copy's luma and the copy
 * goes on with the buffer, so mosaicstitch draws from it and the frame
 * crosses to the device once. backend=auto (the default) is cuda where a
 * device is present.
 *
 * With `grid` on (the default), the frame is cut into `grid-cols` x
 * `grid-rows` cells with an equal share of `max-features` each, and cells left
 * short are searched again at full resolution with `min-fast-threshold`:
 * aerial frames have wide textureless areas (water, fields, roofs) and
 * registration needs spread.
 *
 * On the CPU (cv::ORB, its pyramid built once), `n-threads` above 1 cuts
 * each pyramid level into up to that many horizontal bands, each detected
 * and described on its own thread; a corner is found where one thread finds
 * it, but the strongest are kept per band, so the features are close to,
 * not identical with, one thread's (the same on every run).
 *
 * No corner lies within `edge-threshold` pixels of an edge: frames so small
 * that this border takes more than half of them (240x135 at the default 31)
 * get one warning naming the largest threshold that leaves 60 %.
 *
 * Reads: nothing. Writes: #GstAeroFeaturesMeta (frame id = 0-based count of
 * frames this element has seen since it started).
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 videotestsrc num-buffers=30 pattern=ball ! orbextract max-features=1000 ! fakesink
 * ]|
 */
#include "gstorbextract.h"

#include <algorithm>
#include <exception>
#include <iterator>
#include <memory>
#include <mutex>
#include <stdexcept>

#ifdef AEROMOSAIC_HAVE_GSTCUDA
#include <gst/cuda/gstcudacontext.h>
#include <gst/cuda/gstcudaloader.h>
#include <gst/cuda/gstcudamemory.h>
#include <gst/cuda/gstcudautils.h>
#endif

#include "common/aeroenums.h"
#include "common/deviceframemeta.h"
#include "common/featuresmeta.h"
#include "common/frameconvert.h"
#include "common/pinnedallocator.h"
#include "features/orb.h"
#include "core/parallel.h"

GST_DEBUG_CATEGORY_STATIC(gst_orb_extract_debug);
#define GST_CAT_DEFAULT gst_orb_extract_debug

namespace {

const aeromosaic::OrbOptions kDefaults{};
constexpr GstAeroBackend DEFAULT_PROP_BACKEND = GST_AERO_BACKEND_AUTO;

enum {
  PROP_0,
  PROP_MAX_FEATURES,
  PROP_SCALE_FACTOR,
  PROP_N_LEVELS,
  PROP_FAST_THRESHOLD,
  PROP_EDGE_THRESHOLD,
  PROP_GRID,
  PROP_GRID_COLS,
  PROP_GRID_ROWS,
  PROP_MIN_FAST_THRESHOLD,
  PROP_N_THREADS,
  PROP_BACKEND,
};

struct State {
  aeromosaic::OrbOptions options;            // under the object lock
  GstAeroBackend backend = DEFAULT_PROP_BACKEND;
  bool need_update = true;                   // options changed since the extractor was made
  std::unique_ptr<aeromosaic::FeatureExtractor> extractor;  // streaming thread only
  aeromosaic::Features features;
  aeromosaic::gst::FrameConverter converter;
  guint64 frame_id = 0;
  bool cuda_input = false;                   // the caps say memory:CUDAMemory
  bool share_frame = false;                  // downstream asked for the device copy of the frame
  bool ask_share = false;                    // ask it at the next frame
  int warned_small[3] = {0, 0, 0};           // width, height, edge threshold last warned about
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  std::mutex cuda_context_lock;              // (GStreamer's debug log takes the object lock)
  GstCudaContext* cuda_context = nullptr;    // shared with CUDA neighbours, under cuda_context_lock
  ~State() { gst_clear_object(&cuda_context); }
#endif
};

}  // namespace

struct _GstOrbExtract {
  GstVideoFilter parent;
  State* state;
};

#define VIDEO_FORMATS "{ GRAY8, NV12, NV21, I420, YV12, Y42B, Y444, RGB, BGR, RGBx, BGRx, RGBA, BGRA }"
// In CUDA memory: formats whose first plane is the luma the extractor reads.
#define LUMA_FORMATS "{ GRAY8, NV12, NV21, I420, YV12, Y42B, Y444 }"

G_DEFINE_TYPE_WITH_CODE(GstOrbExtract, gst_orb_extract, GST_TYPE_VIDEO_FILTER,
                        GST_DEBUG_CATEGORY_INIT(gst_orb_extract_debug, "orbextract", 0,
                                                "ORB feature extraction"));
GST_ELEMENT_REGISTER_DEFINE(orbextract, "orbextract", GST_RANK_NONE, GST_TYPE_ORB_EXTRACT);

static void gst_orb_extract_set_property(GObject* object, guint prop_id, const GValue* value, GParamSpec* pspec) {
  GstOrbExtract* self = GST_ORB_EXTRACT(object);
  GST_OBJECT_LOCK(self);
  aeromosaic::OrbOptions& o = self->state->options;
  switch (prop_id) {
    case PROP_MAX_FEATURES: o.max_features = g_value_get_int(value); break;
    case PROP_SCALE_FACTOR: o.scale_factor = static_cast<float>(g_value_get_double(value)); break;
    case PROP_N_LEVELS: o.n_levels = g_value_get_int(value); break;
    case PROP_FAST_THRESHOLD: o.fast_threshold = g_value_get_int(value); break;
    case PROP_EDGE_THRESHOLD: o.edge_threshold = g_value_get_int(value); break;
    case PROP_GRID: o.grid = g_value_get_boolean(value); break;
    case PROP_GRID_COLS: o.grid_cols = g_value_get_int(value); break;
    case PROP_GRID_ROWS: o.grid_rows = g_value_get_int(value); break;
    case PROP_MIN_FAST_THRESHOLD: o.min_fast_threshold = g_value_get_int(value); break;
    case PROP_N_THREADS: o.threads = static_cast<int>(g_value_get_uint(value)); break;
    case PROP_BACKEND: self->state->backend = static_cast<GstAeroBackend>(g_value_get_enum(value)); break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      GST_OBJECT_UNLOCK(self);
      return;
  }
  self->state->need_update = true;
  GST_OBJECT_UNLOCK(self);
}

static void gst_orb_extract_get_property(GObject* object, guint prop_id, GValue* value, GParamSpec* pspec) {
  GstOrbExtract* self = GST_ORB_EXTRACT(object);
  GST_OBJECT_LOCK(self);
  const aeromosaic::OrbOptions& o = self->state->options;
  switch (prop_id) {
    case PROP_MAX_FEATURES: g_value_set_int(value, o.max_features); break;
    case PROP_SCALE_FACTOR: g_value_set_double(value, o.scale_factor); break;
    case PROP_N_LEVELS: g_value_set_int(value, o.n_levels); break;
    case PROP_FAST_THRESHOLD: g_value_set_int(value, o.fast_threshold); break;
    case PROP_EDGE_THRESHOLD: g_value_set_int(value, o.edge_threshold); break;
    case PROP_GRID: g_value_set_boolean(value, o.grid); break;
    case PROP_GRID_COLS: g_value_set_int(value, o.grid_cols); break;
    case PROP_GRID_ROWS: g_value_set_int(value, o.grid_rows); break;
    case PROP_MIN_FAST_THRESHOLD: g_value_set_int(value, o.min_fast_threshold); break;
    case PROP_N_THREADS: g_value_set_uint(value, static_cast<guint>(o.threads)); break;
    case PROP_BACKEND: g_value_set_enum(value, self->state->backend); break;
    default: G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec); break;
  }
  GST_OBJECT_UNLOCK(self);
}

// The backend property, read from any thread.
static GstAeroBackend backend_of(GstOrbExtract* self) {
  GST_OBJECT_LOCK(self);
  const GstAeroBackend backend = self->state->backend;
  GST_OBJECT_UNLOCK(self);
  return backend;
}

#ifdef AEROMOSAIC_HAVE_GSTCUDA
// Whether the backend property resolves to the CUDA extractor.
static bool wants_cuda(GstOrbExtract* self) {
  return aeromosaic::resolve(gst_aero_backend_to_engine(backend_of(self))) == aeromosaic::Backend::Cuda;
}
#endif

// Posts a warning when the negotiated frames are so small that
// edge-threshold leaves too little of them to find corners in (once per
// size and threshold).
static void warn_if_frames_small(GstOrbExtract* self, const aeromosaic::OrbOptions& options, const GstVideoInfo& info) {
  const int w = GST_VIDEO_INFO_WIDTH(&info), h = GST_VIDEO_INFO_HEIGHT(&info);
  const int suggested = aeromosaic::suggested_edge_threshold(options, w, h);
  int* warned = self->state->warned_small;
  if (suggested == 0 || (warned[0] == w && warned[1] == h && warned[2] == options.edge_threshold)) return;
  warned[0] = w;
  warned[1] = h;
  warned[2] = options.edge_threshold;
  const int e = options.edge_threshold;
  const double left = 100.0 * aeromosaic::detectable_fraction(e, w, h);
  GST_ELEMENT_WARNING(self, STREAM, FORMAT,
                      ("%dx%d frames are small for edge-threshold=%d: corners are found in only %.0f %% of each "
                       "frame, too few to register reliably; set edge-threshold=%d",
                       w, h, e, left, suggested),
                      ("no corner lies within edge-threshold pixels of an edge (docs/elements.md, \"Small "
                       "frames\")"));
}

// (Re)creates the extractor when the options changed. Posts the error and
// returns FALSE when they are refused.
static gboolean gst_orb_extract_update(GstOrbExtract* self) {
  GST_OBJECT_LOCK(self);
  const bool need = self->state->need_update;
  const aeromosaic::OrbOptions options = self->state->options;
  const GstAeroBackend backend = self->state->backend;
  self->state->need_update = false;
  GST_OBJECT_UNLOCK(self);
  if (!need && self->state->extractor) return TRUE;
  try {
    self->state->extractor = aeromosaic::make_feature_extractor(options, gst_aero_backend_to_engine(backend));
    GST_INFO_OBJECT(self, "ORB on %s: %d features, %d levels x %.2f, FAST %d, grid %s, %d threads",
                    aeromosaic::to_string(self->state->extractor->backend()), options.max_features, options.n_levels,
                    options.scale_factor, options.fast_threshold, options.grid ? "on" : "off", options.threads);
    warn_if_frames_small(self, options, GST_VIDEO_FILTER(self)->in_info);
    self->state->ask_share = true;  // another backend may share differently
    return TRUE;
  } catch (const std::invalid_argument& e) {
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS, ("Invalid orbextract settings: %s", e.what()), (nullptr));
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, LIBRARY, INIT, ("Cannot set up the ORB extractor: %s", e.what()), (nullptr));
  }
  return FALSE;
}

static gboolean gst_orb_extract_start(GstBaseTransform* trans) {
  GstOrbExtract* self = GST_ORB_EXTRACT(trans);
  self->state->frame_id = 0;
  std::fill(std::begin(self->state->warned_small), std::end(self->state->warned_small), 0);
  GST_OBJECT_LOCK(self);
  self->state->need_update = true;
  GST_OBJECT_UNLOCK(self);
  return gst_orb_extract_update(self);
}

static gboolean gst_orb_extract_stop(GstBaseTransform* trans) {
  GstOrbExtract* self = GST_ORB_EXTRACT(trans);
  self->state->extractor.reset();
  self->state->converter.reset();
  return TRUE;
}

static gboolean gst_orb_extract_set_info(GstVideoFilter* filter, GstCaps* incaps, GstVideoInfo* in_info, GstCaps*,
                                         GstVideoInfo*) {
  GstOrbExtract* self = GST_ORB_EXTRACT(filter);
  self->state->cuda_input = gst_aero_caps_have_cuda_memory(incaps);
  GST_OBJECT_LOCK(self);
  const aeromosaic::OrbOptions options = self->state->options;
  GST_OBJECT_UNLOCK(self);
  warn_if_frames_small(self, options, *in_info);  // (the filter's in_info is set after this returns)
  // Whether downstream draws from the device copy of a frame is asked at
  // the next frame, once downstream has these caps too.
  self->state->share_frame = false;
  self->state->ask_share = true;
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  if (self->state->cuda_input) {
    gst_cuda_memory_init_once();
    if (!wants_cuda(self))
      GST_ELEMENT_WARNING(self, STREAM, FORMAT,
                          ("orbextract on the CPU takes CUDA memory by downloading every frame: set backend=cuda to "
                           "keep frames on the device"),
                          (nullptr));
  }
#endif
  return TRUE;
}

// CUDA memory stays where it is: upstream allocates its own CUDA pool, so
// the query goes on downstream instead of getting a system-memory pool here.
// System memory for the CUDA extractor: where downstream proposes no pool
// and no allocator but plain system memory (fakesink, appsink, the other
// elements of this plugin), the answer names the pinned allocator instead,
// so upstream's pool allocates page-locked memory and each frame's upload
// is a direct DMA.
static gboolean gst_orb_extract_propose_allocation(GstBaseTransform* trans, GstQuery* decide, GstQuery* query) {
  GstCaps* caps = nullptr;
  gst_query_parse_allocation(query, &caps, nullptr);
  if (caps && gst_aero_caps_have_cuda_memory(caps)) return gst_pad_peer_query(GST_BASE_TRANSFORM_SRC_PAD(trans), query);
  const gboolean answered =
      GST_BASE_TRANSFORM_CLASS(gst_orb_extract_parent_class)->propose_allocation(trans, decide, query);
  return gst_aero_offer_pinned_memory(query, backend_of(GST_ORB_EXTRACT(trans))) || answered;
}

#ifdef AEROMOSAIC_HAVE_GSTCUDA
// The CUDA context offered to neighbours that ask (cudaupload, a hardware
// decoder): for the CUDA extractor, the engine's own context wrapped, so
// that upstream allocates its frames where the kernels read them and no
// copy between contexts is needed. One set on the element first (by the
// application, or a neighbour's have-context through the bin) is kept.
// Returns a reference, or null when there is none to offer.
static GstCudaContext* shared_cuda_context(GstOrbExtract* self) {
  State& st = *self->state;
  const bool cuda = wants_cuda(self);
  std::string failure;
  bool created = false;
  GstCudaContext* ctx = nullptr;
  {
    std::lock_guard<std::mutex> lock(st.cuda_context_lock);
    if (!st.cuda_context && cuda) {
      try {
        const aeromosaic::CudaContext c = aeromosaic::cuda_context();
        if (c.context && gst_cuda_load_library())
          st.cuda_context = gst_cuda_context_new_wrapped(static_cast<CUcontext>(c.context), c.device);
        created = st.cuda_context != nullptr;
      } catch (const std::exception& e) {
        failure = e.what();
      }
    }
    if (st.cuda_context) ctx = GST_CUDA_CONTEXT(gst_object_ref(st.cuda_context));
  }
  if (!failure.empty()) GST_WARNING_OBJECT(self, "no CUDA context to share: %s", failure.c_str());
  if (created) GST_INFO_OBJECT(self, "sharing the CUDA extractor's context %" GST_PTR_FORMAT, ctx);
  return ctx;
}
#endif

static void gst_orb_extract_set_context(GstElement* element, GstContext* context) {
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  GstOrbExtract* self = GST_ORB_EXTRACT(element);
  {
    std::lock_guard<std::mutex> lock(self->state->cuda_context_lock);
    gst_cuda_handle_set_context(element, context, -1, &self->state->cuda_context);
  }
#endif
  GST_ELEMENT_CLASS(gst_orb_extract_parent_class)->set_context(element, context);
}

// Downstream may have changed (a relink, a restarted mosaicstitch with
// another backend): whether it draws from the device copy is asked again.
static gboolean gst_orb_extract_src_event(GstBaseTransform* trans, GstEvent* event) {
  if (GST_EVENT_TYPE(event) == GST_EVENT_RECONFIGURE) GST_ORB_EXTRACT(trans)->state->ask_share = true;
  return GST_BASE_TRANSFORM_CLASS(gst_orb_extract_parent_class)->src_event(trans, event);
}

static gboolean gst_orb_extract_query(GstBaseTransform* trans, GstPadDirection direction, GstQuery* query) {
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  if (GST_QUERY_TYPE(query) == GST_QUERY_CONTEXT) {
    GstCudaContext* ctx = shared_cuda_context(GST_ORB_EXTRACT(trans));
    const gboolean answered = ctx && gst_cuda_handle_context_query(GST_ELEMENT(trans), query, ctx);
    if (ctx) gst_object_unref(ctx);
    if (answered) return TRUE;
  }
#endif
  return GST_BASE_TRANSFORM_CLASS(gst_orb_extract_parent_class)->query(trans, direction, query);
}

// The luma plane of a frame in CUDA memory, read on the device by the CUDA
// extractor. Returns false (nothing done) when the buffer is not such a
// frame or the extractor is not the CUDA one: the caller maps it to the host
// (GstCuda downloads it).
static bool extract_on_device(GstOrbExtract* self, GstBuffer* buf) {
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  State& st = *self->state;
  GstMemory* mem = gst_buffer_n_memory(buf) ? gst_buffer_peek_memory(buf, 0) : nullptr;
  if (!st.cuda_input || st.extractor->backend() != aeromosaic::Backend::Cuda || !mem || !gst_is_cuda_memory(mem))
    return false;
  GstVideoFrame frame;
  if (!gst_video_frame_map(&frame, &GST_VIDEO_FILTER(self)->in_info, buf,
                           static_cast<GstMapFlags>(GST_MAP_READ | GST_MAP_CUDA)))
    throw std::runtime_error("cannot map the CUDA frame");
  const aeromosaic::GrayView luma{static_cast<const std::uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(&frame, 0)),
                                  GST_VIDEO_FRAME_WIDTH(&frame), GST_VIDEO_FRAME_HEIGHT(&frame),
                                  static_cast<std::size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(&frame, 0))};
#if GST_CHECK_VERSION(1, 24, 0)
  // From GStreamer 1.24 the memory names the stream it was written on
  // (1.22's writes on its context's default stream, which the extractor
  // waits for itself): wait for that one.
  gst_cuda_memory_sync(GST_CUDA_MEMORY_CAST(mem));
#endif
  try {
    st.extractor->extract_device(luma, gst_cuda_context_get_handle(GST_CUDA_MEMORY_CAST(mem)->context), st.features);
  } catch (...) {
    gst_video_frame_unmap(&frame);
    throw;
  }
  gst_video_frame_unmap(&frame);
  return true;
#else
  (void)self;
  (void)buf;
  return false;
#endif
}

// A frame in system memory (or CUDA memory for a CPU extractor, downloaded
// by the map), as gray through the converter; for a CUDA extractor whose
// downstream draws from the device copy, uploaded whole once, the features
// from that copy's luma and the copy attached for downstream.
static void extract_on_host(GstOrbExtract* self, GstBuffer* buf) {
  GstVideoFrame frame;
  if (!gst_video_frame_map(&frame, &GST_VIDEO_FILTER(self)->in_info, buf, GST_MAP_READ))
    throw std::runtime_error("cannot read the video frame");
  aeromosaic::FrameView view;
  if (self->state->share_frame && self->state->extractor->backend() == aeromosaic::Backend::Cuda &&
      aeromosaic::gst::frame_view(&frame, view) && view.layout != aeromosaic::FrameLayout::Bgr) {
    std::shared_ptr<const aeromosaic::FrameView> device;
    try {
      device = aeromosaic::cuda_upload_frame(view);
      self->state->extractor->extract_device({device->plane[0], device->width, device->height, device->pitch[0]},
                                             nullptr, self->state->features);
    } catch (...) {
      gst_video_frame_unmap(&frame);
      throw;
    }
    gst_video_frame_unmap(&frame);
    gst_buffer_add_aero_device_frame_meta(buf, std::move(device));
    return;
  }
  try {
    const cv::Mat gray = self->state->converter.view(&frame, GST_VIDEO_FORMAT_GRAY8);
    self->state->extractor->extract({gray.data, gray.cols, gray.rows, gray.step[0]}, self->state->features);
  } catch (...) {
    gst_video_frame_unmap(&frame);
    throw;
  }
  gst_video_frame_unmap(&frame);
}

// A CUDA extractor shares its upload of a grey, NV12 or I420 frame in
// system memory when downstream says it draws from one: an allocation query
// of our own (an in-place filter need not be asked one by upstream), sent
// once downstream has the caps, so at the first frame after them.
static void ask_whether_downstream_draws_from_the_device_copy(GstOrbExtract* self) {
  State& st = *self->state;
  st.ask_share = false;
  st.share_frame = false;
  const GstVideoInfo& info = GST_VIDEO_FILTER(self)->in_info;
  const GstVideoFormat format = GST_VIDEO_INFO_FORMAT(&info);
  if (st.cuda_input || st.extractor->backend() != aeromosaic::Backend::Cuda ||
      !(format == GST_VIDEO_FORMAT_GRAY8 || format == GST_VIDEO_FORMAT_NV12 || format == GST_VIDEO_FORMAT_I420))
    return;
  GstCaps* caps = gst_pad_get_current_caps(GST_BASE_TRANSFORM_SRC_PAD(self));
  if (!caps) return;
  GstQuery* q = gst_query_new_allocation(caps, FALSE);
  if (gst_pad_peer_query(GST_BASE_TRANSFORM_SRC_PAD(self), q))
    st.share_frame = gst_query_find_allocation_meta(q, GST_AERO_DEVICE_FRAME_META_API_TYPE, nullptr);
  gst_query_unref(q);
  gst_caps_unref(caps);
  GST_INFO_OBJECT(self, "downstream %s from the device copy of a frame", st.share_frame ? "draws" : "does not draw");
}

static GstFlowReturn gst_orb_extract_transform_ip(GstBaseTransform* trans, GstBuffer* buf) {
  GstOrbExtract* self = GST_ORB_EXTRACT(trans);
  if (!gst_orb_extract_update(self)) return GST_FLOW_ERROR;
  if (self->state->ask_share) ask_whether_downstream_draws_from_the_device_copy(self);
  try {
    if (!extract_on_device(self, buf)) extract_on_host(self, buf);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("ORB extraction failed: %s", e.what()), (nullptr));
    return GST_FLOW_ERROR;
  }
  const aeromosaic::Features& f = self->state->features;
  aero_attach_features(buf, self->state->frame_id, f);
  GST_LOG_OBJECT(self, "frame %" G_GUINT64_FORMAT ": %zu features%s", self->state->frame_id, f.size(),
                 f.device.words ? " (descriptors also on the device)" : "");
  ++self->state->frame_id;
  return GST_FLOW_OK;
}

static void gst_orb_extract_finalize(GObject* object) {
  GstOrbExtract* self = GST_ORB_EXTRACT(object);
  delete self->state;
  self->state = nullptr;
  G_OBJECT_CLASS(gst_orb_extract_parent_class)->finalize(object);
}

static void gst_orb_extract_class_init(GstOrbExtractClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  GstBaseTransformClass* trans_class = GST_BASE_TRANSFORM_CLASS(klass);
  gobject_class->set_property = gst_orb_extract_set_property;
  gobject_class->get_property = gst_orb_extract_get_property;
  gobject_class->finalize = gst_orb_extract_finalize;
  const auto flags = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_PLAYING);

  g_object_class_install_property(gobject_class, PROP_MAX_FEATURES,
      g_param_spec_int("max-features", "Maximum features",
                       "Keypoints kept per frame, strongest first", 16, 100000,
                       kDefaults.max_features, flags));
  g_object_class_install_property(gobject_class, PROP_SCALE_FACTOR,
      g_param_spec_double("scale-factor", "Scale factor",
                          "Pyramid decimation ratio between levels",
                          1.0001, 2.0, kDefaults.scale_factor, flags));
  g_object_class_install_property(gobject_class, PROP_N_LEVELS,
      g_param_spec_int("n-levels", "Pyramid levels", "Pyramid levels", 1, 16, kDefaults.n_levels, flags));
  g_object_class_install_property(gobject_class, PROP_FAST_THRESHOLD,
      g_param_spec_int("fast-threshold", "FAST threshold",
                       "Intensity difference (0-255) a FAST corner needs against its circle", 1, 255,
                       kDefaults.fast_threshold, flags));
  g_object_class_install_property(gobject_class, PROP_EDGE_THRESHOLD,
      g_param_spec_int("edge-threshold", "Edge threshold",
                       "Border in pixels without features, also the descriptor patch size",
                       1, 255, kDefaults.edge_threshold, flags));
  g_object_class_install_property(gobject_class, PROP_GRID,
      g_param_spec_boolean("grid", "Grid distribution",
                           "Spread keypoints over a grid of cells, searching short cells again at min-fast-threshold", kDefaults.grid, flags));
  g_object_class_install_property(gobject_class, PROP_GRID_COLS,
      g_param_spec_int("grid-cols", "Grid columns", "Grid cells across the frame", 1, 64, kDefaults.grid_cols, flags));
  g_object_class_install_property(gobject_class, PROP_GRID_ROWS,
      g_param_spec_int("grid-rows", "Grid rows", "Grid cells down the frame", 1, 64, kDefaults.grid_rows, flags));
  g_object_class_install_property(gobject_class, PROP_MIN_FAST_THRESHOLD,
      g_param_spec_int("min-fast-threshold", "Minimum FAST threshold",
                       "FAST threshold (0-255) of the retry in grid cells left short", 1, 255,
                       kDefaults.min_fast_threshold, flags));
  g_object_class_install_property(gobject_class, PROP_N_THREADS,
      g_param_spec_uint("n-threads", "Threads",
                        "CPU threads of backend=cpu, each pyramid level cut into as many bands (0: the thread budget)", 0, aeromosaic::kMaxThreads,
                        static_cast<guint>(kDefaults.threads), flags));
  g_object_class_install_property(gobject_class, PROP_BACKEND,
      g_param_spec_enum("backend", "Backend",
                        "Where extraction runs (auto: CUDA where a device is present, else the CPU)",
                        GST_TYPE_AERO_BACKEND, DEFAULT_PROP_BACKEND, flags));

  GstCaps* caps = gst_caps_from_string(GST_VIDEO_CAPS_MAKE(VIDEO_FORMATS));
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  gst_caps_append(caps, gst_caps_from_string(
                            GST_VIDEO_CAPS_MAKE_WITH_FEATURES(GST_CAPS_FEATURE_MEMORY_CUDA_MEMORY, LUMA_FORMATS)));
#endif
  gst_element_class_add_pad_template(element_class, gst_pad_template_new("sink", GST_PAD_SINK, GST_PAD_ALWAYS, caps));
  gst_element_class_add_pad_template(element_class, gst_pad_template_new("src", GST_PAD_SRC, GST_PAD_ALWAYS, caps));
  gst_caps_unref(caps);
  gst_element_class_set_static_metadata(element_class, "ORB feature extractor", "Filter/Analyzer/Video",
      "Detects ORB keypoints and 256-bit descriptors per frame and attaches them as GstAeroFeaturesMeta",
      "gst-aeromosaic");

  trans_class->start = GST_DEBUG_FUNCPTR(gst_orb_extract_start);
  trans_class->stop = GST_DEBUG_FUNCPTR(gst_orb_extract_stop);
  trans_class->transform_ip = GST_DEBUG_FUNCPTR(gst_orb_extract_transform_ip);
  trans_class->propose_allocation = GST_DEBUG_FUNCPTR(gst_orb_extract_propose_allocation);
  trans_class->query = GST_DEBUG_FUNCPTR(gst_orb_extract_query);
  trans_class->src_event = GST_DEBUG_FUNCPTR(gst_orb_extract_src_event);
  element_class->set_context = GST_DEBUG_FUNCPTR(gst_orb_extract_set_context);
  GST_VIDEO_FILTER_CLASS(klass)->set_info = GST_DEBUG_FUNCPTR(gst_orb_extract_set_info);
  trans_class->passthrough_on_same_caps = FALSE;
  trans_class->transform_ip_on_passthrough = FALSE;
  gst_type_mark_as_plugin_api(GST_TYPE_AERO_BACKEND, static_cast<GstPluginAPIFlags>(0));
}

static void gst_orb_extract_init(GstOrbExtract* self) {
  self->state = new State();
  gst_base_transform_set_in_place(GST_BASE_TRANSFORM(self), TRUE);
  // GstVideoFilter turns QoS on: a synchronised sink that falls behind (a
  // display) would make it drop frames, and with them their place in the
  // trajectory and the mosaic. Every frame counts here; `qos=true` asks
  // for the drops (a live pipeline that must keep real time).
  gst_base_transform_set_qos_enabled(GST_BASE_TRANSFORM(self), FALSE);
}
