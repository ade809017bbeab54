// GstHarness and pipeline tests of orbextract, hashmatch and mosaicstitch.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <fstream>
#include <set>
#include <string>

#include <gst/app/gstappsink.h>
#include <gst/app/gstappsrc.h>
#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gst/video/video.h>
#include <gtest/gtest-spi.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#ifdef AEROMOSAIC_HAVE_GSTCUDA
#include <gst/cuda/gstcudacontext.h>
#include <gst/cuda/gstcudamemory.h>

#include "aeromosaic_cuda.h"
#endif

#include "core/backend.h"
#include "sim/flight.h"
#include "io/json.h"
#include "sim/metrics.h"
#include "meta/aeromosaicmeta.h"
#include "features/orb.h"
#include "io/trajectory.h"
#include "gpu.h"
#include "gst_test_util.h"
#include "../engine/same_features.h"

namespace aeromosaic {
namespace {

using namespace gsttest;

// The features a meta carries, for comparing with an extractor's.
Features features_of(const GstAeroFeaturesMeta* m) {
  Features f;
  f.resize(m->n_features);
  for (guint i = 0; i < m->n_features; ++i) {
    const GstAeroKeypoint& k = m->keypoints[i];
    f.keypoints[i] = {k.x, k.y, k.size, k.angle, k.response, k.octave};
  }
  std::memcpy(f.descriptor_words.data(), m->descriptors, m->n_features * 32);
  return f;
}

// The features `extractor` finds in the gray version of `bgr`: what
// orbextract must attach for that frame.
Features features_of(const cv::Mat& bgr, FeatureExtractor& extractor) {
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  Features f;
  extractor.extract({gray.data, gray.cols, gray.rows, gray.step[0]}, f);
  return f;
}

TEST(OrbExtract, AttachesFeaturesAndPassesVideoUnchanged) {
  GstHarness* h = gst_harness_new("orbextract");
  const cv::Mat img = texture(640, 480);
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, 640, 480);
  GstBuffer* in = buffer_from(img, &info);
  GstMapInfo before;
  gst_buffer_map(in, &before, GST_MAP_READ);
  std::vector<guint8> copy(before.data, before.data + before.size);
  gst_buffer_unmap(in, &before);
  ASSERT_EQ(gst_harness_push(h, in), GST_FLOW_OK);
  GstBuffer* out = gst_harness_pull(h);
  ASSERT_NE(out, nullptr);
  GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
  ASSERT_NE(m, nullptr);
  EXPECT_EQ(m->frame_id, 0u);
  EXPECT_EQ(m->width, 640u);
  EXPECT_EQ(m->height, 480u);
  EXPECT_GT(m->n_features, 500u);
  EXPECT_LE(m->n_features, 2000u);
  EXPECT_EQ(reinterpret_cast<guintptr>(m->descriptors) % 64, 0u);
  // The default backend (auto) is CUDA where a device is present.
  EXPECT_EQ(m->memory_type, cuda_available() ? GST_AERO_MEMORY_CUDA : GST_AERO_MEMORY_SYSTEM);
  for (guint i = 0; i < m->n_features; ++i) {
    ASSERT_LT(m->keypoints[i].x, 640.f);
    ASSERT_LT(m->keypoints[i].y, 480.f);
  }
  GstMapInfo after;
  gst_buffer_map(out, &after, GST_MAP_READ);
  EXPECT_EQ(0, std::memcmp(after.data, copy.data(), copy.size())) << "video passes through unchanged";
  gst_buffer_unmap(out, &after);
  gst_buffer_unref(out);
  // The frame id counts frames.
  out = push_pull(h, img, "BGR");
  EXPECT_EQ(gst_buffer_get_aero_features_meta(out)->frame_id, 1u);
  gst_buffer_unref(out);
  gst_harness_teardown(h);
}

// Pushes `img` as I420 (whose luma the extractors read as it is) through
// the harness `launch` and checks that the features meta carries `ref`.
void expect_features_of_i420(const char* launch, const cv::Mat& img, const Features& ref) {
  GstHarness* h = gst_harness_new_parse(launch);
  gst_harness_set_src_caps_str(h, caps_string("I420", img.cols, img.rows).c_str());
  GstBuffer* out = push_pull(h, img, "I420");
  const GstAeroFeaturesMeta* m = out ? gst_buffer_get_aero_features_meta(out) : nullptr;
  EXPECT_NE(m, nullptr);
  if (m) {
    EXPECT_EQ(m->n_features, ref.size());
    if (m->n_features == ref.size()) {
      EXPECT_EQ(0, std::memcmp(m->descriptors, ref.descriptor_words.data(), ref.size() * 32));
    }
  }
  if (out) gst_buffer_unref(out);
  gst_harness_teardown(h);
}

// A synchronised sink that falls behind (a display) sends QoS upstream:
// orbextract still passes every frame on, and drops the late ones only
// with qos=true.
TEST(OrbExtract, LateFramesAreKeptUnlessQosIsOn) {
  for (const bool qos : {false, true}) {
    GstHarness* h = gst_harness_new_parse(qos ? "orbextract qos=true" : "orbextract");
    gst_harness_set_src_caps_str(h, caps_string("GRAY8", 64, 64).c_str());
    GstVideoInfo info;
    gst_video_info_set_format(&info, GST_VIDEO_FORMAT_GRAY8, 64, 64);
    const GstClockTime frame = GST_SECOND / 30;
    int out = 0;
    for (int i = 0; i < 10; ++i) {
      GstBuffer* b = buffer_from(texture(64, 64), &info);
      GST_BUFFER_PTS(b) = i * frame;
      GST_BUFFER_DURATION(b) = frame;
      ASSERT_EQ(gst_harness_push(h, b), GST_FLOW_OK);
      while (GstBuffer* o = gst_harness_try_pull(h)) {
        ++out;
        gst_buffer_unref(o);
      }
      // The sink is a second late with the first frame: the next ones
      // arrive too late for it.
      if (i == 0) {
        ASSERT_TRUE(gst_harness_push_upstream_event(h, gst_event_new_qos(GST_QOS_TYPE_UNDERFLOW, 0.5, GST_SECOND, 0)));
      }
    }
    if (qos) EXPECT_LT(out, 10);
    else EXPECT_EQ(out, 10);
    gst_harness_teardown(h);
  }
}

// Width 637 (not a multiple of 4): I420's luma stride is padded to 640. The
// features must be those of the packed image.
TEST(OrbExtract, HonoursPaddedStrideOfOddWidths) {
  const cv::Mat img = texture(637, 401);
  // The element's default backend is the engine's (resolve()).
  expect_features_of_i420("orbextract", img, features_of(img, *make_feature_extractor(OrbOptions{}, Backend::Auto)));
}

// n-threads: one by default; on the CPU more cut the pyramid levels into
// bands, the features those of the engine's extractor with as many threads.
TEST(OrbExtract, NThreadsGivesTheEnginesBandedFeatures) {
  GstElement* e = gst_element_factory_make("orbextract", nullptr);
  guint threads = 99;
  g_object_get(e, "n-threads", &threads, nullptr);
  EXPECT_EQ(threads, 1u);
  gst_object_unref(e);

  const cv::Mat img = texture(1280, 720);
  OrbOptions o;
  o.threads = 3;
  const Features banded = features_of(img, *make_feature_extractor(o, Backend::Cpu));
  const Features one = features_of(img, *make_feature_extractor(OrbOptions{}, Backend::Cpu));
  EXPECT_NE(banded.descriptor_words, one.descriptor_words);
  expect_features_of_i420("orbextract backend=cpu n-threads=3", img, banded);
}

// Frames so small that edge-threshold leaves under half of them get one
// warning naming the threshold to set (once per size and threshold); the
// frames still get their features. Larger frames, or a smaller threshold,
// get none.
TEST(OrbExtract, WarnsOnceWhenFramesAreSmallForTheEdgeThreshold) {
  const cv::Mat small = texture(240, 135), large = texture(640, 360);
  auto warnings_for = [](const char* launch, const cv::Mat& img, int frames, std::vector<std::string>& texts) {
    GstHarness* h = harness_with_bus(launch);
    gst_harness_set_src_caps_str(h, caps_string("BGR", img.cols, img.rows).c_str());
    for (int i = 0; i < frames; ++i) {
      GstBuffer* out = push_pull(h, img, "BGR");
      ASSERT_NE(out, nullptr);
      EXPECT_NE(gst_buffer_get_aero_features_meta(out), nullptr);
      gst_buffer_unref(out);
      if (i == 1) {  // 25: still too big for 240x135
        GstElement* e = gst_harness_find_element(h, "orbextract");
        g_object_set(e, "edge-threshold", 25, nullptr);
        gst_object_unref(e);
      }
    }
    for (std::string w; !(w = pop_error(h->element, GST_MESSAGE_WARNING)).empty();) texts.push_back(w);
    gst_harness_teardown(h);
  };
  std::vector<std::string> texts;
  warnings_for("orbextract backend=cpu", small, 4, texts);
  ASSERT_EQ(texts.size(), 2u);  // at 31, then at 25
  EXPECT_NE(texts[0].find("240x135 frames are small for edge-threshold=31"), std::string::npos) << texts[0];
  EXPECT_NE(texts[0].find("set edge-threshold=19"), std::string::npos) << texts[0];
  EXPECT_NE(texts[1].find("edge-threshold=25"), std::string::npos) << texts[1];
  EXPECT_NE(texts[1].find("set edge-threshold=19"), std::string::npos) << texts[1];
  texts.clear();
  warnings_for("orbextract backend=cpu edge-threshold=19", small, 1, texts);
  warnings_for("orbextract backend=cpu", large, 1, texts);
  EXPECT_TRUE(texts.empty()) << texts.front();
}

TEST(OrbExtract, RefusesUnsupportedCaps) {
  GstHarness* h = gst_harness_new("orbextract");
  gst_harness_set_src_caps_str(h, "video/x-raw,format=GRAY16_LE,width=64,height=64,framerate=30/1");
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, 64 * 64 * 2, nullptr);
  EXPECT_EQ(gst_harness_push(h, buf), GST_FLOW_NOT_NEGOTIATED);
  gst_harness_teardown(h);
}

// backend=cuda attaches the portable extractor's exact features with the
// descriptors also on the device; without a GPU it is a clear error at start.
TEST(OrbExtract, CudaBackendMatchesPortableOrFailsClearlyWithoutGpu) {
  if (!cuda_available()) {
    EXPECT_NE(start_error("orbextract", "backend", 2).find("CUDA"), std::string::npos);
    GTEST_SKIP() << "no CUDA device: checked the error only";
  }
  const cv::Mat img = texture(640, 480);
  GstHarness* h = gst_harness_new_parse("orbextract backend=cuda");
  gst_harness_set_src_caps_str(h, caps_string("GRAY8", 640, 480).c_str());
  GstBuffer* out = push_pull(h, img, "GRAY8");
  GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
  ASSERT_NE(m, nullptr);
  const Features ref = features_of(img, *make_portable_orb_extractor(OrbOptions{}));
  expect_same_features(ref, features_of(m), "orbextract backend=cuda");
  EXPECT_EQ(m->memory_type, GST_AERO_MEMORY_CUDA);
  EXPECT_NE(m->device_descriptors, nullptr);
  gst_buffer_unref(out);
  gst_harness_teardown(h);
}

