/**
 * SECTION:element-mosaicstitch
 * @title: mosaicstitch
 *
 * Composites frames into the mosaic by the transform that hashmatch attached,
 * keyframes only by default (`stitch-mode=all` for every registered frame).
 * A frame that hashmatch makes a keyframe only later (the last registered
 * frame, when the reference fails) is held, by reference, until a later
 * frame names it as its reference, and then stitched too.
 * The mosaic lives in fixed-size tiles allocated where frames land, so memory
 * follows the area covered. Each segment (tracking lost and restarted) has a
 * region of its own and is written right of the segments before it, never
 * on top; a segment that tracking rejoins later grows in its own region.
 *
 * The source pad is a live preview: the whole mosaic fitted into the
 * negotiated size (1280x720 unless downstream asks otherwise), one buffer per
 * stitched frame, with the frame's timestamps; its caps say framerate=0/1,
 * since most frames (all but keyframes, by default) make no preview.
 *
 * At EOS the full-resolution mosaic is written to `location` (PNG with alpha;
 * TIFF or JPEG by extension) with `location`.json beside it, both atomically
 * (temporary file, then rename), and EOS goes on downstream whatever the
 * write's outcome. `gst-launch-1.0 -e` turns Ctrl-C into EOS, so an
 * interrupted flight still writes its mosaic; a pipeline stopped without
 * EOS (an upstream error, a state change to NULL) writes it in the change
 * from PAUSED to READY, after the last frame, and posts what became of it
 * there, before the state change completes (an application that wants those
 * messages sets READY and reads the bus before NULL: a pipeline flushes its
 * bus going to NULL). Progress messages (code "write", printed by
 * gst-launch-1.0) say when writing starts and ends. A location that cannot
 * be written is an error at start, not at the end of the flight; one that
 * fails all the same when the mosaic is written (a full disk, its folder
 * gone) is an error naming where the mosaic went instead: its name with the
 * process id in $TMPDIR, else /tmp.
 *
 * Stopping frees the mosaic (its tiles, on the host, the device and the
 * spill file): the next start is a new mosaic, written to `location` anew.
 * With `resume-flight` the application asks to continue instead: the mosaic
 * is kept across the stop, even in NULL, and the next write holds both
 * parts, unless `location`, `tile-size`, `blend`, `memory-limit`,
 * `spill-location`, `backend`, `device-memory-limit`,
 * `exposure-compensation` or `vignetting` changed in between.
 *
 * `blend=nadir` takes each mosaic pixel from the frame that sees it most
 * directly (nearest its centre), decided per pixel as frames arrive, with a
 * transition a few pixels wide where frames meet; `exposure-compensation`
 * estimates each frame's gain per channel from its overlap with the mosaic
 * before drawing it (the gains go into the sidecar), and `vignetting`
 * takes the camera's radial fall-off out of every frame.
 *
 * Past `memory-limit` the least recently used tiles spill to a file in
 * `spill-location` (an unlinked temporary, gone with the process) and are read
 * back when a frame lands on them again: memory stays under the limit and
 * nothing is left out. An output image larger than the limit is written
 * scaled to fit it, with the full resolution in `location`.tiles/ as PNG
 * pieces listed in the sidecar.
 *
 * With `backend=cuda` (what `auto` is where a device is present) the tiles
 * frames land on live in device memory: each stitched frame is uploaded once
 * (from page-locked memory, offered upstream) and warped and blended into all its tiles
 * in one launch, and the preview is rendered there. Past
 * `device-memory-limit` the least recently used tiles move to host memory
 * (and on, past `memory-limit`, to disk) and come back when a frame lands on
 * them; the export at EOS reads them wherever they are, at full resolution.
 * GRAY8, NV12 and I420 frames go to the device as they are and are converted
 * there, by the caps' colorimetry. In builds with GstCuda those formats are
 * also taken in CUDA memory (video/x-raw(memory:CUDAMemory), from cudaupload
 * or a hardware decoder): backend=cuda reads them on the device, backend=cpu
 * has them downloaded.
 *
 * Reads: #GstAeroTransformMeta (required: a buffer without it is an error).
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 -e multifilesrc location=flight/frame_%05d.jpg caps=image/jpeg,framerate=30/1 ! jpegdec ! videoconvert ! orbextract ! hashmatch ! mosaicstitch location=mosaic.png ! videoconvert ! autovideosink
 * ]|
 */
#include "gstmosaicstitch.h"

#include <exception>
#include <memory>
#include <stdexcept>
#include <string>

#include <gst/video/video.h>
#include <opencv2/imgproc.hpp>

#ifdef AEROMOSAIC_HAVE_GSTCUDA
#include <gst/cuda/gstcudacontext.h>
#include <gst/cuda/gstcudamemory.h>
#endif

#include "core/files.h"
#include "common/aeroenums.h"
#include "common/deviceframemeta.h"
#include "common/frameconvert.h"
#include "common/pinnedallocator.h"
#include "meta/aeromosaicmeta.h"
#include "mosaic/mosaic.h"

GST_DEBUG_CATEGORY_STATIC(gst_mosaic_stitch_debug);
#define GST_CAT_DEFAULT gst_mosaic_stitch_debug

