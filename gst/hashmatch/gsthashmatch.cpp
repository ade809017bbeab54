/**
 * SECTION:element-hashmatch
 * @title: hashmatch
 *
 * Registers every frame to the current reference keyframe: its ORB
 * descriptors (from orbextract upstream) are matched against the keyframe's
 * hash tables (the seed paper's M tables over 8-bit descriptor slices), a
 * model is fitted by RANSAC, and the frame's place in the mosaic is attached
 * as a #GstAeroTransformMeta. A frame becomes the new keyframe when it covers
 * less than `keyframe-overlap` of the reference or its inliers run low.
 *
 * A frame the reference cannot register is tried against the last frame
 * registered since the reference (which becomes a keyframe: stills that
 * overlap only their neighbours register frame to frame), then the most
 * recent keyframes, then re-localised among all kept keyframes (their descriptors
 * and hash tables, not pixels): a hit, even in an earlier segment, rejoins
 * that segment in its own world frame. After several frames that fail, a new
 * segment starts. Loss, recovery and new segments are posted on the bus as
 * element messages "aeromosaic-tracking" (event "lost", "recovered" or
 * "new-segment", frame, segment, lost-frames), and marked in the trajectory
 * (`status`, `recovered`, `lost_run`).
 *
 * Stopping (PAUSED to READY, and so NULL) frees the tracker with all its
 * keyframes: the next start is a new flight, with frame numbers from 0 and
 * the trajectory file written anew. With `resume-flight` the application
 * asks to continue instead: the tracker is kept across the stop, even in
 * NULL (holding its keyframes' memory), and the next start goes on with the
 * same flight, appending to the trajectory, unless a matching setting or
 * `trajectory-location` changed in between.
 *
 * Reads: #GstAeroFeaturesMeta (required: a buffer without it is an error).
 * Writes: #GstAeroTransformMeta; with `trajectory-location`, one JSON line per
 * frame, flushed as it passes; with `post-messages`, an element message
 * "aeromosaic-transform" per frame.
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 multifilesrc location=flight/frame_%05d.jpg caps=image/jpeg,framerate=30/1 ! jpegdec ! videoconvert ! orbextract ! hashmatch trajectory-location=t.jsonl ! fakesink
 * ]|
 */
#include "gsthashmatch.h"

#include <cmath>
#include <exception>
#include <memory>
#include <string>

#include <gst/video/video.h>

#include "common/aeroenums.h"
#include "common/featuresmeta.h"
#include "core/parallel.h"
#include "tracking/tracker.h"
#include "io/trajectory.h"

GST_DEBUG_CATEGORY_STATIC(gst_hash_match_debug);
#define GST_CAT_DEFAULT gst_hash_match_debug

