#!/usr/bin/env python3
"""Follows a flight through the metas, in Python: the twin of follow_flight.c.

It reads the metas through GObject introspection (the GstAeromosaic-1.0
typelib installed with the meta library; python3-gi, gir1.2-gstreamer-1.0):

    GI_TYPELIB_PATH=PREFIX/LIBDIR/girepository-1.0 \\
        python3 follow_flight.py 'DIR/frame_%05d.jpg' [TRAJECTORY.jsonl]

It runs multifilesrc ! jpegdec ! videoconvert ! orbextract ! hashmatch !
fakesink, reads each frame's metas in a probe on the sink's pad and prints
the lines follow_flight.c prints, to the digit: per frame one from the
features meta (its number of features, first and last keypoints and first
descriptor) and one from the transform meta (status, segment, keyframe,
inliers, and where the frame's centre lands in the segment), and a line per
tracking event hashmatch posts on the bus. With a second argument, hashmatch
also writes the trajectory there. Exits 1 on a pipeline error.
tests/gst/install_test.sh runs it against an installed tree and checks its
lines against the trajectory and against follow_flight.c's; docs/metas.md
shows its essential lines.
"""
import sys

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstAeromosaic", "1.0")
from gi.repository import GLib, GstAeromosaic, Gst  # noqa: E402


def say(line):
    """One write a line: the probe runs on the streaming thread, the bus is
    read on the main one."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def on_buffer(pad, info):
    buffer = info.get_buffer()
    features = GstAeromosaic.buffer_get_aero_features_meta(buffer)
    if features is not None and features.n_features > 0:
        keypoints = features.get_keypoints()  # n_features GstAeroKeypoint
        descriptors = features.get_descriptors()  # bytes: n_features x 32
        first, last = keypoints[0], keypoints[-1]
        say("features %d n %d first %.3f %.3f last %.3f %.3f descriptor %s" % (
            features.frame_id, features.n_features, first.x, first.y, last.x, last.y,
            descriptors[:GstAeromosaic.AERO_DESCRIPTOR_BYTES].hex()))
    t = GstAeromosaic.buffer_get_aero_transform_meta(buffer)
    if t is None:
        return Gst.PadProbeReturn.OK
    if t.status == GstAeromosaic.AeroTransformStatus.LOST:
        say("frame %d lost" % t.frame_id)
    else:
        # H_world is row-major: frame px -> px of the segment's first keyframe.
        H = t.H_world
        x, y = t.width / 2.0, t.height / 2.0
        w = H[6] * x + H[7] * y + H[8]
        say("frame %d %s segment %d keyframe %s inliers %d centre %.3f %.3f" % (
            t.frame_id, GstAeromosaic.aero_transform_status_to_string(t.status), t.segment_id,
            "yes" if t.is_keyframe else "no", t.n_inliers,
            (H[0] * x + H[1] * y + H[2]) / w, (H[3] * x + H[4] * y + H[5]) / w))
    return Gst.PadProbeReturn.OK


def main(argv):
    if len(argv) not in (2, 3):
        print("usage: %s 'DIR/frame_%%05d.jpg' [TRAJECTORY.jsonl]" % argv[0], file=sys.stderr)
        return 2
    Gst.init(None)
    try:
        pipeline = Gst.parse_launch(
            "multifilesrc name=src caps=image/jpeg,framerate=30/1 ! jpegdec ! videoconvert ! orbextract "
            "! hashmatch name=match ! fakesink name=sink")
    except GLib.Error as e:
        print("cannot build the pipeline (%s): are the aeromosaic and base plugins installed?" % e.message,
              file=sys.stderr)
        return 1
    pipeline.get_by_name("src").set_property("location", argv[1])
    if len(argv) == 3:
        pipeline.get_by_name("match").set_property("trajectory-location", argv[2])
    pipeline.get_by_name("sink").get_static_pad("sink").add_probe(Gst.PadProbeType.BUFFER, on_buffer)

    status = 0
    pipeline.set_state(Gst.State.PLAYING)
    bus = pipeline.get_bus()
    while True:
        m = bus.timed_pop_filtered(Gst.CLOCK_TIME_NONE,
                                   Gst.MessageType.EOS | Gst.MessageType.ERROR | Gst.MessageType.ELEMENT)
        if m.type == Gst.MessageType.ELEMENT and m.has_name("aeromosaic-tracking"):
            s = m.get_structure()
            found, frame = s.get_int64("frame")
            frame = frame if found else -1
            found, segment = s.get_int("segment")
            segment = segment if found else -1
            say("event %s frame %d segment %d" % (s.get_string("event"), frame, segment))
        elif m.type == Gst.MessageType.ERROR:
            error, _ = m.parse_error()
            print("error from %s: %s" % (m.src.get_name(), error.message), file=sys.stderr)
            status = 1
        if m.type in (Gst.MessageType.EOS, Gst.MessageType.ERROR):
            break
    pipeline.set_state(Gst.State.NULL)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv))