namespace {

const aeromosaic::CanvasOptions kDefaults{};
constexpr GstAeroStitchMode DEFAULT_PROP_STITCH_MODE = GST_AERO_STITCH_KEYFRAMES;
constexpr GstAeroBlend DEFAULT_PROP_BLEND = GST_AERO_BLEND_FEATHER;
const guint64 DEFAULT_PROP_MEMORY_LIMIT = kDefaults.memory_limit >> 20;  // MiB
const guint64 DEFAULT_PROP_DEVICE_MEMORY_LIMIT = kDefaults.device_memory_limit >> 20;  // MiB
constexpr GstAeroBackend DEFAULT_PROP_BACKEND = GST_AERO_BACKEND_AUTO;
constexpr gboolean DEFAULT_PROP_POST_MESSAGES = FALSE;
constexpr gboolean DEFAULT_PROP_RESUME_FLIGHT = FALSE;
constexpr int DEFAULT_PREVIEW_WIDTH = 1280;
constexpr int DEFAULT_PREVIEW_HEIGHT = 720;

enum {
  PROP_0,
  PROP_LOCATION,
  PROP_STITCH_MODE,
  PROP_BLEND,
  PROP_MEMORY_LIMIT,
  PROP_TILE_SIZE,
  PROP_POST_MESSAGES,
  PROP_SPILL_LOCATION,
  PROP_BACKEND,
  PROP_DEVICE_MEMORY_LIMIT,
  PROP_RESUME_FLIGHT,
  PROP_EXPOSURE_COMPENSATION,
  PROP_VIGNETTING,
};

struct State {
  // Properties, under the object lock.
  std::string location;
  GstAeroStitchMode mode = DEFAULT_PROP_STITCH_MODE;
  GstAeroBlend blend = DEFAULT_PROP_BLEND;
  guint64 memory_limit_mib = DEFAULT_PROP_MEMORY_LIMIT;
  guint64 device_memory_limit_mib = DEFAULT_PROP_DEVICE_MEMORY_LIMIT;
  GstAeroBackend backend = DEFAULT_PROP_BACKEND;
  int tile_size = kDefaults.tile_size;
  bool post_messages = DEFAULT_PROP_POST_MESSAGES;
  bool resume_flight = DEFAULT_PROP_RESUME_FLIGHT;
  bool exposure_compensation = kDefaults.compensate_exposure;
  double vignetting = kDefaults.vignetting;
  std::string spill_location;
  // Streaming state; with resume-flight the mosaic outlives a stop (see
  // start()).
  std::unique_ptr<aeromosaic::Mosaic> mosaic;
  std::string out_location;
  aeromosaic::gst::FrameConverter converter;
  GstVideoInfo in_info{}, out_info{};
  bool cuda_input = false;            // the sink caps say memory:CUDAMemory
  aeromosaic::CanvasOptions options;  // the mosaic's
  bool warned_limit = false;
  bool warned_device_limit = false;
  bool dirty = false;  // stitched since the last write
  // stitch-mode=keyframes: the last registered frame that was not a
  // keyframe (a reference), in case a later frame names it as its reference.
  GstBuffer* held = nullptr;
  // hashmatch's last frame number, and what its segment ids are shifted by:
  // a mosaic kept by resume-flight whose frames start again from 0 (hashmatch
  // started a new flight) puts the new flight's segments beside the old.
  gint64 last_frame = -1;
  int segment_base = 0;
};

}  // namespace

struct _GstMosaicStitch {
  GstBaseTransform parent;
  State* state;
};

// Drops the frame held for a later promotion (stitch-mode=keyframes).
static void drop_held(State& st) {
  if (st.held) gst_buffer_unref(st.held);
  st.held = nullptr;
}

// Frees the mosaic: its tiles in memory, on the device and in the spill file.
static void release_mosaic(State& st) {
  drop_held(st);
  st.mosaic.reset();
  st.dirty = false;
  st.last_frame = -1;
  st.segment_base = 0;
}

#define SINK_FORMATS "{ BGR, RGB, BGRx, RGBx, BGRA, RGBA, xRGB, xBGR, ARGB, ABGR, GRAY8, I420, YV12, NV12, NV21, Y42B, Y444, YUY2, UYVY }"
#define SRC_FORMATS "{ BGRx, RGBx, BGRA, RGBA, BGR, RGB }"
// Frames in CUDA memory (cudaupload, a hardware decoder) in the layouts the
// device canvas reads, in builds with GstCuda.
#define CUDA_SINK_FORMATS "{ GRAY8, NV12, I420 }"

// The sink pad's caps (a new reference).
static GstCaps* sink_caps() {
  GstCaps* caps = gst_caps_from_string(GST_VIDEO_CAPS_MAKE(SINK_FORMATS));
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  caps = gst_caps_merge(caps, gst_caps_from_string(GST_VIDEO_CAPS_MAKE_WITH_FEATURES(
                                  GST_CAPS_FEATURE_MEMORY_CUDA_MEMORY, CUDA_SINK_FORMATS)));
#endif
  return caps;
}

G_DEFINE_TYPE_WITH_CODE(GstMosaicStitch, gst_mosaic_stitch, GST_TYPE_BASE_TRANSFORM,
                        GST_DEBUG_CATEGORY_INIT(gst_mosaic_stitch_debug, "mosaicstitch", 0, "mosaic compositing"));
GST_ELEMENT_REGISTER_DEFINE(mosaicstitch, "mosaicstitch", GST_RANK_NONE, GST_TYPE_MOSAIC_STITCH);

static void gst_mosaic_stitch_set_property(GObject* object, guint prop_id, const GValue* value, GParamSpec* pspec) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(object);
  State& st = *self->state;
  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_LOCATION: {
      const char* s = g_value_get_string(value);
      st.location = s ? s : "";
      break;
    }
    case PROP_STITCH_MODE: st.mode = static_cast<GstAeroStitchMode>(g_value_get_enum(value)); break;
    case PROP_BLEND: st.blend = static_cast<GstAeroBlend>(g_value_get_enum(value)); break;
    case PROP_MEMORY_LIMIT: st.memory_limit_mib = g_value_get_uint64(value); break;
    case PROP_TILE_SIZE: st.tile_size = g_value_get_int(value); break;
    case PROP_POST_MESSAGES: st.post_messages = g_value_get_boolean(value); break;
    case PROP_RESUME_FLIGHT: st.resume_flight = g_value_get_boolean(value); break;
    case PROP_BACKEND: st.backend = static_cast<GstAeroBackend>(g_value_get_enum(value)); break;
    case PROP_DEVICE_MEMORY_LIMIT: st.device_memory_limit_mib = g_value_get_uint64(value); break;
    case PROP_EXPOSURE_COMPENSATION: st.exposure_compensation = g_value_get_boolean(value); break;
    case PROP_VIGNETTING: st.vignetting = g_value_get_double(value); break;
    case PROP_SPILL_LOCATION: {
      const char* s = g_value_get_string(value);
      st.spill_location = s ? s : "";
      break;
    }
    default: G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec); break;
  }
  GST_OBJECT_UNLOCK(self);
}