// Frames in CUDA memory (cudaupload, from GStreamer's nvcodec plugin) are
// read on the device by backend=cuda and downloaded by GstCuda for
// backend=cpu: either way the features are those of system memory input.
GPU_TEST(OrbExtract, CudaMemoryInputGivesTheFeaturesOfSystemMemory) {
  GstElementFactory* upload = gst_element_factory_find("cudaupload");
  if (!upload) GTEST_SKIP() << "no cudaupload element (GStreamer's nvcodec plugin)";
  gst_object_unref(upload);
  const cv::Mat img = texture(637, 401);  // odd width: the device pitch differs from the width
  for (const char* backend : {"cuda", "cpu"}) {
    const Features ref = features_of(img, *(std::string(backend) == "cuda"
                                                ? make_portable_orb_extractor(OrbOptions{})
                                                : make_feature_extractor(OrbOptions{}, Backend::Cpu)));
    const std::string launch = std::string("cudaupload ! video/x-raw(memory:CUDAMemory) ! orbextract backend=") + backend;
    GstHarness* h = harness_with_bus(launch.c_str());
    gst_harness_set_src_caps_str(h, caps_string("NV12", 637, 401).c_str());
    GstBuffer* out = push_pull(h, img, "NV12");
    ASSERT_NE(out, nullptr) << backend;
    GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
    ASSERT_NE(m, nullptr) << backend;
    expect_same_features(ref, features_of(m), backend);
    EXPECT_EQ(m->memory_type, std::string(backend) == "cuda" ? GST_AERO_MEMORY_CUDA : GST_AERO_MEMORY_SYSTEM);
    // The CPU backend says that it downloads every frame; the CUDA one is silent.
    const std::string warning = pop_error(h->element, GST_MESSAGE_WARNING);
    EXPECT_EQ(warning.find("backend=cuda") != std::string::npos, std::string(backend) == "cpu") << warning;
    gst_buffer_unref(out);
    gst_harness_teardown(h);
  }
}

#ifdef AEROMOSAIC_HAVE_GSTCUDA
// An NV12 frame in CUDA memory of `ctx` (GstCuda 1.22 allocates no GRAY8)
// that its producer is still writing: `img`'s luma and grey chroma copied in
// on the context's default stream behind a kernel of `delay_ms` (where
// GStreamer 1.22's GstCuda elements write).
GstBuffer* cuda_frame_written_late(GstCudaContext* ctx, const cv::Mat& img, float delay_ms) {
  gst_cuda_memory_init_once();
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_NV12, img.cols, img.rows);
  GstAllocator* alloc = gst_allocator_find(GST_CUDA_MEMORY_TYPE_NAME);
  GstMemory* mem = gst_cuda_allocator_alloc(GST_CUDA_ALLOCATOR(alloc), ctx, &info);
  gst_object_unref(alloc);
  EXPECT_NE(mem, nullptr);
  const GstVideoInfo& layout = GST_CUDA_MEMORY_CAST(mem)->info;
  const std::size_t pitch = static_cast<std::size_t>(layout.stride[0]);
  const std::size_t chroma = static_cast<std::size_t>(layout.offset[1]);
  const std::size_t bytes = chroma + static_cast<std::size_t>(layout.stride[1]) * ((img.rows + 1) / 2);
  GstBuffer* buf = gst_buffer_new();
  gst_buffer_append_memory(buf, mem);
  gst_buffer_add_video_meta_full(buf, GST_VIDEO_FRAME_FLAG_NONE, GST_VIDEO_FORMAT_NV12, img.cols, img.rows, 2,
                                 const_cast<gsize*>(layout.offset), const_cast<gint*>(layout.stride));
  cv::Mat grey;
  cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  auto* staged = static_cast<std::uint8_t*>(cuda::pinned_alloc(bytes));
  std::memset(staged, 128, bytes);
  for (int r = 0; r < img.rows; ++r) std::memcpy(staged + r * pitch, grey.ptr(r), static_cast<std::size_t>(img.cols));
  GstMapInfo map;
  EXPECT_TRUE(gst_memory_map(mem, &map, static_cast<GstMapFlags>(GST_MAP_WRITE | GST_MAP_CUDA)));
  cuda::write_behind_a_long_kernel(map.data, staged, bytes, delay_ms, gst_cuda_context_get_handle(ctx));
  gst_memory_unmap(mem, &map);
  // The copy reads the staging memory until it has run: it goes with the buffer.
  gst_mini_object_set_qdata(GST_MINI_OBJECT(buf), g_quark_from_static_string("staged"), staged,
                            [](gpointer p) { cuda::pinned_free(p); });
  GST_BUFFER_PTS(buf) = 0;
  return buf;
}
#endif

// A frame in CUDA memory of a context of its own (not the extractor's) that
// its producer hands over while still writing it on that context's default
// stream, behind a 200 ms kernel: orbextract backend=cuda waits for it, and
// the features are those of the frame as written.
GPU_TEST(OrbExtract, ACudaFrameStillBeingWrittenIsReadOnceWritten) {
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  const cv::Mat img = texture(640, 480);
  const Features ref = features_of(img, *make_portable_orb_extractor(OrbOptions{}));
  GstCudaContext* ctx = gst_cuda_context_new(0);
  ASSERT_NE(ctx, nullptr);
  GstHarness* h = harness_with_bus("orbextract backend=cuda");
  gst_harness_set_src_caps_str(h, "video/x-raw(memory:CUDAMemory),format=NV12,width=640,height=480,framerate=30/1");
  ASSERT_EQ(gst_harness_push(h, cuda_frame_written_late(ctx, img, 200.0f)), GST_FLOW_OK);
  GstBuffer* out = gst_harness_pull(h);
  ASSERT_NE(out, nullptr);
  GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
  ASSERT_NE(m, nullptr);
  expect_same_features(ref, features_of(m), "written behind a long kernel");
  gst_buffer_unref(out);
  gst_harness_teardown(h);
  gst_object_unref(ctx);
#else
  GTEST_SKIP() << "a build without GstCuda";
#endif
}