namespace {

const aeromosaic::TrackerOptions kDefaults{};
constexpr GstAeroBackend DEFAULT_PROP_BACKEND = GST_AERO_BACKEND_AUTO;
constexpr GstAeroModelChoice DEFAULT_PROP_MODEL = GST_AERO_MODEL_CHOICE_AUTO;
constexpr gboolean DEFAULT_PROP_POST_MESSAGES = FALSE;
constexpr gboolean DEFAULT_PROP_RESUME_FLIGHT = FALSE;

enum {
  PROP_0,
  PROP_N_TABLES,
  PROP_MAX_DISTANCE,
  PROP_RATIO,
  PROP_MODEL,
  PROP_RANSAC_THRESHOLD,
  PROP_MIN_INLIERS,
  PROP_KEYFRAME_OVERLAP,
  PROP_BACKEND,
  PROP_N_THREADS,
  PROP_POST_MESSAGES,
  PROP_TRAJECTORY_LOCATION,
  PROP_RESUME_FLIGHT,
};

struct State {
  // Properties, under the object lock.
  aeromosaic::TrackerOptions options;
  GstAeroModelChoice model = DEFAULT_PROP_MODEL;
  GstAeroBackend backend = DEFAULT_PROP_BACKEND;
  bool post_messages = DEFAULT_PROP_POST_MESSAGES;
  bool resume_flight = DEFAULT_PROP_RESUME_FLIGHT;
  std::string trajectory_location;
  bool need_update = true;
  // Streaming state, freed at stop; with resume-flight the tracker (and
  // what numbers the flight) outlives it (see start()).
  std::string run_key;  // the settings the tracker was made with
  std::unique_ptr<aeromosaic::Tracker> tracker;
  aeromosaic::TrajectoryWriter trajectory;
  aeromosaic::Features features;
  std::int64_t frame = 0;
  bool lost = false;  // the last frame was lost
  int base_width = 0, base_height = 0;  // frame size registration works in
  aeromosaic::FrameResult scaled;        // a result mapped back to another frame size
};

// The settings a tracker is made from, as text: equal keys, same tracker.
std::string run_key(const aeromosaic::TrackerOptions& o, const std::string& trajectory) {
  return std::to_string(o.matcher.n_tables) + "/" + std::to_string(o.matcher.max_distance) + "/" +
         std::to_string(o.matcher.ratio) + "/" + std::to_string(static_cast<int>(o.ransac.model)) + "/" +
         std::to_string(o.auto_homography) + "/" + std::to_string(o.ransac.threshold) + "/" +
         std::to_string(o.min_inliers) + "/" + std::to_string(o.keyframe_overlap) + "/" +
         std::to_string(static_cast<int>(o.backend)) + "/" + trajectory;
}

GstAeroTransformModel to_meta(aeromosaic::Model m) { return static_cast<GstAeroTransformModel>(static_cast<int>(m)); }

GstAeroTransformStatus to_meta(aeromosaic::FrameStatus s) {
  switch (s) {
    case aeromosaic::FrameStatus::Ok: return GST_AERO_TRANSFORM_OK;
    case aeromosaic::FrameStatus::NewSegment: return GST_AERO_TRANSFORM_NEW_SEGMENT;
    default: return GST_AERO_TRANSFORM_LOST;
  }
}

void set_matrix_field(GstStructure* s, const char* name, const aeromosaic::FrameResult& r, const Eigen::Matrix3d& H) {
  GValue array = G_VALUE_INIT;
  gst_value_array_init(&array, 9);
  if (r.status != aeromosaic::FrameStatus::Lost) {
    for (int i = 0; i < 9; ++i) {
      GValue v = G_VALUE_INIT;
      g_value_init(&v, G_TYPE_DOUBLE);
      g_value_set_double(&v, H(i / 3, i % 3));
      gst_value_array_append_and_take_value(&array, &v);
    }
  }
  gst_structure_take_value(s, name, &array);
}

}  // namespace

struct _GstHashMatch {
  GstBaseTransform parent;
  State* state;
};

G_DEFINE_TYPE_WITH_CODE(GstHashMatch, gst_hash_match, GST_TYPE_BASE_TRANSFORM,
                        GST_DEBUG_CATEGORY_INIT(gst_hash_match_debug, "hashmatch", 0,
                                                "hash-table matching and registration"));
GST_ELEMENT_REGISTER_DEFINE(hashmatch, "hashmatch", GST_RANK_NONE, GST_TYPE_HASH_MATCH);

static void gst_hash_match_set_property(GObject* object, guint prop_id, const GValue* value, GParamSpec* pspec) {
  GstHashMatch* self = GST_HASH_MATCH(object);
  GST_OBJECT_LOCK(self);
  aeromosaic::TrackerOptions& o = self->state->options;
  switch (prop_id) {
    case PROP_N_TABLES: o.matcher.n_tables = g_value_get_int(value); break;
    case PROP_MAX_DISTANCE: o.matcher.max_distance = g_value_get_int(value); break;
    case PROP_RATIO: o.matcher.ratio = static_cast<float>(g_value_get_double(value)); break;
    case PROP_MODEL: self->state->model = static_cast<GstAeroModelChoice>(g_value_get_enum(value)); break;
    case PROP_RANSAC_THRESHOLD: o.ransac.threshold = g_value_get_double(value); break;
    case PROP_MIN_INLIERS: o.min_inliers = g_value_get_int(value); break;
    case PROP_KEYFRAME_OVERLAP: o.keyframe_overlap = g_value_get_double(value); break;
    case PROP_BACKEND: self->state->backend = static_cast<GstAeroBackend>(g_value_get_enum(value)); break;
    case PROP_N_THREADS: o.matcher.threads = static_cast<int>(g_value_get_uint(value)); break;
    case PROP_POST_MESSAGES:
      // Read per frame: takes effect at once, nothing to restart.
      self->state->post_messages = g_value_get_boolean(value);
      GST_OBJECT_UNLOCK(self);
      return;
    case PROP_RESUME_FLIGHT:
      // Read at stop and start: nothing to restart.
      self->state->resume_flight = g_value_get_boolean(value);
      GST_OBJECT_UNLOCK(self);
      return;
    case PROP_TRAJECTORY_LOCATION: {
      const char* s = g_value_get_string(value);
      self->state->trajectory_location = s ? s : "";
      break;
    }
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      GST_OBJECT_UNLOCK(self);
      return;
  }
  self->state->need_update = true;
  GST_OBJECT_UNLOCK(self);
}