static void gst_mosaic_stitch_get_property(GObject* object, guint prop_id, GValue* value, GParamSpec* pspec) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(object);
  const State& st = *self->state;
  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_LOCATION: g_value_set_string(value, st.location.empty() ? nullptr : st.location.c_str()); break;
    case PROP_STITCH_MODE: g_value_set_enum(value, st.mode); break;
    case PROP_BLEND: g_value_set_enum(value, st.blend); break;
    case PROP_MEMORY_LIMIT: g_value_set_uint64(value, st.memory_limit_mib); break;
    case PROP_TILE_SIZE: g_value_set_int(value, st.tile_size); break;
    case PROP_POST_MESSAGES: g_value_set_boolean(value, st.post_messages); break;
    case PROP_RESUME_FLIGHT: g_value_set_boolean(value, st.resume_flight); break;
    case PROP_BACKEND: g_value_set_enum(value, st.backend); break;
    case PROP_DEVICE_MEMORY_LIMIT: g_value_set_uint64(value, st.device_memory_limit_mib); break;
    case PROP_EXPOSURE_COMPENSATION: g_value_set_boolean(value, st.exposure_compensation); break;
    case PROP_VIGNETTING: g_value_set_double(value, st.vignetting); break;
    case PROP_SPILL_LOCATION:
      g_value_set_string(value, st.spill_location.empty() ? nullptr : st.spill_location.c_str());
      break;
    default: G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec); break;
  }
  GST_OBJECT_UNLOCK(self);
}

static gboolean gst_mosaic_stitch_start(GstBaseTransform* trans) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(trans);
  State& st = *self->state;
  aeromosaic::CanvasOptions o;
  GST_OBJECT_LOCK(self);
  o.tile_size = st.tile_size;
  o.memory_limit = static_cast<std::size_t>(st.memory_limit_mib) << 20;
  o.blend = st.blend == GST_AERO_BLEND_OVERWRITE ? aeromosaic::BlendMode::Overwrite
            : st.blend == GST_AERO_BLEND_NADIR   ? aeromosaic::BlendMode::Nadir
                                                 : aeromosaic::BlendMode::Feather;
  o.compensate_exposure = st.exposure_compensation;
  o.vignetting = static_cast<float>(st.vignetting);
  o.spill_dir = st.spill_location;
  o.backend = gst_aero_backend_to_engine(st.backend);
  o.device_memory_limit = static_cast<std::size_t>(st.device_memory_limit_mib) << 20;
  const std::string location = st.location;
  const bool resume_flight = st.resume_flight;
  GST_OBJECT_UNLOCK(self);
  if (o.spill_dir.empty() && !location.empty()) {
    // Spill beside the output: the disk the user chose for the mosaic.
    const std::string dir = aeromosaic::split_path(location).dir;
    o.spill_dir = dir.empty() ? "." : (dir == "/" ? dir : dir.substr(0, dir.size() - 1));
  }
  // A mosaic kept by resume-flight goes on (the write at stop had it all;
  // the next write must too), unless what defines it changed.
  if (st.mosaic && (!resume_flight || location != st.out_location || o.tile_size != st.options.tile_size ||
                    o.blend != st.options.blend || o.memory_limit != st.options.memory_limit ||
                    o.spill_dir != st.options.spill_dir || o.backend != st.options.backend ||
                    o.device_memory_limit != st.options.device_memory_limit ||
                    o.compensate_exposure != st.options.compensate_exposure ||
                    o.vignetting != st.options.vignetting)) {
    GST_INFO_OBJECT(self, "%s: a new mosaic", resume_flight ? "settings changed since the last run" : "resume-flight is off");
    release_mosaic(st);
  }
  st.out_location = location;
  st.options = o;
  st.warned_limit = false;
  st.warned_device_limit = false;
  if (!st.out_location.empty()) {
    try {
      aeromosaic::check_writable(st.out_location);
    } catch (const std::exception& e) {
      GST_ELEMENT_ERROR(self, RESOURCE, OPEN_WRITE, ("Cannot write the mosaic to \"%s\"", st.out_location.c_str()),
                        ("%s", e.what()));
      return FALSE;
    }
  }
  if (st.mosaic) {
    GST_INFO_OBJECT(self, "continuing the mosaic of the last run: %" G_GINT64_FORMAT " frames",
                    static_cast<gint64>(st.mosaic->frames()));
    return TRUE;
  }
  st.dirty = false;
  try {
    st.mosaic = std::make_unique<aeromosaic::Mosaic>(o);
  } catch (const std::invalid_argument& e) {
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS, ("Invalid mosaicstitch settings: %s", e.what()), (nullptr));
    return FALSE;
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, LIBRARY, INIT, ("Cannot set up the mosaic: %s", e.what()), (nullptr));
    return FALSE;
  }
  GST_INFO_OBJECT(self, "mosaic tiles on %s", aeromosaic::to_string(st.mosaic->canvas().backend()));
  // Frames converted for a device canvas land in page-locked memory, so
  // their upload is a direct DMA.
  GstAllocator* pinned =
      st.mosaic->canvas().backend() == aeromosaic::Backend::Cuda ? gst_aero_pinned_allocator_get() : nullptr;
  st.converter.set_allocator(pinned);
  if (pinned) gst_object_unref(pinned);
  return TRUE;
}