// The same for mosaicstitch backend=cuda: the frame is drawn as written.
GPU_TEST(MosaicStitch, ACudaFrameStillBeingWrittenIsDrawnOnceWritten) {
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  const cv::Mat img = texture(640, 480);
  const std::string dir = temp_dir("late-cuda-frame");
  GstCudaContext* ctx = gst_cuda_context_new(0);
  ASSERT_NE(ctx, nullptr);
  GstHarness* h = harness_with_bus(
      ("orbextract backend=cuda ! hashmatch backend=cuda ! mosaicstitch backend=cuda location=" + dir + "/m.png").c_str());
  gst_harness_set_src_caps_str(h, "video/x-raw(memory:CUDAMemory),format=NV12,width=640,height=480,framerate=30/1");
  ASSERT_EQ(gst_harness_push(h, cuda_frame_written_late(ctx, img, 200.0f)), GST_FLOW_OK);
  EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
  gst_harness_teardown(h);
  gst_object_unref(ctx);
  const cv::Mat m = cv::imread(dir + "/m.png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(m.cols, 640);
  ASSERT_EQ(m.rows, 480);
  cv::Mat grey, drawn;
  cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  cv::cvtColor(m, drawn, cv::COLOR_BGRA2GRAY);
  // The frame's luma, converted by the caps' BT.601 studio range: a few
  // levels from the grey of full range, far from the memory before.
  cv::Mat expected;
  grey.convertTo(expected, CV_8U, 255.0 / 219.0, -16.0 * 255.0 / 219.0);
  EXPECT_LE(cv::norm(expected, drawn, cv::NORM_INF), 3.0) << "the frame as written, not the memory before";
  std::filesystem::remove_all(dir);
#else
  GTEST_SKIP() << "a build without GstCuda";
#endif
}

// A frame in system memory crosses to the device once: orbextract
// backend=cuda uploads it whole when mosaicstitch backend=cuda says (in its
// allocation answer) that it draws from that copy, and mosaicstitch draws
// from it. The mosaic is the one mosaicstitch draws from its own upload
// (here behind an identity that forwards no allocation query, so orbextract
// is never told and attaches nothing).
GPU_TEST(MosaicStitch, DrawsFromOrbextractsUploadOfTheFrame) {
  const std::string dir = temp_dir("one-upload");
  int with_copy[2] = {0, 0}, drawn_from_copy[2] = {0, 0};
  for (int shared = 0; shared < 2; ++shared) {
    const std::string launch = std::string("orbextract backend=cuda ! hashmatch backend=cuda ! ") +
                               (shared ? "" : "identity drop-allocation=true ! ") +
                               "mosaicstitch name=ms stitch-mode=all backend=cuda post-messages=true location=" + dir +
                               "/m" + std::to_string(shared) + ".png";
    GstHarness* h = harness_with_bus(launch.c_str());
    GstElement* ms = gst_bin_get_by_name(GST_BIN(h->element), "ms");
    ASSERT_NE(ms, nullptr);
    GstPad* pad = gst_element_get_static_pad(ms, "sink");
    gst_pad_add_probe(
        pad, GST_PAD_PROBE_TYPE_BUFFER,
        [](GstPad*, GstPadProbeInfo* info, gpointer counter) {
          const GType api = g_type_from_name("GstAeroDeviceFrameMetaAPI");
          if (api && gst_buffer_get_meta(GST_PAD_PROBE_INFO_BUFFER(info), api)) ++*static_cast<int*>(counter);
          return GST_PAD_PROBE_OK;
        },
        &with_copy[shared], nullptr);
    gst_object_unref(pad);
    gst_object_unref(ms);
    gst_harness_set_src_caps_str(h, caps_string("NV12", 640, 480).c_str());
    GstVideoInfo info;
    gst_video_info_set_format(&info, GST_VIDEO_FORMAT_NV12, 640, 480);
    for (int i = 0; i < 4; ++i)
      ASSERT_EQ(gst_harness_push(h, buffer_from(texture(640, 480, 100 + 60 * i, 100), &info)), GST_FLOW_OK);
    EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
    EXPECT_EQ(pop_error(h->element), "");
    // What mosaicstitch says it drew each frame from.
    GstBus* bus = gst_element_get_bus(h->element);
    while (GstMessage* m = gst_bus_pop_filtered(bus, GST_MESSAGE_ELEMENT)) {
      const GstStructure* st = gst_message_get_structure(m);
      gboolean copy = FALSE;
      if (gst_structure_has_name(st, "aeromosaic-stitch") && gst_structure_get_boolean(st, "from-device-copy", &copy) &&
          copy)
        ++drawn_from_copy[shared];
      gst_message_unref(m);
    }
    gst_object_unref(bus);
    gst_harness_teardown(h);
  }
  EXPECT_EQ(with_copy[1], 4) << "every frame came with orbextract's device copy";
  EXPECT_EQ(drawn_from_copy[1], 4) << "and was drawn from it";
  EXPECT_EQ(with_copy[0], 0) << "no copy where orbextract was not asked";
  EXPECT_EQ(drawn_from_copy[0], 0);
  const cv::Mat a = cv::imread(dir + "/m0.png", cv::IMREAD_UNCHANGED), b = cv::imread(dir + "/m1.png", cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(a.empty());
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << "the same mosaic from one upload as from two";
  std::filesystem::remove_all(dir);
}

// cudaupload asks its neighbours for a CUDA context: orbextract backend=cuda
// offers the extractor's own, so the frames arrive in memory the kernels
// read where it is (no copy between contexts).
GPU_TEST(OrbExtract, SharesItsCudaContextWithUpstream) {
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  GstElementFactory* upload = gst_element_factory_find("cudaupload");
  if (!upload) GTEST_SKIP() << "no cudaupload element (GStreamer's nvcodec plugin)";
  gst_object_unref(upload);
  const cv::Mat img = texture(640, 480);
  GstHarness* h = harness_with_bus("cudaupload ! video/x-raw(memory:CUDAMemory) ! orbextract backend=cuda");
  gst_harness_set_src_caps_str(h, caps_string("NV12", 640, 480).c_str());
  for (int i = 0; i < 2; ++i) {
    GstBuffer* out = push_pull(h, img, "NV12");
    ASSERT_NE(out, nullptr);
    GstMemory* mem = gst_buffer_peek_memory(out, 0);
    ASSERT_TRUE(gst_is_cuda_memory(mem));
    EXPECT_EQ(gst_cuda_context_get_handle(GST_CUDA_MEMORY_CAST(mem)->context), cuda_context().context);
    GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
    ASSERT_NE(m, nullptr);
    EXPECT_GT(m->n_features, 500u);
    gst_buffer_unref(out);
  }
  EXPECT_EQ(pop_error(h->element, GST_MESSAGE_ERROR), "");
  gst_harness_teardown(h);
#else
  GTEST_SKIP() << "a build without GstCuda";
#endif
}

// For the CUDA extractor, system memory upstream allocates after asking
// orbextract is page-locked (its upload a direct DMA); for the CPU one it is
// plain memory. Either way the features are those of the frame.
GPU_TEST(OrbExtract, CudaBackendOffersPinnedMemoryUpstream) {
  const cv::Mat img = texture(640, 480);
  cv::Mat gray;
  cv::cvtColor(img, gray, cv::COLOR_BGR2GRAY);
  for (const char* backend : {"cuda", "cpu"}) {
    const bool cuda = std::string(backend) == "cuda";
    const Features ref = features_of(img, *(cuda ? make_portable_orb_extractor(OrbOptions{})
                                                 : make_feature_extractor(OrbOptions{}, Backend::Cpu)));
    GstHarness* h = gst_harness_new_parse((std::string("orbextract backend=") + backend).c_str());
    gst_harness_set_src_caps_str(h, caps_string("GRAY8", 640, 480).c_str());
    GstBuffer* in = gst_harness_create_buffer(h, 640 * 480);
    GstMapInfo map;
    ASSERT_TRUE(gst_buffer_map(in, &map, GST_MAP_WRITE));
    EXPECT_EQ(cuda_is_pinned(map.data), cuda) << backend;
    for (int y = 0; y < 480; ++y) std::memcpy(map.data + y * 640, gray.ptr(y), 640);
    gst_buffer_unmap(in, &map);
    ASSERT_EQ(gst_harness_push(h, in), GST_FLOW_OK);
    GstBuffer* out = gst_harness_pull(h);
    ASSERT_NE(out, nullptr);
    GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
    ASSERT_NE(m, nullptr);
    expect_same_features(ref, features_of(m), backend);
    gst_buffer_unref(out);
    gst_harness_teardown(h);
  }
}

// The transforms of a short flight through `launch` (H_world and match count per frame).
std::vector<std::vector<double>> register_frames(const std::string& launch) {
  std::vector<std::vector<double>> results;
  GstHarness* h = gst_harness_new_parse(launch.c_str());
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  for (int i = 0; i < 6; ++i) {
    GstBuffer* out = push_pull(h, texture(640, 480, 100 + 25 * i, 100 + 9 * i), "BGR");
    GstAeroTransformMeta* t = gst_buffer_get_aero_transform_meta(out);
    EXPECT_NE(t, nullptr);
    if (!t) break;
    results.push_back(std::vector<double>(t->H_world, t->H_world + 9));
    results.back().push_back(t->n_matches);
    gst_buffer_unref(out);
  }
  gst_harness_teardown(h);
  return results;
}

// Descriptors handed over on the device (a queue between, so frames are in
// flight at once) register the frames exactly as the host copies do.
GPU_TEST(HashMatch, DeviceDescriptorsRegisterAsTheHostCopiesDo) {
  const auto device = register_frames("orbextract backend=cuda ! queue ! hashmatch backend=cuda");
  const auto host = register_frames("orbextract backend=cuda ! hashmatch backend=cpu");
  ASSERT_EQ(device.size(), 6u);
  EXPECT_EQ(device, host);
}

// n-threads splits the matching: every transform is one thread's.
TEST(HashMatch, NThreadsRegistersAsOneThreadDoes) {
  const auto one = register_frames("orbextract ! hashmatch");
  const auto many = register_frames("orbextract ! hashmatch n-threads=3");
  ASSERT_EQ(one.size(), 6u);
  EXPECT_GT(one.back().back(), 50) << "the frames were matched";
  EXPECT_EQ(many, one);
  GstElement* hm = gst_element_factory_make("hashmatch", nullptr);
  guint threads = 7;
  g_object_get(hm, "n-threads", &threads, nullptr);
  EXPECT_EQ(threads, 1u) << "one thread by default";
  gst_object_unref(hm);
}

TEST(Metas, SurviveQueueAndTee) {
  GstHarness* h = gst_harness_new_parse("orbextract ! queue ! tee ! queue ! hashmatch");
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  GstBuffer* out = push_pull(h, texture(640, 480), "BGR");
  ASSERT_NE(out, nullptr);
  EXPECT_NE(gst_buffer_get_aero_features_meta(out), nullptr);
  GstAeroTransformMeta* t = gst_buffer_get_aero_transform_meta(out);
  ASSERT_NE(t, nullptr);
  EXPECT_EQ(t->status, GST_AERO_TRANSFORM_NEW_SEGMENT);
  EXPECT_TRUE(t->is_keyframe);
  gst_buffer_unref(out);
  gst_harness_teardown(h);
}

// A stand-in for the device block's owner: counts its references.
struct CountedOwner {
  int refs = 1;
};
gpointer counted_ref(gpointer o) {
  ++static_cast<CountedOwner*>(o)->refs;
  return o;
}
void counted_unref(gpointer o) { --static_cast<CountedOwner*>(o)->refs; }

TEST(Metas, DeviceCopyIsSharedByBufferCopiesAndReleasedWithTheLast) {
  CountedOwner owner;
  int device_block = 0;  // any address: the meta never dereferences it
  GstBuffer* a = gst_buffer_new();
  GstAeroFeaturesMeta* m = gst_buffer_add_aero_features_meta(a, 7, 64, 48, 3, nullptr, nullptr);
  EXPECT_EQ(m->memory_type, GST_AERO_MEMORY_SYSTEM);
  gst_aero_features_meta_set_device_descriptors(m, &device_block, &owner, counted_ref, counted_unref);
  EXPECT_EQ(m->memory_type, GST_AERO_MEMORY_CUDA);
  GstBuffer* b = gst_buffer_copy(a);
  GstAeroFeaturesMeta* c = gst_buffer_get_aero_features_meta(b);
  ASSERT_NE(c, nullptr);
  EXPECT_EQ(c->memory_type, GST_AERO_MEMORY_CUDA);
  EXPECT_EQ(c->device_descriptors, &device_block);
  EXPECT_EQ(c->n_features, 3u);
  EXPECT_EQ(owner.refs, 2);
  gst_buffer_unref(a);
  EXPECT_EQ(owner.refs, 1);
  gst_buffer_unref(b);
  EXPECT_EQ(owner.refs, 0);
}

TEST(Metas, VideoScaleRescalesKeypointsAndTransforms) {
  GstHarness* h = gst_harness_new_parse("orbextract ! hashmatch ! videoscale ! capsfilter caps=video/x-raw,width=320,height=240");
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  const cv::Mat a = texture(640, 480), b = texture(640, 480, 130, 110);
  GstBuffer* first = push_pull(h, a, "BGR");
  gst_buffer_unref(first);
  GstBuffer* out = push_pull(h, b, "BGR");
  GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
  ASSERT_NE(m, nullptr) << "size-tagged metas are rescaled, not dropped, by videoscale";
  EXPECT_EQ(m->width, 320u);
  EXPECT_EQ(m->height, 240u);
  for (guint i = 0; i < m->n_features; ++i) ASSERT_LT(m->keypoints[i].x, 320.f);
  GstAeroTransformMeta* t = gst_buffer_get_aero_transform_meta(out);
  ASSERT_NE(t, nullptr);
  ASSERT_EQ(t->status, GST_AERO_TRANSFORM_OK);
  // b is a shifted by (30, 10) px: in half-size pixels the shift halves.
  EXPECT_NEAR(t->H_world[2], 15.0, 0.5);
  EXPECT_NEAR(t->H_world[5], 5.0, 0.5);
  gst_buffer_unref(out);
  gst_harness_teardown(h);
}

// How many metas of `api` a buffer carries.
int count_metas(GstBuffer* buf, GType api) {
  gpointer state = nullptr;
  int n = 0;
  while (gst_buffer_iterate_meta_filtered(buf, &state, api)) ++n;
  return n;
}

// A homography with every entry set, perspective terms included.
constexpr gdouble kHomography[9] = {0.98, -0.17, 30.0, 0.19, 1.02, -12.0, 2e-5, -3e-5, 1.0};

// A 640x360 BGR frame carrying both metas with known values, pushed through
// `launch` (a scaler and the caps it scales to): the buffer that comes out.
GstBuffer* scaled_frame_with_metas(const char* launch) {
  GstHarness* h = gst_harness_new_parse(launch);
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 360).c_str());
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, 640, 360);
  GstBuffer* in = buffer_from(texture(640, 360), &info);
  const GstAeroKeypoint kp[2] = {{100.f, 50.f, 31.f, 90.f, 0.5f, 0}, {600.f, 300.f, 62.f, 10.f, 0.25f, 2}};
  const guint8 desc[2 * GST_AERO_DESCRIPTOR_BYTES] = {1, 2, 3};
  gst_buffer_add_aero_features_meta(in, 4, 640, 360, 2, kp, desc);
  GstAeroTransformMeta* t = gst_buffer_add_aero_transform_meta(in);
  t->frame_id = 4;
  t->status = GST_AERO_TRANSFORM_OK;
  t->width = 640;
  t->height = 360;
  std::memcpy(t->H_ref, kHomography, sizeof kHomography);
  std::memcpy(t->H_world, kHomography, sizeof kHomography);
  EXPECT_EQ(gst_harness_push(h, in), GST_FLOW_OK);
  GstBuffer* out = gst_harness_pull(h);
  gst_harness_teardown(h);
  return out;
}