static void gst_hash_match_get_property(GObject* object, guint prop_id, GValue* value, GParamSpec* pspec) {
  GstHashMatch* self = GST_HASH_MATCH(object);
  GST_OBJECT_LOCK(self);
  const aeromosaic::TrackerOptions& o = self->state->options;
  switch (prop_id) {
    case PROP_N_TABLES: g_value_set_int(value, o.matcher.n_tables); break;
    case PROP_MAX_DISTANCE: g_value_set_int(value, o.matcher.max_distance); break;
    case PROP_RATIO: g_value_set_double(value, o.matcher.ratio); break;
    case PROP_MODEL: g_value_set_enum(value, self->state->model); break;
    case PROP_RANSAC_THRESHOLD: g_value_set_double(value, o.ransac.threshold); break;
    case PROP_MIN_INLIERS: g_value_set_int(value, o.min_inliers); break;
    case PROP_KEYFRAME_OVERLAP: g_value_set_double(value, o.keyframe_overlap); break;
    case PROP_BACKEND: g_value_set_enum(value, self->state->backend); break;
    case PROP_N_THREADS: g_value_set_uint(value, static_cast<guint>(o.matcher.threads)); break;
    case PROP_POST_MESSAGES: g_value_set_boolean(value, self->state->post_messages); break;
    case PROP_RESUME_FLIGHT: g_value_set_boolean(value, self->state->resume_flight); break;
    case PROP_TRAJECTORY_LOCATION:
      g_value_set_string(value, self->state->trajectory_location.empty() ? nullptr
                                                                          : self->state->trajectory_location.c_str());
      break;
    default: G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec); break;
  }
  GST_OBJECT_UNLOCK(self);
}

// Everything the flight holds: the tracker with its keyframes and hash
// tables, the frame buffers.
static void release_flight(State& st) {
  st.tracker.reset();
  st.features = aeromosaic::Features();
  st.scaled = aeromosaic::FrameResult();
  st.run_key.clear();
  st.frame = 0;
  st.lost = false;
  st.base_width = st.base_height = 0;
}