// For a device canvas, upstream is offered page-locked memory as orbextract
// does, so a BGR frame reaches the canvas's upload without a copy.
// CUDA memory: upstream allocates from a CUDA pool of its own.
static gboolean gst_mosaic_stitch_propose_allocation(GstBaseTransform* trans, GstQuery* decide, GstQuery* query) {
  GstCaps* caps = nullptr;
  gst_query_parse_allocation(query, &caps, nullptr);
  // Frames are mapped as GstVideoFrames: a video meta's strides and offsets
  // (padded rows, a decoder's or camera's pitch) are read as they are. A
  // device canvas draws from orbextract's device copy of a frame where
  // there is one, so it asks for it.
  gst_query_add_allocation_meta(query, GST_VIDEO_META_API_TYPE, nullptr);
  {
    const State& st = *GST_MOSAIC_STITCH(trans)->state;
    if (st.mosaic && st.mosaic->canvas().takes_device_memory())
      gst_query_add_allocation_meta(query, GST_AERO_DEVICE_FRAME_META_API_TYPE, nullptr);
  }
  if (gst_aero_caps_have_cuda_memory(caps)) return TRUE;
  const gboolean answered =
      GST_BASE_TRANSFORM_CLASS(gst_mosaic_stitch_parent_class)->propose_allocation(trans, decide, query);
  GstMosaicStitch* self = GST_MOSAIC_STITCH(trans);
  GST_OBJECT_LOCK(self);
  const GstAeroBackend backend = self->state->backend;
  GST_OBJECT_UNLOCK(self);
  const gboolean pinned = gst_aero_offer_pinned_memory(query, backend);
  // stitch-mode=keyframes holds one frame for a later promotion: a pool
  // upstream keeps one buffer more for it (a camera's fixed pool does not
  // run dry).
  GstVideoInfo info;
  if (caps && gst_video_info_from_caps(&info, caps) && gst_query_get_n_allocation_pools(query) == 0) {
    gst_query_add_allocation_pool(query, nullptr, static_cast<guint>(GST_VIDEO_INFO_SIZE(&info)), 1, 0);
    return TRUE;
  }
  return pinned || answered;
}

// A progress message ("write"), which gst-launch-1.0 prints as it comes.
static void post_write_progress(GstMosaicStitch* self, GstProgressType type, const std::string& text) {
  gst_element_post_message(GST_ELEMENT(self), gst_message_new_progress(GST_OBJECT(self), type, "write", text.c_str()));
}

// Writes the mosaic at EOS, and at stop when frames came since then. A
// progress message comes before and after: a large mosaic takes seconds to
// write, and a user who sees nothing happen may kill the process that holds it.
static void gst_mosaic_stitch_write(GstMosaicStitch* self, bool eos) {
  State& st = *self->state;
  if (!st.mosaic || st.out_location.empty() || (!st.dirty && !(eos && st.mosaic->frames() == 0))) return;
  st.dirty = false;
  const bool writes = st.mosaic->frames() > 0;
  const gint64 started = g_get_monotonic_time();
  if (writes) {
    const double at = st.mosaic->export_scale();
    const gint64 frames = st.mosaic->frames();
    gchar* text = g_strdup_printf("Writing the %" G_GINT64_FORMAT " x %" G_GINT64_FORMAT " mosaic of %" G_GINT64_FORMAT
                                  " frame%s to \"%s\"%s",
                                  static_cast<gint64>(st.mosaic->width()), static_cast<gint64>(st.mosaic->height()),
                                  frames, frames == 1 ? "" : "s", st.out_location.c_str(),
                                  at < 1.0 ? " scaled to fit memory-limit, the full resolution in pieces beside it" : "");
    post_write_progress(self, GST_PROGRESS_TYPE_START, text);
    g_free(text);
  }
  try {
    const double scale = st.mosaic->export_to(st.out_location);
    if (scale == 0.0) {
      GST_ELEMENT_WARNING(self, STREAM, FAILED, ("No frame was stitched: no mosaic written to \"%s\"", st.out_location.c_str()),
                          ("no registered frames reached mosaicstitch"));
      return;
    }
    if (scale < 1.0)
      GST_ELEMENT_WARNING(self, RESOURCE, NO_SPACE_LEFT,
                          ("The full mosaic would exceed memory-limit: \"%s\" was written at %.0f %% scale, "
                           "the full resolution in pieces in \"%s.tiles\"",
                           st.out_location.c_str(), 100.0 * scale, st.out_location.c_str()),
                          ("raise memory-limit for a single full-resolution image"));
  } catch (const std::exception& e) {
    post_write_progress(self, GST_PROGRESS_TYPE_ERROR, "Could not write \"" + st.out_location + "\"");
    // A full disk or a folder gone at the end of a flight: the mosaic is
    // not lost with the process but written where temporary files go, and
    // the error says where.
    const std::string rescue = aeromosaic::rescue_path(st.out_location);
    try {
      st.mosaic->export_to(rescue);
      GST_ELEMENT_ERROR(self, RESOURCE, WRITE,
                        ("Cannot write the mosaic to \"%s\"; it was written to \"%s\" instead",
                         st.out_location.c_str(), rescue.c_str()),
                        ("%s", e.what()));
    } catch (const std::exception& again) {
      GST_ELEMENT_ERROR(self, RESOURCE, WRITE,
                        ("Cannot write the mosaic to \"%s\", nor to \"%s\"", st.out_location.c_str(), rescue.c_str()),
                        ("%s; %s", e.what(), again.what()));
    }
    return;
  }
  if (writes) {
    gchar* text = g_strdup_printf("Wrote \"%s\" in %.1f s", st.out_location.c_str(),
                                  static_cast<double>(g_get_monotonic_time() - started) / G_USEC_PER_SEC);
    post_write_progress(self, GST_PROGRESS_TYPE_COMPLETE, text);
    g_free(text);
  }
  GST_INFO_OBJECT(self, "wrote %s: %" G_GINT64_FORMAT "x%" G_GINT64_FORMAT ", %" G_GINT64_FORMAT " frames",
                  st.out_location.c_str(), static_cast<gint64>(st.mosaic->width()),
                  static_cast<gint64>(st.mosaic->height()), static_cast<gint64>(st.mosaic->frames()));
}

static gboolean gst_mosaic_stitch_stop(GstBaseTransform* trans) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(trans);
  self->state->converter.reset();
  drop_held(*self->state);
  return TRUE;
}