// S H S^-1 for S = diag(sx, sy, 1), entry by entry.
void expect_scaled_homography(const gdouble* h, double sx, double sy) {
  const double expected[9] = {kHomography[0],      kHomography[1] * sx / sy, kHomography[2] * sx,
                              kHomography[3] * sy / sx, kHomography[4],      kHomography[5] * sy,
                              kHomography[6] / sx, kHomography[7] / sy,      kHomography[8]};
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(h[i], expected[i], 1e-12 * std::abs(expected[i])) << "entry " << i;
}

// Same display aspect ratio, half the size: every coordinate halves, and
// exactly one meta of each kind comes out.
TEST(Metas, AspectPreservingScaleIsExactAndKeepsOneOfEach) {
  GstBuffer* out = scaled_frame_with_metas("videoscale ! capsfilter caps=video/x-raw,width=320,height=180");
  ASSERT_NE(out, nullptr);
  EXPECT_EQ(count_metas(out, GST_AERO_FEATURES_META_API_TYPE), 1);
  EXPECT_EQ(count_metas(out, GST_AERO_TRANSFORM_META_API_TYPE), 1);
  const GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
  ASSERT_NE(m, nullptr);
  EXPECT_EQ(m->frame_id, 4u);
  EXPECT_EQ(m->width, 320u);
  EXPECT_EQ(m->height, 180u);
  ASSERT_EQ(m->n_features, 2u);
  EXPECT_EQ(m->keypoints[0].x, 50.f);
  EXPECT_EQ(m->keypoints[0].y, 25.f);
  EXPECT_EQ(m->keypoints[0].size, 15.5f);
  EXPECT_EQ(m->keypoints[0].angle, 90.f);
  EXPECT_EQ(m->keypoints[1].x, 300.f);
  EXPECT_EQ(m->keypoints[1].y, 150.f);
  EXPECT_EQ(m->keypoints[1].size, 31.f);
  EXPECT_EQ(m->keypoints[1].octave, 2);
  EXPECT_EQ(m->descriptors[2], 3);
  const GstAeroTransformMeta* t = gst_buffer_get_aero_transform_meta(out);
  ASSERT_NE(t, nullptr);
  EXPECT_EQ(t->width, 320u);
  EXPECT_EQ(t->height, 180u);
  const gdouble half[9] = {0.98, -0.17, 15.0, 0.19, 1.02, -6.0, 4e-5, -6e-5, 1.0};
  for (int i = 0; i < 9; ++i) {
    EXPECT_DOUBLE_EQ(t->H_world[i], half[i]) << "entry " << i;
    EXPECT_DOUBLE_EQ(t->H_ref[i], half[i]) << "entry " << i;
  }
  gst_buffer_unref(out);
}

// 640x360 to 640x640 with the pixel aspect ratio left free: videoscale keeps
// the picture's shape with 16:9 pixels, no borders. Each axis scales on its
// own, and a keypoint's size by the one rule, the geometric mean.
TEST(Metas, AnamorphicScaleKeepsThemWithOneSizeRule) {
  GstBuffer* out = scaled_frame_with_metas("videoscale ! capsfilter caps=video/x-raw,width=640,height=640");
  ASSERT_NE(out, nullptr);
  const double sy = 640.0 / 360.0;
  const GstAeroFeaturesMeta* m = gst_buffer_get_aero_features_meta(out);
  ASSERT_NE(m, nullptr) << "the display aspect ratio did not change: kept";
  EXPECT_EQ(count_metas(out, GST_AERO_FEATURES_META_API_TYPE), 1);
  EXPECT_EQ(m->height, 640u);
  ASSERT_EQ(m->n_features, 2u);
  EXPECT_EQ(m->keypoints[0].x, 100.f);
  EXPECT_FLOAT_EQ(m->keypoints[0].y, static_cast<float>(50.0 * sy));
  EXPECT_FLOAT_EQ(m->keypoints[0].size, 31.f * 4.f / 3.f) << "sqrt(sx * sy) = 4/3";
  EXPECT_FLOAT_EQ(gst_aero_keypoint_scale_size(31.0, 1.0, sy), 31.f * 4.f / 3.f);
  const GstAeroTransformMeta* t = gst_buffer_get_aero_transform_meta(out);
  ASSERT_NE(t, nullptr);
  EXPECT_EQ(count_metas(out, GST_AERO_TRANSFORM_META_API_TYPE), 1);
  expect_scaled_homography(t->H_world, 1.0, sy);
  expect_scaled_homography(t->H_ref, 1.0, sy);
  gst_buffer_unref(out);
}

// 640x360 to 640x640 square pixels: videoscale letterboxes by default
// (add-borders), and stretches with add-borders=false, and a meta's
// transform cannot tell which. The metas are dropped, not wrong.
TEST(Metas, AspectChangingScaleDropsThem) {
  for (const char* launch : {"videoscale ! capsfilter caps=video/x-raw,width=640,height=640,pixel-aspect-ratio=1/1",
                             "videoscale add-borders=false ! "
                             "capsfilter caps=video/x-raw,width=640,height=640,pixel-aspect-ratio=1/1",
                             "videoconvertscale ! capsfilter caps=video/x-raw,width=640,height=360,pixel-aspect-ratio=2/1"}) {
    GstBuffer* out = scaled_frame_with_metas(launch);
    ASSERT_NE(out, nullptr) << launch;
    EXPECT_EQ(count_metas(out, GST_AERO_FEATURES_META_API_TYPE), 0) << launch;
    EXPECT_EQ(count_metas(out, GST_AERO_TRANSFORM_META_API_TYPE), 0) << launch;
    gst_buffer_unref(out);
  }
}

// Counts the criticals of the meta library (no log domain: a
// g_return_val_if_fail) while it is alive: the newest handler of a domain
// takes its messages, and removing it gives them back to the one before.
class CriticalCounter {
 public:
  CriticalCounter() : id_(g_log_set_handler(nullptr, G_LOG_LEVEL_CRITICAL, count, &n_)) {}
  ~CriticalCounter() { g_log_remove_handler(nullptr, id_); }
  int count() const { return n_; }

 private:
  static void count(const gchar*, GLogLevelFlags, const gchar*, gpointer n) { ++*static_cast<int*>(n); }
  int n_ = 0;
  guint id_;
};

// A transform into a buffer that is not writable adds nothing and says so
// (FALSE), for a copy and for a scale, rather than writing through NULL.
TEST(Metas, TransformIntoUnwritableBufferFailsCleanly) {
  GstBuffer* src = gst_buffer_new();
  gst_buffer_add_aero_features_meta(src, 1, 640, 360, 2, nullptr, nullptr);
  GstAeroTransformMeta* tm = gst_buffer_add_aero_transform_meta(src);
  tm->width = 640;
  tm->height = 360;
  GstBuffer* dest = gst_buffer_new();
  gst_buffer_ref(dest);  // two references: not writable
  GstVideoInfo in, out;
  gst_video_info_set_format(&in, GST_VIDEO_FORMAT_BGR, 640, 360);
  gst_video_info_set_format(&out, GST_VIDEO_FORMAT_BGR, 320, 180);
  GstVideoMetaTransform scale = {&in, &out};
  GstMetaTransformCopy copy = {FALSE, 0, static_cast<gsize>(-1)};
  const GQuark scale_quark = gst_video_meta_transform_scale_get_quark();
  const GQuark copy_quark = g_quark_from_static_string("gst-copy");
  for (const GType api : {GST_AERO_FEATURES_META_API_TYPE, GST_AERO_TRANSFORM_META_API_TYPE}) {
    GstMeta* meta = gst_buffer_get_meta(src, api);
    ASSERT_NE(meta, nullptr);
    CriticalCounter criticals;
    EXPECT_FALSE(meta->info->transform_func(dest, meta, src, scale_quark, &scale)) << g_type_name(api);
    EXPECT_FALSE(meta->info->transform_func(dest, meta, src, copy_quark, &copy)) << g_type_name(api);
    EXPECT_EQ(criticals.count(), 0) << "refused by a check of its own, not a g_return_if_fail (gone under G_DISABLE_CHECKS)";
  }
  EXPECT_EQ(gst_buffer_get_n_meta(dest, GST_AERO_FEATURES_META_API_TYPE), 0u);
  EXPECT_EQ(gst_buffer_get_n_meta(dest, GST_AERO_TRANSFORM_META_API_TYPE), 0u);
  gst_buffer_unref(dest);
  gst_buffer_unref(dest);
  gst_buffer_unref(src);
}

// The getters are functions the library exports (bindings call them), not
// macros; the array accessors bindings use give the struct's arrays.
TEST(Metas, GettersAreExportedFunctions) {
  GstAeroFeaturesMeta* (*get_features)(GstBuffer*) = &gst_buffer_get_aero_features_meta;
  GstAeroTransformMeta* (*get_transform)(GstBuffer*) = &gst_buffer_get_aero_transform_meta;
  GstBuffer* buf = gst_buffer_new();
  EXPECT_EQ(get_features(buf), nullptr);
  EXPECT_EQ(get_transform(buf), nullptr);
  GstAeroFeaturesMeta* f = gst_buffer_add_aero_features_meta(buf, 0, 8, 8, 3, nullptr, nullptr);
  GstAeroTransformMeta* t = gst_buffer_add_aero_transform_meta(buf);
  EXPECT_EQ(get_features(buf), f);
  EXPECT_EQ(get_transform(buf), t);
  guint n_keypoints = 0;
  gsize n_bytes = 0;
  EXPECT_EQ(gst_aero_features_meta_get_keypoints(f, &n_keypoints), f->keypoints);
  EXPECT_EQ(n_keypoints, 3u);
  EXPECT_EQ(gst_aero_features_meta_get_descriptors(f, &n_bytes), f->descriptors);
  EXPECT_EQ(n_bytes, 3u * GST_AERO_DESCRIPTOR_BYTES);
  gst_buffer_unref(buf);
}

// backend=cuda registers frames exactly as the CPU does; without a GPU it is
// a clear error at start.
TEST(HashMatch, CudaBackendMatchesCpuOrFailsClearlyWithoutGpu) {
  if (!cuda_available()) {
    EXPECT_NE(start_error("hashmatch", "backend", 2).find("CUDA"), std::string::npos);
    GTEST_SKIP() << "no CUDA device: checked the error only";
  }
  const auto cpu = register_frames("orbextract backend=cpu ! hashmatch backend=cpu");
  ASSERT_EQ(cpu.size(), 6u);
  EXPECT_EQ(register_frames("orbextract backend=cpu ! hashmatch backend=cuda"), cpu);
}