static gboolean gst_hash_match_start(GstBaseTransform* trans) {
  GstHashMatch* self = GST_HASH_MATCH(trans);
  State& st = *self->state;
  GST_OBJECT_LOCK(self);
  aeromosaic::TrackerOptions options = st.options;
  options.backend = gst_aero_backend_to_engine(st.backend);
  options.auto_homography = st.model == GST_AERO_MODEL_CHOICE_AUTO;
  options.ransac.model = st.model == GST_AERO_MODEL_CHOICE_AUTO ? aeromosaic::Model::Similarity
                                                                : static_cast<aeromosaic::Model>(st.model);
  const std::string location = st.trajectory_location;
  const bool resume_flight = st.resume_flight;
  st.need_update = false;
  GST_OBJECT_UNLOCK(self);
  // A tracker kept by resume-flight continues the flight when the settings
  // are the same (n-threads aside: it changes the speed, never the
  // registrations).
  const std::string key = run_key(options, location);
  const bool resume = resume_flight && st.tracker && key == st.run_key;
  if (resume) {
    GST_INFO_OBJECT(self, "continuing after frame %" G_GINT64_FORMAT " with %zu keyframes", st.frame,
                    st.tracker->keyframes_kept());
  } else {
    release_flight(st);
  }
  st.run_key = key;
  try {
    if (resume)
      st.tracker->set_threads(options.matcher.threads);
    else
      st.tracker = std::make_unique<aeromosaic::Tracker>(options);
  } catch (const std::invalid_argument& e) {
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS, ("Invalid hashmatch settings: %s", e.what()), (nullptr));
    return FALSE;
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, LIBRARY, INIT, ("Cannot set up matching: %s", e.what()), (nullptr));
    return FALSE;
  }
  if (!location.empty()) {
    try {
      st.trajectory.open(location, resume);
    } catch (const std::exception& e) {
      GST_ELEMENT_ERROR(self, RESOURCE, OPEN_WRITE, ("Cannot write the trajectory file \"%s\"", location.c_str()),
                        ("%s", e.what()));
      st.tracker.reset();
      return FALSE;
    }
  }
  GST_INFO_OBJECT(self, "matching with %d tables, max distance %d, model %s%s, %d threads", options.matcher.n_tables,
                  options.matcher.max_distance, aeromosaic::to_string(options.ransac.model),
                  options.auto_homography ? " or homography" : "", options.matcher.threads);
  return TRUE;
}

static gboolean gst_hash_match_stop(GstBaseTransform* trans) {
  GstHashMatch* self = GST_HASH_MATCH(trans);
  State& st = *self->state;
  st.trajectory.close();  // every line is flushed already
  GST_OBJECT_LOCK(self);
  const bool keep = st.resume_flight;
  GST_OBJECT_UNLOCK(self);
  if (keep && st.tracker) {
    GST_INFO_OBJECT(self, "resume-flight: keeping %zu keyframes after frame %" G_GINT64_FORMAT,
                    st.tracker->keyframes_kept(), st.frame);
  } else {
    release_flight(st);
  }
  return TRUE;
}

// A flight kept by resume-flight is freed in NULL once the property is off.
static GstStateChangeReturn gst_hash_match_change_state(GstElement* element, GstStateChange transition) {
  const GstStateChangeReturn ret = GST_ELEMENT_CLASS(gst_hash_match_parent_class)->change_state(element, transition);
  if (transition == GST_STATE_CHANGE_READY_TO_NULL) {
    GstHashMatch* self = GST_HASH_MATCH(element);
    GST_OBJECT_LOCK(self);
    const bool keep = self->state->resume_flight;
    GST_OBJECT_UNLOCK(self);
    if (!keep) release_flight(*self->state);
  }
  return ret;
}

static void post_tracking_event(GstHashMatch* self, const char* event, const aeromosaic::FrameResult& r) {
  gst_element_post_message(
      GST_ELEMENT(self),
      gst_message_new_element(GST_OBJECT(self),
                              gst_structure_new("aeromosaic-tracking", "event", G_TYPE_STRING, event, "frame",
                                                G_TYPE_INT64, static_cast<gint64>(r.frame), "segment", G_TYPE_INT,
                                                r.segment, "lost-frames", G_TYPE_INT, r.lost_run, nullptr)));
}

// Transitions of tracking, on the bus: always posted (they are rare).
static void post_tracking_events(GstHashMatch* self, const aeromosaic::FrameResult& r) {
  State& st = *self->state;
  const bool lost = r.status == aeromosaic::FrameStatus::Lost;
  if (lost && !st.lost && st.frame > 0) {
    GST_INFO_OBJECT(self, "tracking lost at frame %" G_GINT64_FORMAT, r.frame);
    post_tracking_event(self, "lost", r);
  } else if (r.status == aeromosaic::FrameStatus::NewSegment && r.segment > 0) {
    GST_ELEMENT_WARNING(self, STREAM, FAILED,
                        ("Tracking was lost: frame %" G_GINT64_FORMAT " starts segment %d", r.frame, r.segment),
                        ("after %d frames that could not be registered, none of them found among the kept keyframes",
                         r.lost_run));
    post_tracking_event(self, "new-segment", r);
  } else if (r.recovered) {
    GST_ELEMENT_INFO(self, STREAM, FAILED,
                     ("Tracking recovered at frame %" G_GINT64_FORMAT " (segment %d) after %d lost frames", r.frame,
                      r.segment, r.lost_run),
                     (nullptr));
    post_tracking_event(self, "recovered", r);
  }
  st.lost = lost;
}