// Stopped without EOS (an upstream error, Ctrl-C without -e, an application
// setting NULL): what was stitched is still written, once the streaming
// thread has stopped (the pads are deactivated in the parent's PAUSED to
// READY), and what the write posts is on the bus before the state change
// completes. Then the mosaic is freed, unless resume-flight keeps it.
static GstStateChangeReturn gst_mosaic_stitch_change_state(GstElement* element, GstStateChange transition) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(element);
  const GstStateChangeReturn ret =
      GST_ELEMENT_CLASS(gst_mosaic_stitch_parent_class)->change_state(element, transition);
  if (ret != GST_STATE_CHANGE_FAILURE &&
      (transition == GST_STATE_CHANGE_PAUSED_TO_READY || transition == GST_STATE_CHANGE_READY_TO_NULL)) {
    State& st = *self->state;
    if (transition == GST_STATE_CHANGE_PAUSED_TO_READY) gst_mosaic_stitch_write(self, false);
    GST_OBJECT_LOCK(self);
    const bool keep = st.resume_flight;
    GST_OBJECT_UNLOCK(self);
    if (!keep) release_mosaic(st);
  }
  return ret;
}

static gboolean gst_mosaic_stitch_sink_event(GstBaseTransform* trans, GstEvent* event) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(trans);
  if (GST_EVENT_TYPE(event) == GST_EVENT_FLUSH_STOP) drop_held(*self->state);  // a seek: no promotion spans it
  // EOS goes on whatever the write did: its errors are on the bus, and a
  // pipeline waiting for EOS must not wait for ever.
  if (GST_EVENT_TYPE(event) == GST_EVENT_EOS) gst_mosaic_stitch_write(self, true);
  return GST_BASE_TRANSFORM_CLASS(gst_mosaic_stitch_parent_class)->sink_event(trans, event);
}

static GstCaps* gst_mosaic_stitch_transform_caps(GstBaseTransform* trans, GstPadDirection direction, GstCaps* caps,
                                                 GstCaps* filter) {
  (void)trans;
  GstCaps* templ = direction == GST_PAD_SINK ? gst_caps_from_string(GST_VIDEO_CAPS_MAKE(SRC_FORMATS)) : sink_caps();
  // The preview has its own size and rate (fixed in fixate_caps), the
  // frames theirs: nothing of one constrains the other.
  (void)caps;
  GstCaps* out = templ;
  if (filter) {
    GstCaps* f = gst_caps_intersect_full(filter, out, GST_CAPS_INTERSECT_FIRST);
    gst_caps_unref(out);
    out = f;
  }
  return out;
}

static GstCaps* gst_mosaic_stitch_fixate_caps(GstBaseTransform* trans, GstPadDirection direction, GstCaps* caps,
                                              GstCaps* othercaps) {
  (void)trans;
  (void)caps;
  othercaps = gst_caps_truncate(gst_caps_make_writable(othercaps));
  GstStructure* s = gst_caps_get_structure(othercaps, 0);
  if (direction == GST_PAD_SINK) {
    // A buffer only for the frames stitched (keyframes, by default): a
    // variable rate. (Not in transform_caps: base transform puts downstream's
    // caps first when they also suit upstream, and a 0/1 there would have a
    // live source make one still frame.)
    gst_structure_fixate_field_nearest_fraction(s, "framerate", 0, 1);
    gst_structure_fixate_field_nearest_int(s, "width", DEFAULT_PREVIEW_WIDTH);
    gst_structure_fixate_field_nearest_int(s, "height", DEFAULT_PREVIEW_HEIGHT);
    if (gst_structure_has_field(s, "pixel-aspect-ratio"))
      gst_structure_fixate_field_nearest_fraction(s, "pixel-aspect-ratio", 1, 1);
    else
      gst_structure_set(s, "pixel-aspect-ratio", GST_TYPE_FRACTION, 1, 1, nullptr);
  }
  return gst_caps_fixate(othercaps);
}

static gboolean gst_mosaic_stitch_set_caps(GstBaseTransform* trans, GstCaps* incaps, GstCaps* outcaps) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(trans);
  if (!gst_video_info_from_caps(&self->state->in_info, incaps) ||
      !gst_video_info_from_caps(&self->state->out_info, outcaps)) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, ("Unusable caps"), ("in %" GST_PTR_FORMAT ", out %" GST_PTR_FORMAT, incaps, outcaps));
    return FALSE;
  }
  State& st = *self->state;
  drop_held(st);  // held under the old caps
  st.cuda_input = gst_aero_caps_have_cuda_memory(incaps);
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  if (st.cuda_input) {
    gst_cuda_memory_init_once();
    if (!st.mosaic || !st.mosaic->canvas().takes_device_memory())
      GST_ELEMENT_WARNING(self, STREAM, FORMAT,
                          ("mosaicstitch on the CPU takes CUDA memory by downloading every stitched frame: set "
                           "backend=cuda to keep frames on the device"),
                          (nullptr));
  }
#endif
  GST_INFO_OBJECT(self, "preview %dx%d %s", GST_VIDEO_INFO_WIDTH(&self->state->out_info),
                  GST_VIDEO_INFO_HEIGHT(&self->state->out_info),
                  gst_video_format_to_string(GST_VIDEO_INFO_FORMAT(&self->state->out_info)));
  return TRUE;
}

// A preview buffer is the size its caps say, whatever the frame's buffer
// holds: frames come padded (a decoder's or a camera's pitch, in a video
// meta) and CUDA memory is pitched, so an input size need not be a multiple
// of the tight frame's, as base transform's unit sizes would demand.
static gboolean gst_mosaic_stitch_transform_size(GstBaseTransform* trans, GstPadDirection direction, GstCaps* caps,
                                                 gsize size, GstCaps* othercaps, gsize* othersize) {
  (void)trans;
  (void)direction;
  (void)caps;
  (void)size;
  GstVideoInfo info;
  if (!gst_video_info_from_caps(&info, othercaps)) return FALSE;
  *othersize = GST_VIDEO_INFO_SIZE(&info);
  return TRUE;
}