TEST(HashMatch, FrameWithoutFeaturesIsAnErrorNamingOrbextract) {
  GstHarness* h = harness_with_bus("hashmatch");
  gst_harness_set_src_caps_str(h, caps_string("BGR", 64, 64).c_str());
  EXPECT_EQ(gst_harness_push(h, gst_buffer_new_allocate(nullptr, 64 * 64 * 3, nullptr)), GST_FLOW_ERROR);
  const std::string error = pop_error(h->element);
  EXPECT_NE(error.find("orbextract"), std::string::npos);
  EXPECT_NE(error.find("aspect ratio"), std::string::npos) << "names the scaler that drops features";
  gst_harness_teardown(h);
}

TEST(HashMatch, UnwritableTrajectoryIsAnErrorAtStart) {
  EXPECT_NE(start_error("hashmatch", "trajectory-location", "/nonexistent-dir/t.jsonl").find("trajectory"),
            std::string::npos);
}

TEST(HashMatch, PostsOneMessagePerFrame) {
  GstHarness* h = harness_with_bus("orbextract ! hashmatch post-messages=true");
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  gst_buffer_unref(push_pull(h, texture(640, 480), "BGR"));
  gst_buffer_unref(push_pull(h, texture(640, 480, 120, 100), "BGR"));
  GstBus* bus = gst_element_get_bus(h->element);
  int n = 0;
  while (GstMessage* m = gst_bus_pop_filtered(bus, GST_MESSAGE_ELEMENT)) {
    const GstStructure* s = gst_message_get_structure(m);
    if (gst_structure_has_name(s, "aeromosaic-transform")) {
      ++n;
      const GValue* H = gst_structure_get_value(s, "H_world");
      ASSERT_NE(H, nullptr);
      EXPECT_EQ(gst_value_array_get_size(H), 9u);
      if (n == 2) {
        EXPECT_STREQ(gst_structure_get_string(s, "status"), "ok");
        EXPECT_NEAR(g_value_get_double(gst_value_array_get_value(H, 2)), 20.0, 0.5);
      }
    }
    gst_message_unref(m);
  }
  gst_object_unref(bus);
  EXPECT_EQ(n, 2);
  gst_harness_teardown(h);
}

TEST(MosaicStitch, FrameWithoutTransformIsAnError) {
  GstHarness* h = harness_with_bus("mosaicstitch");
  gst_harness_set_src_caps_str(h, caps_string("BGR", 64, 64).c_str());
  EXPECT_EQ(gst_harness_push(h, gst_buffer_new_allocate(nullptr, 64 * 64 * 3, nullptr)), GST_FLOW_ERROR);
  const std::string error = pop_error(h->element);
  EXPECT_NE(error.find("hashmatch"), std::string::npos);
  EXPECT_NE(error.find("aspect ratio"), std::string::npos) << "names the scaler that drops transforms";
  gst_harness_teardown(h);
}

TEST(MosaicStitch, UnwritableLocationIsAnErrorAtStart) {
  EXPECT_NE(start_error("mosaicstitch", "location", "/nonexistent-dir/m.png").find("m.png"), std::string::npos);
}

TEST(MosaicStitch, PreviewPerKeyframeAndMosaicWrittenAtEos) {
  const std::string dir = temp_dir("eos");
  const std::string loc = dir + "/m.png";
  const std::string launch = "orbextract ! hashmatch ! mosaicstitch location=" + loc;
  GstHarness* h = gst_harness_new_parse(launch.c_str());
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  gst_harness_set_sink_caps_str(h, "video/x-raw,format=BGRx,width=320,height=200");
  // Frame 0 is a keyframe: one preview. Frame 1 overlaps it heavily: no preview.
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, 640, 480);
  EXPECT_EQ(gst_harness_push(h, buffer_from(texture(640, 480), &info)), GST_FLOW_OK);
  EXPECT_EQ(gst_harness_push(h, buffer_from(texture(640, 480, 104, 100), &info)), GST_FLOW_OK);
  EXPECT_EQ(gst_harness_buffers_received(h), 1u);
  GstBuffer* preview = gst_harness_pull(h);
  EXPECT_EQ(gst_buffer_get_size(preview), 320u * 200u * 4u);
  gst_buffer_unref(preview);
  EXPECT_FALSE(std::filesystem::exists(loc)) << "written at EOS, not before";
  EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
  const cv::Mat m = cv::imread(loc, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(m.empty());
  EXPECT_EQ(m.cols, 640);
  EXPECT_EQ(m.rows, 480);
  EXPECT_TRUE(std::filesystem::exists(loc + ".json"));
  gst_harness_teardown(h);
  std::filesystem::remove_all(dir);
}

// Stills that overlap only their neighbour: hashmatch makes the last
// registered frame a keyframe when the reference fails, after that frame's
// own record said it was none. With stitch-mode=keyframes mosaicstitch holds
// that frame and stitches it once a later frame names it as its reference:
// every reference is in the mosaic, so there is no gap between keyframes.
TEST(MosaicStitch, KeyframesModeStitchesFramesMadeKeyframesLater) {
  const std::string dir = temp_dir("promoted");
  GstHarness* h = harness_with_bus(("orbextract max-features=1500 ! hashmatch post-messages=true ! mosaicstitch "
                                    "post-messages=true location=" + dir + "/m.png").c_str());
  const int w = 640, hh = 360;
  gst_harness_set_src_caps_str(h, caps_string("BGR", w, hh).c_str());
  gst_harness_set_sink_caps_str(h, "video/x-raw,format=BGRx,width=320,height=200");
  FlightOptions fo;
  fo.path = FlightPath::Lawnmower;
  fo.frames = 30;
  fo.width = w;
  fo.height = hh;
  fo.step = 0.38;
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, w, hh);
  cv::Mat frame;
  guint previews = 0;
  for (const Eigen::Matrix3d& H : plan_flight(fo, terrain().cols, terrain().rows)) {
    render_frame(terrain(), H, w, hh, frame);
    ASSERT_EQ(gst_harness_push(h, buffer_from(frame, &info)), GST_FLOW_OK);
    while (GstBuffer* b = gst_harness_try_pull(h)) {
      ++previews;
      gst_buffer_unref(b);
    }
  }
  EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
  std::set<gint64> keyframes, refs, stitched;
  GstBus* bus = gst_element_get_bus(h->element);
  while (GstMessage* m = gst_bus_pop_filtered(bus, GST_MESSAGE_ELEMENT)) {
    const GstStructure* s = gst_message_get_structure(m);
    guint64 frame_id = 0;
    if (gst_structure_has_name(s, "aeromosaic-transform") && gst_structure_get_uint64(s, "frame", &frame_id) &&
        std::string(gst_structure_get_string(s, "status")) != "lost") {
      gboolean keyframe = FALSE;
      gint64 ref = -1;
      gst_structure_get_boolean(s, "keyframe", &keyframe);
      gst_structure_get_int64(s, "ref", &ref);
      if (keyframe) keyframes.insert(static_cast<gint64>(frame_id));
      if (ref != static_cast<gint64>(frame_id)) refs.insert(ref);
    } else if (gst_structure_has_name(s, "aeromosaic-stitch") && gst_structure_get_uint64(s, "frame", &frame_id)) {
      stitched.insert(static_cast<gint64>(frame_id));
    }
    gst_message_unref(m);
  }
  gst_object_unref(bus);
  gst_harness_teardown(h);
  std::size_t promoted = 0;
  for (gint64 r : refs) {
    EXPECT_EQ(stitched.count(r), 1u) << "frame " << r << " is a reference but not in the mosaic";
    promoted += keyframes.count(r) == 0;
  }
  EXPECT_GT(promoted, 0u) << "no frame was made a keyframe later: the flight does not test this";
  for (gint64 k : keyframes) EXPECT_EQ(stitched.count(k), 1u) << "keyframe " << k;
  EXPECT_EQ(stitched.size(), keyframes.size() + promoted) << "stitched: the keyframes and the promoted frames";
  // One preview per buffer that drew: a frame naming a promoted frame draws
  // both in one.
  EXPECT_GE(previews, keyframes.size());
  EXPECT_LE(previews, stitched.size());
  const Json side = read_json_file(dir + "/m.png.json");
  EXPECT_EQ(side.at("frames_stitched"), stitched.size());
  std::filesystem::remove_all(dir);
}

// blend=nadir with exposure-compensation: frames whose exposure jumps by up
// to 20 % get their gains back (the first frame's exposure over theirs),
// each under its frame id in the sidecar.
TEST(MosaicStitch, NadirSeamsWithExposureCompensationWriteEachFramesGain) {
  const std::string dir = temp_dir("nadir");
  GstHarness* h = gst_harness_new_parse(("orbextract max-features=1500 ! hashmatch ! mosaicstitch stitch-mode=all "
                                         "blend=nadir exposure-compensation=true location=" + dir + "/m.png").c_str());
  const int w = 640, hh = 360;
  gst_harness_set_src_caps_str(h, caps_string("BGR", w, hh).c_str());
  gst_harness_set_sink_caps_str(h, "video/x-raw,format=BGRx,width=320,height=200");
  FlightOptions fo;
  fo.path = FlightPath::Line;
  fo.frames = 12;
  fo.width = w;
  fo.height = hh;
  fo.step = 0.2;
  Degradation d;
  d.exposure_jitter = 0.2;
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, w, hh);
  cv::Mat frame;
  int i = 0;
  for (const Eigen::Matrix3d& H : plan_flight(fo, terrain().cols, terrain().rows)) {
    render_frame(terrain(), H, w, hh, frame);
    degrade(frame, d, i++, fo.frames);
    ASSERT_EQ(gst_harness_push(h, buffer_from(frame, &info)), GST_FLOW_OK);
    while (GstBuffer* b = gst_harness_try_pull(h)) gst_buffer_unref(b);
  }
  EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
  gst_harness_teardown(h);
  const Json side = read_json_file(dir + "/m.png.json");
  EXPECT_EQ(side.at("blend"), "nadir");
  ASSERT_EQ(side.at("gains").size(), side.at("frames_stitched").get<std::size_t>());
  const double first = exposure_gain(d, side.at("gains")[0].at("frame").get<int>(), fo.frames);
  for (const Json& g : side.at("gains")) {
    const double expect = first / exposure_gain(d, g.at("frame").get<int>(), fo.frames);
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(g.at("gain")[c].get<double>() / expect, 1.0, 0.03) << g.at("frame");
  }
  std::filesystem::remove_all(dir);
}