static GstFlowReturn gst_hash_match_transform_ip(GstBaseTransform* trans, GstBuffer* buf) {
  GstHashMatch* self = GST_HASH_MATCH(trans);
  State& st = *self->state;
  GstAeroFeaturesMeta* fm = gst_buffer_get_aero_features_meta(buf);
  if (!fm) {
    GST_ELEMENT_ERROR(self, STREAM, FORMAT,
                      ("hashmatch received a frame without ORB features: put orbextract upstream of hashmatch (a scaler "
                       "between them that changes the display aspect ratio drops them)"),
                      ("buffer %" GST_PTR_FORMAT " has no GstAeroFeaturesMeta", buf));
    return GST_FLOW_ERROR;
  }
  GST_OBJECT_LOCK(self);
  if (st.need_update) {
    GST_OBJECT_UNLOCK(self);
    GST_ELEMENT_WARNING(self, LIBRARY, SETTINGS, ("hashmatch settings changed while running: they apply from the next start"),
                        (nullptr));
    GST_OBJECT_LOCK(self);
    st.need_update = false;
  }
  const bool post = st.post_messages;
  GST_OBJECT_UNLOCK(self);

  // The meta's arrays into the engine's features (reused storage), with the
  // device copy of the descriptors borrowed for this frame.
  aeromosaic::Features& f = st.features;
  aero_read_features(fm, f);
  // Registration works at the first frame's size: a stream whose resolution
  // changes (caps renegotiated mid-flight) has its keypoints rescaled to it,
  // and the transforms come back in the frame's own pixels.
  if (st.base_width == 0 || fm->width == 0 || fm->height == 0) {
    st.base_width = static_cast<int>(fm->width);
    st.base_height = static_cast<int>(fm->height);
  }
  const double sx = fm->width ? double(st.base_width) / fm->width : 1.0;
  const double sy = fm->height ? double(st.base_height) / fm->height : 1.0;
  if (sx != 1.0 || sy != 1.0) {
    GST_LOG_OBJECT(self, "frame %ux%u registered at %dx%d", fm->width, fm->height, st.base_width, st.base_height);
    for (aeromosaic::Keypoint& k : f.keypoints) {
      k.x = static_cast<float>(k.x * sx);
      k.y = static_cast<float>(k.y * sy);
      k.size = static_cast<float>(gst_aero_keypoint_scale_size(k.size, sx, sy));
    }
  }
  f.width = st.base_width;
  f.height = st.base_height;
  const aeromosaic::FrameResult* r = nullptr;
  try {
    r = &st.tracker->process(st.frame, f);
    f.device = {};
  } catch (const std::exception& e) {
    f.device = {};
    GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("Registration failed: %s", e.what()), (nullptr));
    return GST_FLOW_ERROR;
  }

  GstAeroTransformMeta* tm = gst_buffer_add_aero_transform_meta(buf);
  tm->frame_id = static_cast<guint64>(r->frame);
  tm->ref_frame_id = r->ref < 0 ? 0 : static_cast<guint64>(r->ref);
  tm->segment_id = r->segment;
  tm->is_keyframe = r->keyframe;
  tm->status = to_meta(r->status);
  tm->model = to_meta(r->model);
  tm->width = fm->width;
  tm->height = fm->height;
  tm->n_matches = static_cast<guint>(r->matches);
  tm->n_inliers = static_cast<guint>(r->inliers);
  if (sx != 1.0 || sy != 1.0) {
    // Frame px -> registration px first. The result is the tracker's, so a
    // copy: the trajectory and the messages below report the same numbers.
    st.scaled = *r;
    const Eigen::Matrix3d S = Eigen::Vector3d(sx, sy, 1.0).asDiagonal();
    st.scaled.H_ref = r->H_ref * S;
    st.scaled.H_world = r->H_world * S;
    r = &st.scaled;
  }
  for (int i = 0; i < 9; ++i) {
    tm->H_ref[i] = r->H_ref(i / 3, i % 3);
    tm->H_world[i] = r->H_world(i / 3, i % 3);
  }

  const GstClockTime pts = GST_BUFFER_PTS(buf);
  if (st.trajectory.is_open()) {
    try {
      st.trajectory.write(aeromosaic::make_record(
          *r, GST_CLOCK_TIME_IS_VALID(pts) ? std::optional<std::int64_t>(static_cast<std::int64_t>(pts)) : std::nullopt));
    } catch (const std::exception& e) {
      GST_ELEMENT_ERROR(self, RESOURCE, WRITE, ("Cannot write the trajectory file"), ("%s", e.what()));
      return GST_FLOW_ERROR;
    }
  }
  if (r->status == aeromosaic::FrameStatus::Lost) {
    GST_DEBUG_OBJECT(self, "frame %" G_GINT64_FORMAT " lost (%d matches, %d inliers)", r->frame, r->matches, r->inliers);
  }
  post_tracking_events(self, *r);
  if (post) {
    GstStructure* s = gst_structure_new("aeromosaic-transform", "frame", G_TYPE_UINT64, tm->frame_id,
                                        "pts", G_TYPE_UINT64, static_cast<guint64>(pts),
                                        "status", G_TYPE_STRING, aeromosaic::to_string(r->status),
                                        "keyframe", G_TYPE_BOOLEAN, r->keyframe, "segment", G_TYPE_INT, r->segment,
                                        "ref", G_TYPE_INT64, static_cast<gint64>(r->ref),
                                        "matches", G_TYPE_INT, r->matches, "inliers", G_TYPE_INT, r->inliers,
                                        "recovered", G_TYPE_BOOLEAN, r->recovered, nullptr);
    set_matrix_field(s, "H_ref", *r, r->H_ref);
    set_matrix_field(s, "H_world", *r, r->H_world);
    gst_element_post_message(GST_ELEMENT(self), gst_message_new_element(GST_OBJECT(self), s));
  }
  GST_LOG_OBJECT(self, "frame %" G_GINT64_FORMAT ": %s, ref %" G_GINT64_FORMAT ", %d matches, %d inliers%s", r->frame,
                 aeromosaic::to_string(r->status), r->ref, r->matches, r->inliers, r->keyframe ? ", keyframe" : "");
  ++st.frame;
  return GST_FLOW_OK;
}