static void render_preview(const aeromosaic::Mosaic& mosaic, GstVideoFrame* out) {
  const GstVideoFormat f = GST_VIDEO_FRAME_FORMAT(out);
  const int channels = (f == GST_VIDEO_FORMAT_BGR || f == GST_VIDEO_FORMAT_RGB) ? 3 : 4;
  cv::Mat m(GST_VIDEO_FRAME_HEIGHT(out), GST_VIDEO_FRAME_WIDTH(out), channels == 3 ? CV_8UC3 : CV_8UC4,
            GST_VIDEO_FRAME_PLANE_DATA(out, 0), static_cast<std::size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(out, 0)));
  mosaic.render_preview(m);  // BGR order
  if (channels == 4) {
    // Opaque alpha where the format has it (x formats ignore it); the
    // background the engine leaves is all zero. In place, a pass each.
    if (f == GST_VIDEO_FORMAT_RGBx || f == GST_VIDEO_FORMAT_RGBA) cv::cvtColor(m, m, cv::COLOR_BGRA2RGBA);
    m |= cv::Scalar(0, 0, 0, 255);
  } else if (f == GST_VIDEO_FORMAT_RGB) {
    cv::cvtColor(m, m, cv::COLOR_BGR2RGB);
  }
}

// Warps one registered frame into the mosaic; false after posting an error.
static bool stitch_frame(GstMosaicStitch* self, GstBuffer* inbuf, const GstAeroTransformMeta* tm, bool post) {
  State& st = *self->state;
  Eigen::Matrix3d H;
  for (int i = 0; i < 9; ++i) H(i / 3, i % 3) = tm->H_world[i];
  // A frame in CUDA memory is read where it is by a device canvas; mapped
  // for reading otherwise (GstCuda downloads it).
  GstMapFlags map = GST_MAP_READ;
  const void* device_context = nullptr;
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  GstMemory* mem = gst_buffer_n_memory(inbuf) ? gst_buffer_peek_memory(inbuf, 0) : nullptr;
  if (st.cuda_input && st.mosaic->canvas().takes_device_memory() && mem && gst_is_cuda_memory(mem)) {
    map = static_cast<GstMapFlags>(GST_MAP_READ | GST_MAP_CUDA);
    device_context = gst_cuda_context_get_handle(GST_CUDA_MEMORY_CAST(mem)->context);
#if GST_CHECK_VERSION(1, 24, 0)
    // 1.24's memory names the stream it was written on: wait for it (1.22's
    // default stream the canvas waits for itself).
    gst_cuda_memory_sync(GST_CUDA_MEMORY_CAST(mem));
#endif
  }
#endif
  // orbextract's device copy of the frame, where it made one: nothing to map
  // or upload.
  std::shared_ptr<const aeromosaic::FrameView> uploaded;
  if (!device_context && st.mosaic->canvas().takes_device_memory()) {
    uploaded = gst_buffer_get_aero_device_frame(inbuf);
    if (uploaded && (uploaded->width != GST_VIDEO_INFO_WIDTH(&st.in_info) ||
                     uploaded->height != GST_VIDEO_INFO_HEIGHT(&st.in_info) || !st.mosaic->canvas().takes(uploaded->layout)))
      uploaded.reset();
  }
  GstVideoFrame in;
  if (!uploaded && !gst_video_frame_map(&in, &st.in_info, inbuf, map)) {
    GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Cannot read the video frame"), (nullptr));
    return false;
  }
  aeromosaic::WarpStats stats;
  try {
    // The device canvas takes grey and YUV frames as they are (and converts
    // each sample where it reads it); the CPU canvas takes BGR.
    aeromosaic::FrameView frame;
    if (uploaded) {
      frame = *uploaded;
    } else if (device_context) {
      // Only the layouts of CUDA_SINK_FORMATS negotiate in CUDA memory.
      if (!aeromosaic::gst::frame_view(&in, frame))
        throw std::runtime_error(std::string("no device layout for ") +
                                 gst_video_format_to_string(GST_VIDEO_FRAME_FORMAT(&in)) + " in CUDA memory");
      frame.on_device = true;
      frame.device_context = device_context;
    } else if (!aeromosaic::gst::frame_view(&in, frame) || !st.mosaic->canvas().takes(frame.layout)) {
      const cv::Mat bgr = st.converter.view(&in, GST_VIDEO_FORMAT_BGR);
      frame = aeromosaic::bgr_frame(bgr.data, bgr.step, bgr.cols, bgr.rows);
    }
    if (tm->width && (static_cast<int>(tm->width) != frame.width || static_cast<int>(tm->height) != frame.height)) {
      // The transform refers to another frame size (a scaler between): map it.
      Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
      S(0, 0) = double(tm->width) / frame.width;
      S(1, 1) = double(tm->height) / frame.height;
      H = H * S;
    }
    stats = st.mosaic->add(frame, tm->segment_id + st.segment_base, H, static_cast<std::int64_t>(tm->frame_id));
  } catch (const std::exception& e) {
    if (!uploaded) gst_video_frame_unmap(&in);
    GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("Stitching failed: %s", e.what()), (nullptr));
    return false;
  }
  if (!uploaded) gst_video_frame_unmap(&in);
  if (stats.tiles_touched > 0) st.dirty = true;
  const aeromosaic::Canvas& canvas = st.mosaic->canvas();
  if (stats.tiles_evicted > 0 && !st.warned_device_limit) {
    st.warned_device_limit = true;
    GST_ELEMENT_INFO(self, RESOURCE, NO_SPACE_LEFT,
                     ("Mosaic device memory limit reached (%zu MiB): least recently used tiles now move to host memory",
                      canvas.options().device_memory_limit >> 20),
                     ("%zu tiles on the device of %zu; nothing is left out", canvas.device_tiles(), canvas.tiles()));
  }
  if (stats.tiles_spilled > 0 && !st.warned_limit) {
    st.warned_limit = true;
    GST_ELEMENT_INFO(self, RESOURCE, NO_SPACE_LEFT,
                     ("Mosaic memory limit reached (%zu MiB): least recently used tiles now spill to disk in \"%s\"",
                      canvas.options().memory_limit >> 20, st.options.spill_dir.empty() ? "$TMPDIR" : st.options.spill_dir.c_str()),
                     ("%zu tiles of %d px; nothing is left out", canvas.tiles(), canvas.options().tile_size));
  }
  GST_DEBUG_OBJECT(self, "stitched frame %" G_GUINT64_FORMAT ": %" G_GINT64_FORMAT " frames, %zu tiles, %zu MiB",
                   tm->frame_id, static_cast<gint64>(st.mosaic->frames()), canvas.tiles(), canvas.memory_bytes() >> 20);
  if (post) {
    gst_element_post_message(
        GST_ELEMENT(self),
        gst_message_new_element(GST_OBJECT(self),
                                gst_structure_new("aeromosaic-stitch", "frame", G_TYPE_UINT64, tm->frame_id,
                                                  "frames-stitched", G_TYPE_INT64, static_cast<gint64>(st.mosaic->frames()),
                                                  "from-device-copy", G_TYPE_BOOLEAN, uploaded != nullptr,
                                                  "width", G_TYPE_INT64, static_cast<gint64>(st.mosaic->width()),
                                                  "height", G_TYPE_INT64, static_cast<gint64>(st.mosaic->height()),
                                                  "segments", G_TYPE_INT, st.mosaic->segments(),
                                                  "tiles", G_TYPE_UINT64, static_cast<guint64>(canvas.tiles()),
                                                  "tiles-spilled", G_TYPE_UINT64, static_cast<guint64>(canvas.spilled_tiles()),
                                                  "memory-bytes", G_TYPE_UINT64, static_cast<guint64>(canvas.memory_bytes()),
                                                  "device-tiles", G_TYPE_UINT64, static_cast<guint64>(canvas.device_tiles()),
                                                  "device-bytes", G_TYPE_UINT64, static_cast<guint64>(canvas.device_bytes()),
                                                  nullptr)));
  }
  return true;
}