// The preview of one keyframe in each output format: the same picture, each
// channel where the format puts it, alpha opaque everywhere.
TEST(MosaicStitch, PreviewIsTheSamePictureInEveryOutputFormat) {
  const std::string dir = temp_dir("formats");
  const cv::Mat frame = texture(320, 240);
  cv::Mat want;  // the BGR preview, the reference
  for (const char* format : {"BGR", "RGB", "BGRx", "RGBx", "BGRA", "RGBA"}) {
    SCOPED_TRACE(format);
    const std::string launch = "orbextract ! hashmatch ! mosaicstitch location=" + dir + "/m.png";
    GstHarness* h = gst_harness_new_parse(launch.c_str());
    gst_harness_set_src_caps_str(h, caps_string("BGR", frame.cols, frame.rows).c_str());
    gst_harness_set_sink_caps_str(h, (std::string("video/x-raw,format=") + format + ",width=200,height=180").c_str());
    GstBuffer* preview = push_pull(h, frame, "BGR");
    ASSERT_NE(preview, nullptr);
    GstVideoInfo info;
    gst_video_info_set_format(&info, gst_video_format_from_string(format), 200, 180);
    GstVideoFrame vf;
    ASSERT_TRUE(gst_video_frame_map(&vf, &info, preview, GST_MAP_READ));
    const GstVideoFormatInfo* fi = info.finfo;
    const int ps = GST_VIDEO_FRAME_COMP_PSTRIDE(&vf, 0);
    cv::Mat bgr(180, 200, CV_8UC3);
    int transparent = 0;
    for (int y = 0; y < 180; ++y) {
      const guint8* row = static_cast<const guint8*>(GST_VIDEO_FRAME_PLANE_DATA(&vf, 0)) + y * GST_VIDEO_FRAME_PLANE_STRIDE(&vf, 0);
      for (int x = 0; x < 200; ++x) {
        const guint8* px = row + x * ps;
        bgr.at<cv::Vec3b>(y, x) = {px[GST_VIDEO_FORMAT_INFO_POFFSET(fi, GST_VIDEO_COMP_B)],
                                   px[GST_VIDEO_FORMAT_INFO_POFFSET(fi, GST_VIDEO_COMP_G)],
                                   px[GST_VIDEO_FORMAT_INFO_POFFSET(fi, GST_VIDEO_COMP_R)]};
        if (ps == 4) transparent += px[6 - GST_VIDEO_FORMAT_INFO_POFFSET(fi, GST_VIDEO_COMP_R) -
                                       GST_VIDEO_FORMAT_INFO_POFFSET(fi, GST_VIDEO_COMP_G) -
                                       GST_VIDEO_FORMAT_INFO_POFFSET(fi, GST_VIDEO_COMP_B)] != 255;
      }
    }
    gst_video_frame_unmap(&vf);
    gst_buffer_unref(preview);
    gst_harness_teardown(h);
    EXPECT_EQ(transparent, 0);
    if (want.empty()) {
      want = bgr;
      // The frame fills the preview's width, centred: mostly drawn, not black.
      EXPECT_GT(cv::countNonZero(want.reshape(1)), 200 * 150);
    } else {
      EXPECT_EQ(cv::norm(bgr, want, cv::NORM_INF), 0.0);
    }
  }
  std::filesystem::remove_all(dir);
}

// Nothing stitched is lost when the pipeline stops without EOS (an upstream
// error, NULL from an application).
TEST(MosaicStitch, MosaicWrittenWhenStoppedWithoutEos) {
  const std::string dir = temp_dir("noeos");
  const std::string loc = dir + "/m.png";
  const std::string launch = "orbextract ! hashmatch ! mosaicstitch location=" + loc;
  GstHarness* h = gst_harness_new_parse(launch.c_str());
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, 640, 480);
  EXPECT_EQ(gst_harness_push(h, buffer_from(texture(640, 480), &info)), GST_FLOW_OK);
  gst_harness_teardown(h);  // to NULL, no EOS
  EXPECT_FALSE(cv::imread(loc, cv::IMREAD_UNCHANGED).empty());
  EXPECT_TRUE(std::filesystem::exists(loc + ".json"));
  std::filesystem::remove_all(dir);
}

// What the element posted about writing: the progress messages (type and
// text, in order) and the first error's text.
struct Posted {
  std::vector<std::pair<GstProgressType, std::string>> progress;
  std::string error;
};

Posted pop_posted(GstElement* element) {
  Posted out;
  GstBus* bus = gst_element_get_bus(element);
  while (GstMessage* m = gst_bus_pop_filtered(bus, static_cast<GstMessageType>(GST_MESSAGE_PROGRESS | GST_MESSAGE_ERROR))) {
    if (GST_MESSAGE_TYPE(m) == GST_MESSAGE_PROGRESS) {
      GstProgressType type;
      gchar* code = nullptr;
      gchar* text = nullptr;
      gst_message_parse_progress(m, &type, &code, &text);
      EXPECT_STREQ(code, "write");
      out.progress.emplace_back(type, text ? text : "");
      g_free(code);
      g_free(text);
    } else if (out.error.empty()) {
      GError* err = nullptr;
      gst_message_parse_error(m, &err, nullptr);
      out.error = err ? err->message : "";
      g_clear_error(&err);
    }
    gst_message_unref(m);
  }
  gst_object_unref(bus);
  return out;
}

// Writing the mosaic is announced, with its size and file, and confirmed:
// gst-launch-1.0 prints both, so a long write is not taken for a hang.
TEST(MosaicStitch, WritingTheMosaicIsAnnouncedAndConfirmed) {
  const std::string dir = temp_dir("progress");
  const std::string loc = dir + "/m.png";
  GstHarness* h = harness_with_bus(("orbextract ! hashmatch ! mosaicstitch location=" + loc).c_str());
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, 640, 480);
  EXPECT_EQ(gst_harness_push(h, buffer_from(texture(640, 480), &info)), GST_FLOW_OK);
  EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
  const auto progress = pop_posted(h->element).progress;
  ASSERT_EQ(progress.size(), 2u);
  EXPECT_EQ(progress[0].first, GST_PROGRESS_TYPE_START);
  EXPECT_EQ(progress[0].second, "Writing the 640 x 480 mosaic of 1 frame to \"" + loc + "\"");
  EXPECT_EQ(progress[1].first, GST_PROGRESS_TYPE_COMPLETE);
  EXPECT_EQ(progress[1].second.rfind("Wrote \"" + loc + "\" in ", 0), 0u) << progress[1].second;
  EXPECT_FALSE(cv::imread(loc, cv::IMREAD_UNCHANGED).empty());
  gst_element_set_state(h->element, GST_STATE_NULL);  // nothing new since EOS: no second write
  EXPECT_TRUE(pop_posted(h->element).progress.empty());
  gst_harness_teardown(h);
  std::filesystem::remove_all(dir);
}

// A location that fails when the mosaic is written (the disk full, the
// folder gone since the start) loses nothing: the mosaic and its sidecar
// go to $TMPDIR under their name and the process id, and the error names
// that file; where that fails too, the error says both.
TEST(MosaicStitch, AMosaicThatCannotBeWrittenGoesToTheTemporaryFolder) {
  const char* old = g_getenv("TMPDIR");
  const std::string saved = old ? old : "";
  const std::string rescue_dir = temp_dir("rescue");
  const std::string rescued = rescue_dir + "/m-" + std::to_string(::getpid()) + ".png";
  for (const bool rescue_works : {true, false}) {
    const std::string dir = temp_dir("gone");  // before TMPDIR changes: gtest's folder follows it
    g_setenv("TMPDIR", rescue_works ? rescue_dir.c_str() : "/nonexistent-dir", TRUE);
    const std::string launch = "orbextract ! hashmatch ! mosaicstitch location=" + dir + "/m.png";
    GstHarness* h = harness_with_bus(launch.c_str());
    gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
    GstVideoInfo info;
    gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, 640, 480);
    EXPECT_EQ(gst_harness_push(h, buffer_from(texture(640, 480), &info)), GST_FLOW_OK);
    std::filesystem::remove_all(dir);  // after the start's check
    EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos())) << "EOS goes on, whatever the write did";
    bool eos_reached = false;
    while (GstEvent* e = gst_harness_try_pull_event(h)) {
      eos_reached |= GST_EVENT_TYPE(e) == GST_EVENT_EOS;
      gst_event_unref(e);
    }
    EXPECT_TRUE(eos_reached) << "downstream waits for EOS";
    const Posted posted = pop_posted(h->element);
    const std::string& error = posted.error;
    EXPECT_NE(error.find(dir + "/m.png"), std::string::npos) << error;
    ASSERT_EQ(posted.progress.size(), 2u);
    EXPECT_EQ(posted.progress[0].first, GST_PROGRESS_TYPE_START);
    EXPECT_EQ(posted.progress[1].first, GST_PROGRESS_TYPE_ERROR);
    if (rescue_works) {
      EXPECT_NE(error.find("written to \"" + rescued + "\" instead"), std::string::npos) << error;
      const cv::Mat image = cv::imread(rescued, cv::IMREAD_UNCHANGED);
      EXPECT_EQ(image.cols, 640);
      EXPECT_EQ(image.rows, 480);
      EXPECT_TRUE(std::filesystem::exists(rescued + ".json"));
    } else {
      EXPECT_NE(error.find("nor to \"/nonexistent-dir/m-"), std::string::npos) << error;
    }
    gst_harness_teardown(h);
  }
  if (old) g_setenv("TMPDIR", saved.c_str(), TRUE);
  else g_unsetenv("TMPDIR");
  std::filesystem::remove_all(rescue_dir);
}

// The mosaic file and the last preview of a short flight stitched on `backend`.
struct Stitched {
  cv::Mat image, preview;
};

// Six frames of BGR 640x480 flight pushed through `launch_head` (which ends
// in mosaicstitch; its location is set to `dir`/m.png, its preview caps to
// BGRx 320x200), each frame made by `frame` from its picture and the tight
// frame's layout; the mosaic and the last preview.
Stitched stitch_frames(const std::string& launch_head, const std::string& dir,
                       const std::function<GstBuffer*(const cv::Mat&, const GstVideoInfo&)>& frame) {
  const std::string loc = dir + "/m.png";
  GstHarness* h = gst_harness_new_parse((launch_head + " location=" + loc).c_str());
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  gst_harness_set_sink_caps_str(h, "video/x-raw,format=BGRx,width=320,height=200");
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, 640, 480);
  Stitched out;
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(gst_harness_push(h, frame(texture(640, 480, 100 + 45 * i, 100 + 17 * i), info)), GST_FLOW_OK)
        << "frame " << i;
    while (GstBuffer* b = gst_harness_try_pull(h)) {
      EXPECT_EQ(gst_buffer_get_size(b), 320u * 200u * 4u);
      GstMapInfo map;
      EXPECT_TRUE(gst_buffer_map(b, &map, GST_MAP_READ));
      out.preview = cv::Mat(200, 320, CV_8UC4, map.data).clone();
      gst_buffer_unmap(b, &map);
      gst_buffer_unref(b);
    }
  }
  EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
  out.image = cv::imread(loc, cv::IMREAD_UNCHANGED);
  gst_harness_teardown(h);
  std::filesystem::remove_all(dir);
  return out;
}

