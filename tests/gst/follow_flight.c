/* An application that follows a flight through the metas, in plain C
 * against the installed meta library:
 *
 *   cc follow_flight.c $(pkg-config --cflags --libs gstreamer-aeromosaic-meta-1.0) -o follow-flight
 *   ./follow-flight 'DIR/frame_%05d.jpg' [TRAJECTORY.jsonl]
 *
 * It runs multifilesrc ! jpegdec ! videoconvert ! orbextract ! hashmatch !
 * fakesink, reads each frame's metas in a probe on the sink's pad, and
 * prints two lines per frame: from the GstAeroFeaturesMeta its number of
 * features, its first and last keypoints and its first descriptor; from the
 * GstAeroTransformMeta its status, segment, whether it is a keyframe, its
 * inliers, and where its centre lands in the segment (H_world applied to
 * it). The tracking events hashmatch posts on the bus (lost, recovered,
 * new-segment) get a line each. With a second argument, hashmatch also
 * writes the trajectory there. Exits 1 on a pipeline error.
 * tests/gst/install_test.sh builds it against an installed tree and checks
 * its lines against that trajectory and against those of its Python twin,
 * follow_flight.py; docs/metas.md describes the metas.
 */
#include <stdio.h>

#include <gst/aeromosaic/aeromosaicmeta.h>
#include <gst/gst.h>

static GstPadProbeReturn on_buffer(GstPad *pad, GstPadProbeInfo *info, gpointer user_data) {
  GstBuffer *buffer = GST_PAD_PROBE_INFO_BUFFER(info);
  const GstAeroFeaturesMeta *f = gst_buffer_get_aero_features_meta(buffer);
  const GstAeroTransformMeta *t = gst_buffer_get_aero_transform_meta(buffer);
  (void) pad;
  (void) user_data;
  if (f != NULL && f->n_features > 0) {
    /* One printf a line: the bus is read, and printed, on the main thread. */
    const GstAeroKeypoint *first = &f->keypoints[0], *last = &f->keypoints[f->n_features - 1];
    char hex[2 * GST_AERO_DESCRIPTOR_BYTES + 1];
    for (int i = 0; i < GST_AERO_DESCRIPTOR_BYTES; i++) snprintf(hex + 2 * i, 3, "%02x", f->descriptors[i]);
    printf("features %" G_GUINT64_FORMAT " n %u first %.3f %.3f last %.3f %.3f descriptor %s\n", f->frame_id,
           f->n_features, first->x, first->y, last->x, last->y, hex);
  }
  if (t == NULL) return GST_PAD_PROBE_OK;
  if (t->status == GST_AERO_TRANSFORM_LOST) {
    printf("frame %" G_GUINT64_FORMAT " lost\n", t->frame_id);
  } else {
    /* H_world is row-major: frame px -> px of the segment's first keyframe. */
    const double *H = t->H_world;
    const double x = t->width / 2.0, y = t->height / 2.0;
    const double w = H[6] * x + H[7] * y + H[8];
    printf("frame %" G_GUINT64_FORMAT " %s segment %d keyframe %s inliers %u centre %.3f %.3f\n", t->frame_id,
           gst_aero_transform_status_to_string(t->status), t->segment_id, t->is_keyframe ? "yes" : "no",
           t->n_inliers, (H[0] * x + H[1] * y + H[2]) / w, (H[3] * x + H[4] * y + H[5]) / w);
  }
  fflush(stdout);
  return GST_PAD_PROBE_OK;
}

int main(int argc, char **argv) {
  if (argc < 2 || argc > 3) {
    fprintf(stderr, "usage: %s 'DIR/frame_%%05d.jpg' [TRAJECTORY.jsonl]\n", argv[0]);
    return 2;
  }
  gst_init(NULL, NULL);
  GstElement *pipeline = gst_parse_launch(
      "multifilesrc name=src caps=image/jpeg,framerate=30/1 ! jpegdec ! videoconvert ! orbextract "
      "! hashmatch name=match ! fakesink name=sink",
      NULL);
  if (pipeline == NULL) {
    fprintf(stderr, "cannot build the pipeline: are the aeromosaic and base plugins installed?\n");
    return 1;
  }
  GstElement *src = gst_bin_get_by_name(GST_BIN(pipeline), "src");
  GstElement *match = gst_bin_get_by_name(GST_BIN(pipeline), "match");
  GstElement *sink = gst_bin_get_by_name(GST_BIN(pipeline), "sink");
  g_object_set(src, "location", argv[1], NULL);
  if (argc == 3) g_object_set(match, "trajectory-location", argv[2], NULL);
  GstPad *pad = gst_element_get_static_pad(sink, "sink");
  gst_pad_add_probe(pad, GST_PAD_PROBE_TYPE_BUFFER, on_buffer, NULL, NULL);
  gst_object_unref(pad);
  gst_object_unref(src);
  gst_object_unref(match);
  gst_object_unref(sink);

  int status = 0;
  gst_element_set_state(pipeline, GST_STATE_PLAYING);
  GstBus *bus = gst_element_get_bus(pipeline);
  for (;;) {
    GstMessage *m = gst_bus_timed_pop_filtered(
        bus, GST_CLOCK_TIME_NONE, (GstMessageType) (GST_MESSAGE_EOS | GST_MESSAGE_ERROR | GST_MESSAGE_ELEMENT));
    const GstMessageType type = GST_MESSAGE_TYPE(m);
    if (type == GST_MESSAGE_ELEMENT && gst_message_has_name(m, "aeromosaic-tracking")) {
      const GstStructure *s = gst_message_get_structure(m);
      gint64 frame = -1;
      gint segment = -1;
      gst_structure_get_int64(s, "frame", &frame);
      gst_structure_get_int(s, "segment", &segment);
      printf("event %s frame %" G_GINT64_FORMAT " segment %d\n", gst_structure_get_string(s, "event"), frame, segment);
      fflush(stdout);
    } else if (type == GST_MESSAGE_ERROR) {
      GError *error = NULL;
      gst_message_parse_error(m, &error, NULL);
      fprintf(stderr, "error from %s: %s\n", GST_OBJECT_NAME(GST_MESSAGE_SRC(m)), error->message);
      g_clear_error(&error);
      status = 1;
    }
    gst_message_unref(m);
    if (type == GST_MESSAGE_EOS || type == GST_MESSAGE_ERROR) break;
  }
  gst_object_unref(bus);
  gst_element_set_state(pipeline, GST_STATE_NULL);
  gst_object_unref(pipeline);
  return status;
}