static void gst_hash_match_finalize(GObject* object) {
  GstHashMatch* self = GST_HASH_MATCH(object);
  delete self->state;
  self->state = nullptr;
  G_OBJECT_CLASS(gst_hash_match_parent_class)->finalize(object);
}

static void gst_hash_match_class_init(GstHashMatchClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  GstBaseTransformClass* trans_class = GST_BASE_TRANSFORM_CLASS(klass);
  gobject_class->set_property = gst_hash_match_set_property;
  gobject_class->get_property = gst_hash_match_get_property;
  gobject_class->finalize = gst_hash_match_finalize;
  const auto flags = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_READY);

  g_object_class_install_property(gobject_class, PROP_N_TABLES,
      g_param_spec_int("n-tables", "Hash tables",
                       "Hash tables M, table t keyed by byte t of the 256-bit descriptor", 1, 32, kDefaults.matcher.n_tables, flags));
  g_object_class_install_property(gobject_class, PROP_MAX_DISTANCE,
      g_param_spec_int("max-distance", "Maximum distance",
                       "Largest Hamming distance (bits of 256) of an accepted match", 0, 256,
                       kDefaults.matcher.max_distance, flags));
  g_object_class_install_property(gobject_class, PROP_RATIO,
      g_param_spec_double("ratio", "Ratio test",
                          "Accept a match only below this fraction of the second best distance (0: no ratio test)",
                          0.0, 1.0, kDefaults.matcher.ratio, flags));
  g_object_class_install_property(gobject_class, PROP_MODEL,
      g_param_spec_enum("model", "Model", "Transform fitted between a frame and its keyframe",
                        GST_TYPE_AERO_MODEL, DEFAULT_PROP_MODEL, flags));
  g_object_class_install_property(gobject_class, PROP_RANSAC_THRESHOLD,
      g_param_spec_double("ransac-threshold", "RANSAC threshold",
                          "Reprojection distance in pixels under which a match is an inlier", 0.1, 100.0,
                          kDefaults.ransac.threshold, flags));
  g_object_class_install_property(gobject_class, PROP_MIN_INLIERS,
      g_param_spec_int("min-inliers", "Minimum inliers",
                       "Inliers a frame needs to count as registered", 3, 10000, kDefaults.min_inliers, flags));
  g_object_class_install_property(gobject_class, PROP_KEYFRAME_OVERLAP,
      g_param_spec_double("keyframe-overlap", "Keyframe overlap",
                          "A frame becomes the new keyframe when it covers less than this fraction of the "
                          "reference keyframe", 0.0, 1.0, kDefaults.keyframe_overlap, flags));
  g_object_class_install_property(gobject_class, PROP_BACKEND,
      g_param_spec_enum("backend", "Backend",
                        "Where matching runs (auto: CUDA where a device is present, else the CPU)",
                        GST_TYPE_AERO_BACKEND, DEFAULT_PROP_BACKEND, flags));
  g_object_class_install_property(gobject_class, PROP_N_THREADS,
      g_param_spec_uint("n-threads", "Threads",
                        "CPU threads of matching on the CPU, the queries split between them (0: the thread budget)",
                        0, aeromosaic::kMaxThreads, static_cast<guint>(kDefaults.matcher.threads), flags));
  g_object_class_install_property(gobject_class, PROP_POST_MESSAGES,
      g_param_spec_boolean("post-messages", "Post messages",
                           "Post an element message \"aeromosaic-transform\" per frame",
                           DEFAULT_PROP_POST_MESSAGES,
                           static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_PLAYING)));
  g_object_class_install_property(gobject_class, PROP_RESUME_FLIGHT,
      g_param_spec_boolean("resume-flight", "Resume flight",
                           "Keep the flight when the element stops (even in NULL) so that the next start continues it",
                           DEFAULT_PROP_RESUME_FLIGHT,
                           static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_PLAYING)));
  g_object_class_install_property(gobject_class, PROP_TRAJECTORY_LOCATION,
      g_param_spec_string("trajectory-location", "Trajectory location",
                          "JSON Lines file with one line per frame, flushed as frames pass",
                          nullptr, flags));

  GstCaps* caps = gst_caps_from_string("video/x-raw(ANY)");
  gst_element_class_add_pad_template(element_class, gst_pad_template_new("sink", GST_PAD_SINK, GST_PAD_ALWAYS, caps));
  gst_element_class_add_pad_template(element_class, gst_pad_template_new("src", GST_PAD_SRC, GST_PAD_ALWAYS, caps));
  gst_caps_unref(caps);
  gst_element_class_set_static_metadata(element_class, "Hash-table frame registration", "Filter/Analyzer/Video",
      "Matches ORB features against the reference keyframe with hash tables, fits the frame transform by "
      "RANSAC and attaches GstAeroTransformMeta",
      "gst-aeromosaic");
  element_class->change_state = GST_DEBUG_FUNCPTR(gst_hash_match_change_state);
  trans_class->start = GST_DEBUG_FUNCPTR(gst_hash_match_start);
  trans_class->stop = GST_DEBUG_FUNCPTR(gst_hash_match_stop);
  trans_class->transform_ip = GST_DEBUG_FUNCPTR(gst_hash_match_transform_ip);
  trans_class->passthrough_on_same_caps = FALSE;
  gst_type_mark_as_plugin_api(GST_TYPE_AERO_MODEL, static_cast<GstPluginAPIFlags>(0));
}

static void gst_hash_match_init(GstHashMatch* self) {
  self->state = new State();
  gst_base_transform_set_in_place(GST_BASE_TRANSFORM(self), TRUE);
}