// The flight as `format` frames (videoconvert from BGR before the elements),
// with `upstream` between the conversion and orbextract, and orbextract's
// backend `extract`.
Stitched stitch_flight(const std::string& backend, const std::string& format = "BGR",
                       const std::string& upstream = "", const std::string& extract = "auto") {
  return stitch_frames("videoconvert ! video/x-raw,format=" + format + " ! " + upstream + "orbextract backend=" +
                           extract + " ! hashmatch ! mosaicstitch stitch-mode=all backend=" + backend,
                       temp_dir("stitch-" + backend + "-" + format),
                       [](const cv::Mat& bgr, const GstVideoInfo& info) { return buffer_from(bgr, &info); });
}

// `got` is `want`'s mosaic and preview, bit for bit (`want` drew a mosaic).
void expect_same_stitch(const Stitched& got, const Stitched& want) {
  ASSERT_FALSE(want.image.empty());
  ASSERT_EQ(got.image.size(), want.image.size());
  EXPECT_EQ(cv::norm(got.image, want.image, cv::NORM_INF), 0.0);
  ASSERT_FALSE(got.preview.empty());
  EXPECT_EQ(cv::norm(got.preview, want.preview, cv::NORM_INF), 0.0);
}

// backend=cuda draws the mosaic of backend=cpu, file and preview, from BGR
// (a grey level apart where an interpolation rounds differently) and from
// GRAY8, NV12 and I420, which the device converts sample by sample where
// the CPU path takes videoconvert's BGR (GStreamer 1.22 maps studio-range
// luma a little short and interpolates chroma: a few levels apart, bounded
// at 4 on average); without a GPU it is a clear error at start.
TEST(MosaicStitch, CudaBackendDrawsTheCpuMosaicOrFailsClearlyWithoutGpu) {
  if (!cuda_available()) {
    EXPECT_NE(start_error("mosaicstitch", "backend", 2).find("CUDA"), std::string::npos);
    GTEST_SKIP() << "no CUDA device: checked the error only";
  }
  for (const std::string format : {"BGR", "GRAY8", "NV12", "I420"}) {
    SCOPED_TRACE(format);
    const Stitched cpu = stitch_flight("cpu", format), gpu = stitch_flight("cuda", format);
    ASSERT_FALSE(cpu.image.empty());
    ASSERT_EQ(gpu.image.size(), cpu.image.size());
    ASSERT_EQ(gpu.image.type(), CV_8UC4);
    std::size_t both = 0, one = 0;
    double sum = 0;
    for (int y = 0; y < cpu.image.rows; ++y)
      for (int x = 0; x < cpu.image.cols; ++x) {
        const cv::Vec4b p = cpu.image.at<cv::Vec4b>(y, x), q = gpu.image.at<cv::Vec4b>(y, x);
        if ((p[3] != 0) != (q[3] != 0)) ++one;
        if (!p[3] || !q[3]) continue;
        ++both;
        for (int c = 0; c < 3; ++c) sum += std::abs(int(p[c]) - int(q[c]));
      }
    ASSERT_GT(both, 0u);
    const bool yuv = format == "NV12" || format == "I420";
    const double mean = sum / double(3 * both);
    ASSERT_FALSE(gpu.preview.empty());
    const double preview = cv::norm(cpu.preview, gpu.preview, cv::NORM_L1) / double(cpu.preview.total() * 4);
    std::printf("[ mosaicstitch %s ] mean difference %.3f, preview %.3f\n", format.c_str(), mean, preview);
    EXPECT_LT(double(one) / double(cpu.image.total()), 0.0005);
    EXPECT_LT(mean, yuv ? 4.0 : 0.05);
    EXPECT_LT(preview, yuv ? 6.0 : 3.0);
  }
}

// Frames in CUDA memory (cudaupload) draw the mosaic of the same frames in
// system memory, bit for bit: read on the device by backend=cuda, whether
// cudaupload shares the CUDA extractor's context or has its own (the CPU
// extractor shares none, so the frame is copied between contexts), and
// downloaded for backend=cpu.
GPU_TEST(MosaicStitch, CudaMemoryInputDrawsTheMosaicOfSystemMemory) {
  GstElementFactory* upload = gst_element_factory_find("cudaupload");
  if (!upload) GTEST_SKIP() << "no cudaupload (GStreamer's nvcodec plugin)";
  gst_object_unref(upload);
  struct Case {
    const char *extract, *stitch;
  };
  for (const std::string format : {"NV12", "I420"})
    for (const Case c : {Case{"cuda", "cuda"}, Case{"cpu", "cuda"}, Case{"cuda", "cpu"}}) {
      SCOPED_TRACE(format + " orbextract backend=" + c.extract + " mosaicstitch backend=" + c.stitch);
      const Stitched system = stitch_flight(c.stitch, format, "", c.extract);
      const Stitched device =
          stitch_flight(c.stitch, format, "cudaupload ! video/x-raw(memory:CUDAMemory) ! ", c.extract);
      ASSERT_NO_FATAL_FAILURE(expect_same_stitch(device, system));
    }
}

// Frames whose rows are padded past the width (a decoder's or a camera's
// pitch, said by a video meta; CUDA memory is pitched the same way) are
// stitched as tight ones: the same mosaic and preview, bit for bit. The
// preview's size is its caps', whatever the input buffer's size.
TEST(MosaicStitch, PaddedFramesDrawTheMosaicOfTightOnes) {
  auto stitch = [](int pad) {
    SCOPED_TRACE("pad " + std::to_string(pad));
    return stitch_frames("orbextract ! hashmatch ! mosaicstitch stitch-mode=all", temp_dir("padded-" + std::to_string(pad)),
                         [pad](const cv::Mat& bgr, GstVideoInfo info) {
                           info.stride[0] += pad;
                           info.size = std::size_t(info.stride[0]) * std::size_t(info.height);
                           GstBuffer* b = buffer_from(bgr, &info);
                           gst_buffer_add_video_meta_full(b, GST_VIDEO_FRAME_FLAG_NONE, GST_VIDEO_FORMAT_BGR,
                                                          info.width, info.height, 1, info.offset, info.stride);
                           return b;
                         });
  };
  const Stitched tight = stitch(0), padded = stitch(64);
  ASSERT_FALSE(padded.image.empty());
  ASSERT_NO_FATAL_FAILURE(expect_same_stitch(padded, tight));
}

// A device canvas has upstream allocate page-locked frames (uploaded by
// direct DMA); a host canvas plain memory.
GPU_TEST(MosaicStitch, CudaBackendOffersPinnedMemoryUpstream) {
  for (const char* backend : {"cuda", "cpu"}) {
    GstHarness* h = gst_harness_new_parse((std::string("mosaicstitch backend=") + backend).c_str());
    gst_harness_set_src_caps_str(h, caps_string("BGR", 320, 240).c_str());
    GstBuffer* in = gst_harness_create_buffer(h, 320 * 240 * 3);
    GstMapInfo map;
    ASSERT_TRUE(gst_buffer_map(in, &map, GST_MAP_READ));
    EXPECT_EQ(cuda_is_pinned(map.data), std::string(backend) == "cuda") << backend;
    gst_buffer_unmap(in, &map);
    gst_buffer_unref(in);
    gst_harness_teardown(h);
  }
}

// The frame held for a later promotion is one buffer more than upstream
// would otherwise keep: the allocation answer asks its pool for it.
TEST(MosaicStitch, AsksUpstreamPoolsForTheFrameItHolds) {
  GstHarness* h = gst_harness_new_parse("mosaicstitch backend=cpu");
  gst_harness_set_src_caps_str(h, caps_string("BGR", 320, 240).c_str());
  GstCaps* caps = gst_caps_from_string(caps_string("BGR", 320, 240).c_str());
  GstQuery* q = gst_query_new_allocation(caps, TRUE);
  ASSERT_TRUE(gst_pad_peer_query(h->srcpad, q));
  ASSERT_GE(gst_query_get_n_allocation_pools(q), 1u);
  guint size = 0, min = 0, max = 0;
  gst_query_parse_nth_allocation_pool(q, 0, nullptr, &size, &min, &max);
  EXPECT_EQ(size, 320u * 240u * 3u);
  EXPECT_GE(min, 1u);
  EXPECT_EQ(max, 0u) << "no cap on the pool";
  gst_query_unref(q);
  gst_caps_unref(caps);
  gst_harness_teardown(h);
}

// The preview comes only for stitched frames (keyframes, by default): its
// caps say a variable rate (framerate=0/1), not the input's 30/1 that most
// frames never get. Upstream may send padded frames: the allocation answer
// says the element reads a video meta's strides.
TEST(MosaicStitch, PreviewCapsSayAVariableRateAndTheSinkTakesVideoMeta) {
  GstHarness* h = gst_harness_new_parse("orbextract ! hashmatch ! mosaicstitch backend=cpu");
  gst_harness_set_src_caps_str(h, caps_string("BGR", 640, 480).c_str());
  GstBuffer* out = push_pull(h, texture(640, 480), "BGR");
  ASSERT_NE(out, nullptr);
  gst_buffer_unref(out);
  GstCaps* preview = gst_pad_get_current_caps(h->sinkpad);
  ASSERT_NE(preview, nullptr);
  gint num = -1, den = -1;
  EXPECT_TRUE(gst_structure_get_fraction(gst_caps_get_structure(preview, 0), "framerate", &num, &den));
  EXPECT_EQ(num, 0);
  EXPECT_EQ(den, 1);
  gst_caps_unref(preview);
  gst_harness_teardown(h);

  // The preview's rate is its own: a source upstream still picks its usual
  // rate (30/1 for videotestsrc), not 0/1, which would make it send one still.
  GstElement* p = gst_parse_launch("videotestsrc name=src num-buffers=1 ! mosaicstitch ! fakesink", nullptr);
  ASSERT_NE(p, nullptr);
  ASSERT_NE(gst_element_set_state(p, GST_STATE_PAUSED), GST_STATE_CHANGE_FAILURE);
  gst_element_get_state(p, nullptr, nullptr, 10 * GST_SECOND);
  GstElement* src = gst_bin_get_by_name(GST_BIN(p), "src");
  GstPad* pad = gst_element_get_static_pad(src, "src");
  GstCaps* upstream = gst_pad_get_current_caps(pad);
  ASSERT_NE(upstream, nullptr);
  EXPECT_TRUE(gst_structure_get_fraction(gst_caps_get_structure(upstream, 0), "framerate", &num, &den));
  EXPECT_EQ(num, 30);
  EXPECT_EQ(den, 1);
  gst_caps_unref(upstream);
  gst_object_unref(pad);
  gst_object_unref(src);
  gst_element_set_state(p, GST_STATE_NULL);
  gst_object_unref(p);

  GstHarness* s = gst_harness_new_parse("mosaicstitch backend=cpu");
  gst_harness_set_src_caps_str(s, caps_string("BGR", 320, 240).c_str());
  GstCaps* caps = gst_caps_from_string(caps_string("BGR", 320, 240).c_str());
  GstQuery* q = gst_query_new_allocation(caps, TRUE);
  ASSERT_TRUE(gst_pad_peer_query(s->srcpad, q));
  EXPECT_TRUE(gst_query_find_allocation_meta(q, GST_VIDEO_META_API_TYPE, nullptr));
  gst_query_unref(q);
  gst_caps_unref(caps);
  gst_harness_teardown(s);
}