static GstFlowReturn gst_mosaic_stitch_transform(GstBaseTransform* trans, GstBuffer* inbuf, GstBuffer* outbuf) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(trans);
  State& st = *self->state;
  const GstAeroTransformMeta* tm = gst_buffer_get_aero_transform_meta(inbuf);
  if (!tm) {
    GST_ELEMENT_ERROR(self, STREAM, FORMAT,
                      ("mosaicstitch received a frame without a transform: put orbextract ! hashmatch upstream (a scaler "
                       "between them that changes the display aspect ratio drops it)"),
                      ("buffer %" GST_PTR_FORMAT " has no GstAeroTransformMeta", inbuf));
    return GST_FLOW_ERROR;
  }
  GST_OBJECT_LOCK(self);
  const bool all = st.mode == GST_AERO_STITCH_ALL;
  const bool post = st.post_messages;
  GST_OBJECT_UNLOCK(self);
  // Frame numbers that start again under a mosaic resume-flight kept:
  // hashmatch began a new flight (it was not kept too, or its settings
  // changed), whose segments go beside the earlier ones, never on top.
  const gint64 frame_id = static_cast<gint64>(tm->frame_id);
  if (st.last_frame >= 0 && frame_id <= st.last_frame && st.mosaic->frames() > 0) {
    st.segment_base = st.mosaic->next_segment_id();
    drop_held(st);
    GST_ELEMENT_WARNING(self, STREAM, FAILED,
                        ("hashmatch started a new flight under the mosaic resume-flight kept: its segments go beside "
                         "the earlier ones"),
                        ("frame %" G_GINT64_FORMAT " after frame %" G_GINT64_FORMAT
                         "; set resume-flight on hashmatch too to continue the flight",
                         frame_id, st.last_frame));
  }
  st.last_frame = frame_id;
  if (tm->status == GST_AERO_TRANSFORM_LOST) return GST_BASE_TRANSFORM_FLOW_DROPPED;
  bool drew = false;
  if (all) {
    drop_held(st);  // the mode changed while playing
  } else {
    // hashmatch makes the last registered frame a keyframe when its
    // reference fails (hashmatch's rules in docs/elements.md): its own
    // record said it was none, so it is held until a later frame names it
    // as its reference, and then stitched where it was registered.
    if (st.held) {
      const GstAeroTransformMeta* hm = gst_buffer_get_aero_transform_meta(st.held);
      if (hm->frame_id == tm->ref_frame_id) {
        GstBuffer* promoted = st.held;
        st.held = nullptr;
        const bool ok = stitch_frame(self, promoted, hm, post);
        gst_buffer_unref(promoted);
        if (!ok) return GST_FLOW_ERROR;
        drew = true;
      }
    }
    // Only the last registered frame can be promoted; a keyframe is the
    // reference itself.
    drop_held(st);
    if (!tm->is_keyframe) st.held = gst_buffer_ref(inbuf);
  }
  if (all || tm->is_keyframe) {
    if (!stitch_frame(self, inbuf, tm, post)) return GST_FLOW_ERROR;
    drew = true;
  }
  if (!drew) return GST_BASE_TRANSFORM_FLOW_DROPPED;

  GstVideoFrame out;
  if (!gst_video_frame_map(&out, &st.out_info, outbuf, GST_MAP_WRITE)) {
    GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Cannot map the preview buffer"), (nullptr));
    return GST_FLOW_ERROR;
  }
  // The preview's rate is variable (framerate=0/1): a buffer lasts until the
  // next, which is not known yet.
  GST_BUFFER_DURATION(outbuf) = GST_CLOCK_TIME_NONE;
  try {
    render_preview(*st.mosaic, &out);
  } catch (const std::exception& e) {
    gst_video_frame_unmap(&out);
    GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("Preview rendering failed: %s", e.what()), (nullptr));
    return GST_FLOW_ERROR;
  }
  gst_video_frame_unmap(&out);
  return GST_FLOW_OK;
}

static void gst_mosaic_stitch_finalize(GObject* object) {
  GstMosaicStitch* self = GST_MOSAIC_STITCH(object);
  drop_held(*self->state);
  delete self->state;
  self->state = nullptr;
  G_OBJECT_CLASS(gst_mosaic_stitch_parent_class)->finalize(object);
}