// What a stop without EOS posts about the write (in PAUSED to READY, before
// the change completes): an application that sets READY before NULL reads
// it, the error naming where the mosaic went, ahead of mosaicstitch's own
// state change to READY.
TEST(MosaicStitch, AWriteAtStopThatFailsIsAnErrorTheApplicationReads) {
  const char* old = g_getenv("TMPDIR");
  const std::string saved = old ? old : "";
  const std::string rescue_dir = temp_dir("stop-rescue");
  const std::string dir = temp_dir("stop-gone");
  g_setenv("TMPDIR", rescue_dir.c_str(), TRUE);
  const std::string launch = "appsrc name=src format=time caps=" + caps_string("BGR", 640, 480) +
                             " ! orbextract ! hashmatch ! mosaicstitch name=ms location=" + dir +
                             "/m.png ! appsink name=out sync=false";
  GstElement* p = gst_parse_launch(launch.c_str(), nullptr);
  ASSERT_NE(p, nullptr);
  GstElement* src = gst_bin_get_by_name(GST_BIN(p), "src");
  GstElement* sink = gst_bin_get_by_name(GST_BIN(p), "out");
  ASSERT_NE(gst_element_set_state(p, GST_STATE_PLAYING), GST_STATE_CHANGE_FAILURE);
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_BGR, 640, 480);
  GstBuffer* b = buffer_from(texture(640, 480), &info);
  ASSERT_EQ(gst_app_src_push_buffer(GST_APP_SRC(src), b), GST_FLOW_OK);
  GstSample* preview = gst_app_sink_try_pull_sample(GST_APP_SINK(sink), 30 * GST_SECOND);
  ASSERT_NE(preview, nullptr) << "the frame was stitched";
  gst_sample_unref(preview);
  std::filesystem::remove_all(dir);  // after the start's check
  GstBus* bus = gst_element_get_bus(p);
  gst_bus_set_flushing(bus, TRUE);  // what came before the stop is not this test's
  gst_bus_set_flushing(bus, FALSE);
  EXPECT_EQ(gst_element_set_state(p, GST_STATE_READY), GST_STATE_CHANGE_SUCCESS);
  std::string error;
  bool ms_ready = false, error_first = false;
  while (GstMessage* m = gst_bus_pop(bus)) {
    if (GST_MESSAGE_TYPE(m) == GST_MESSAGE_ERROR && error.empty()) {
      GError* err = nullptr;
      gst_message_parse_error(m, &err, nullptr);
      error = err ? err->message : "";
      error_first = !ms_ready;
      g_clear_error(&err);
    } else if (GST_MESSAGE_TYPE(m) == GST_MESSAGE_STATE_CHANGED && g_str_equal(GST_MESSAGE_SRC_NAME(m), "ms")) {
      GstState from, to;
      gst_message_parse_state_changed(m, &from, &to, nullptr);
      ms_ready |= to == GST_STATE_READY;
    }
    gst_message_unref(m);
  }
  const std::string rescued = rescue_dir + "/m-" + std::to_string(::getpid()) + ".png";
  EXPECT_NE(error.find("written to \"" + rescued + "\" instead"), std::string::npos) << error;
  EXPECT_TRUE(error_first) << "posted before mosaicstitch reached READY";
  EXPECT_TRUE(std::filesystem::exists(rescued));
  gst_element_set_state(p, GST_STATE_NULL);
  gst_object_unref(bus);
  gst_object_unref(sink);
  gst_object_unref(src);
  gst_object_unref(p);
  if (old) g_setenv("TMPDIR", saved.c_str(), TRUE);
  else g_unsetenv("TMPDIR");
  std::filesystem::remove_all(rescue_dir);
}

TEST(MosaicStitch, EosWithoutFramesWarnsAndWritesNothing) {
  const std::string dir = temp_dir("empty");
  const std::string loc = dir + "/m.png";
  const std::string launch = "mosaicstitch location=" + loc;
  GstHarness* h = harness_with_bus(launch.c_str());
  gst_harness_set_src_caps_str(h, caps_string("BGR", 64, 64).c_str());
  EXPECT_TRUE(gst_harness_push_event(h, gst_event_new_eos()));
  EXPECT_NE(pop_error(h->element, GST_MESSAGE_WARNING).find("No frame"), std::string::npos);
  gst_harness_teardown(h);
  EXPECT_FALSE(std::filesystem::exists(loc));
  std::filesystem::remove_all(dir);
}

// The whole product: a rendered flight (2 degree tilt wobble, sensor noise,
// JPEG) through the documented launch line, the trajectory checked against
// the ground truth: the suite's fast accuracy check.
TEST(Pipeline, RenderedFlightFromJpegSequenceMatchesTruth) {
  const std::string dir = temp_dir("flight");
  FlightOptions fo;
  fo.path = FlightPath::Lawnmower;
  fo.frames = 48;
  fo.width = 800;
  fo.height = 450;
  fo.step = 0.06;
  fo.tilt_deg = 2.0;
  const auto truth = plan_flight(fo, terrain().cols, terrain().rows);
  Degradation noise;
  noise.noise_sigma = 3.0;
  cv::Mat frame;
  char name[64];
  for (std::size_t i = 0; i < truth.size(); ++i) {
    render_frame(terrain(), truth[i], fo.width, fo.height, frame);
    degrade(frame, noise, static_cast<int>(i), fo.frames);
    std::snprintf(name, sizeof name, "/frame_%05zu.jpg", i);
    cv::imwrite(dir + name, frame, {cv::IMWRITE_JPEG_QUALITY, 92});
  }
  const std::string launch = "multifilesrc location=" + dir +
                             "/frame_%05d.jpg caps=image/jpeg,framerate=30/1 ! jpegdec ! videoconvert ! orbextract ! "
                             "hashmatch trajectory-location=" + dir + "/t.jsonl ! mosaicstitch location=" + dir +
                             "/m.png ! fakesink";
  GError* err = nullptr;
  GstElement* p = gst_parse_launch(launch.c_str(), &err);
  ASSERT_NE(p, nullptr) << (err ? err->message : "");
  ASSERT_NE(gst_element_set_state(p, GST_STATE_PLAYING), GST_STATE_CHANGE_FAILURE);
  GstBus* bus = gst_element_get_bus(p);
  GstMessage* msg = gst_bus_timed_pop_filtered(bus, 120 * GST_SECOND,
                                               static_cast<GstMessageType>(GST_MESSAGE_EOS | GST_MESSAGE_ERROR));
  ASSERT_NE(msg, nullptr) << "timed out";
  EXPECT_EQ(GST_MESSAGE_TYPE(msg), GST_MESSAGE_EOS) << pop_error(p);
  gst_message_unref(msg);
  gst_object_unref(bus);
  gst_element_set_state(p, GST_STATE_NULL);
  gst_object_unref(p);

  const auto records = read_trajectory(dir + "/t.jsonl");
  ASSERT_EQ(records.size(), truth.size());
  for (const TrajectoryRecord& r : records) ASSERT_NE(r.status, FrameStatus::Lost) << "frame " << r.frame;
  // The fast accuracy check: local registration and global drift bounds.
  const AccuracyReport acc = evaluate(records, truth, fo.width, fo.height);
  std::printf("[ accuracy ] %s\n", to_json(acc).c_str());
  EXPECT_EQ(acc.segments, 1);
  EXPECT_DOUBLE_EQ(acc.registered_fraction, 1.0);
  EXPECT_LT(acc.local_p95, 1.5) << "px";
  // A short straight leg with no earlier keyframes to anchor to: the bound
  // is looser than the 1 % that long flights with turns hold
  // (Tracker.LongLawnmowerFlightDriftsUnderOnePercent, docs/benchmarks.md).
  EXPECT_LT(acc.drift_max, 30.0) << "px";
  EXPECT_LT(acc.drift_final_percent, 3.0);
  const cv::Mat m = cv::imread(dir + "/m.png", cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(m.empty());
  EXPECT_GT(m.cols, fo.width);
  EXPECT_LT(m.cols * double(m.rows), 40.0 * fo.width * fo.height) << "a sane size";
  std::filesystem::remove_all(dir);
}

// gst-inspect-1.0 shows each property's blurb on one line: one sentence,
// units and ranges where they apply; the details are in docs/elements.md.
TEST(Inspect, EveryPropertyBlurbIsOneShortSentence) {
  for (const char* factory : {"orbextract", "hashmatch", "mosaicstitch"}) {
    GstElement* e = gst_element_factory_make(factory, nullptr);
    ASSERT_NE(e, nullptr) << factory;
    guint n = 0;
    GParamSpec** specs = g_object_class_list_properties(G_OBJECT_GET_CLASS(e), &n);
    for (guint i = 0; i < n; ++i) {
      if (specs[i]->owner_type != G_OBJECT_TYPE(e)) continue;  // GstObject's and GstBaseTransform's own
      const std::string name = g_param_spec_get_name(specs[i]);
      const char* blurb = g_param_spec_get_blurb(specs[i]);
      ASSERT_NE(blurb, nullptr) << factory << " " << name;
      const std::string b = blurb;
      EXPECT_FALSE(b.empty()) << factory << " " << name;
      EXPECT_LE(b.size(), 120u) << factory << " " << name << ": " << b;
      EXPECT_EQ(b.find(';'), std::string::npos) << factory << " " << name << ": " << b;
      EXPECT_EQ(b.find(". "), std::string::npos) << factory << " " << name << ": " << b;
    }
    g_free(specs);
    gst_object_unref(e);
  }
}

// A GLib critical (here a g_return_if_fail on a null element, and one
// raised by an element's own GStreamer call) or warning fails the test that
// raised it (tests/gst/main.cpp).
void set_unknown_property() {
  GstElement* e = gst_element_factory_make("fakesink", nullptr);
  g_object_set(e, "no-such-property", 1, nullptr);
  gst_object_unref(e);
}

void bad_video_info() { gst_video_info_from_caps(nullptr, nullptr); }

TEST(Check, GLibCriticalsAndWarningsFailTheTest) {
  EXPECT_NONFATAL_FAILURE(gst_element_set_state(nullptr, GST_STATE_NULL), "GST_IS_ELEMENT");
  EXPECT_NONFATAL_FAILURE(set_unknown_property(), "no-such-property");
  // A library's own domain (GStreamer-Video), one of gst-check's: a failed
  // test, not the end of the binary.
  EXPECT_NONFATAL_FAILURE(bad_video_info(), "GStreamer-Video");
}

}  // namespace
}  // namespace aeromosaic