static void gst_mosaic_stitch_class_init(GstMosaicStitchClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  GstBaseTransformClass* trans_class = GST_BASE_TRANSFORM_CLASS(klass);
  gobject_class->set_property = gst_mosaic_stitch_set_property;
  gobject_class->get_property = gst_mosaic_stitch_get_property;
  gobject_class->finalize = gst_mosaic_stitch_finalize;
  const auto flags = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_READY);

  g_object_class_install_property(gobject_class, PROP_LOCATION,
      g_param_spec_string("location", "Location",
                          "File the full-resolution mosaic is written to at EOS and at a stop (.png, .tif or .jpg, with a .json sidecar)",
                          nullptr, flags));
  g_object_class_install_property(gobject_class, PROP_STITCH_MODE,
      g_param_spec_enum("stitch-mode", "Stitch mode",
                        "Which registered frames are stitched: keyframes (with frames made keyframes later) or all",
                        GST_TYPE_AERO_STITCH_MODE, DEFAULT_PROP_STITCH_MODE,
                        static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_PLAYING)));
  g_object_class_install_property(gobject_class, PROP_BLEND,
      g_param_spec_enum("blend", "Blend mode", "How overlapping frames combine", GST_TYPE_AERO_BLEND, DEFAULT_PROP_BLEND,
                        flags));
  g_object_class_install_property(gobject_class, PROP_EXPOSURE_COMPENSATION,
      g_param_spec_boolean("exposure-compensation", "Exposure compensation",
                           "Estimate each frame's gain per channel from its overlap with the mosaic and apply it",
                           kDefaults.compensate_exposure, flags));
  g_object_class_install_property(gobject_class, PROP_VIGNETTING,
      g_param_spec_double("vignetting", "Vignetting",
                          "The camera's radial fall-off k taken out of every frame, brightness 1 + k at the corners",
                          -0.9, 2.0, kDefaults.vignetting, flags));
  g_object_class_install_property(gobject_class, PROP_MEMORY_LIMIT,
      g_param_spec_uint64("memory-limit", "Memory limit",
                          "MiB of tiles held in memory, past which the least recently used spill to disk", 1,
                          G_MAXUINT64 >> 20, DEFAULT_PROP_MEMORY_LIMIT, flags));
  g_object_class_install_property(gobject_class, PROP_TILE_SIZE,
      g_param_spec_int("tile-size", "Tile size",
                       "Side of one mosaic tile in pixels", 16, 4096,
                       kDefaults.tile_size, flags));
  g_object_class_install_property(gobject_class, PROP_SPILL_LOCATION,
      g_param_spec_string("spill-location", "Spill location",
                          "Folder for tiles spilled past memory-limit (unset: the folder of location)",
                          nullptr, flags));
  g_object_class_install_property(gobject_class, PROP_BACKEND,
      g_param_spec_enum("backend", "Backend",
                        "Where frames are warped and blended and the preview drawn (auto: CUDA where a device is present, else the CPU)",
                        GST_TYPE_AERO_BACKEND, DEFAULT_PROP_BACKEND, flags));
  g_object_class_install_property(gobject_class, PROP_DEVICE_MEMORY_LIMIT,
      g_param_spec_uint64("device-memory-limit", "Device memory limit",
                          "MiB of device memory for tiles with backend=cuda, past which the least recently used move to host memory",
                          1, G_MAXUINT64 >> 20, DEFAULT_PROP_DEVICE_MEMORY_LIMIT, flags));
  g_object_class_install_property(gobject_class, PROP_RESUME_FLIGHT,
      g_param_spec_boolean("resume-flight", "Resume flight",
                           "Keep the mosaic when the element stops (even in NULL) so that the next start continues it",
                           DEFAULT_PROP_RESUME_FLIGHT,
                           static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_PLAYING)));
  g_object_class_install_property(gobject_class, PROP_POST_MESSAGES,
      g_param_spec_boolean("post-messages", "Post messages",
                           "Post an element message \"aeromosaic-stitch\" per stitched frame",
                           DEFAULT_PROP_POST_MESSAGES,
                           static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_PLAYING)));

  GstCaps* sink = sink_caps();
  GstCaps* src = gst_caps_from_string(GST_VIDEO_CAPS_MAKE(SRC_FORMATS));
  gst_element_class_add_pad_template(element_class, gst_pad_template_new("sink", GST_PAD_SINK, GST_PAD_ALWAYS, sink));
  gst_element_class_add_pad_template(element_class, gst_pad_template_new("src", GST_PAD_SRC, GST_PAD_ALWAYS, src));
  gst_caps_unref(sink);
  gst_caps_unref(src);
  gst_element_class_set_static_metadata(element_class, "Mosaic stitcher", "Filter/Editor/Video",
      "Composites registered frames into a tiled mosaic, outputs a live preview and writes the full mosaic at EOS",
      "gst-aeromosaic");
  element_class->change_state = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_change_state);
  trans_class->start = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_start);
  trans_class->stop = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_stop);
  trans_class->sink_event = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_sink_event);
  trans_class->transform_caps = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_transform_caps);
  trans_class->fixate_caps = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_fixate_caps);
  trans_class->set_caps = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_set_caps);
  trans_class->transform_size = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_transform_size);
  trans_class->transform = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_transform);
  trans_class->propose_allocation = GST_DEBUG_FUNCPTR(gst_mosaic_stitch_propose_allocation);
  trans_class->passthrough_on_same_caps = FALSE;
  gst_type_mark_as_plugin_api(GST_TYPE_AERO_BLEND, static_cast<GstPluginAPIFlags>(0));
  gst_type_mark_as_plugin_api(GST_TYPE_AERO_BACKEND, static_cast<GstPluginAPIFlags>(0));
  gst_type_mark_as_plugin_api(GST_TYPE_AERO_STITCH_MODE, static_cast<GstPluginAPIFlags>(0));
}

static void gst_mosaic_stitch_init(GstMosaicStitch* self) { self->state = new State(); }
