// The element tests' main: GStreamer set up as gst-check sets it up for its
// own tests, and a GLib critical or warning (a g_return_if_fail that caught
// a bad argument, a bad property) fails the test that raised it, as it
// would fail a gst-check test.
// GoogleTest first: gstcheck.h defines macros (fail, ...) that would
// rewrite the C++ library's headers.
#include <gtest/gtest.h>
// clang-format off
#include <gst/check/gstcheck.h>
// clang-format on

namespace {

void fail_the_test(const gchar* domain, GLogLevelFlags level, const gchar* message, gpointer) {
  ADD_FAILURE() << ((level & G_LOG_LEVEL_CRITICAL) ? "GLib critical" : "GLib warning") << " in "
                << (domain ? domain : "the application") << ": " << message;
}

// The log domains gst_check_init of GStreamer 1.22 gives its handler
// (libgstcheck's own list): that handler reports through libcheck, which a
// GoogleTest binary does not run, and would end the whole binary at the
// first critical. Each reports here instead, and so does any other domain
// through the default handler.
constexpr const char* kCheckDomains[] = {
    "GStreamer", "GLib", "GLib-GObject", "GLib-GIO", "GStreamer-Check", "GStreamer-AdaptiveDemux",
    "GStreamer-Allocators", "GStreamer-App", "GStreamer-Audio", "GStreamer-AudioBad", "GStreamer-Base",
    "GStreamer-BaseCameraBinSrc", "GStreamer-CodecParsers", "GStreamer-Codecs", "GStreamer-Controller",
    "GStreamer-Cuda", "GStreamer-D3D11", "GStreamer-FFT", "GStreamer-GL", "GStreamer-InsertBin", "GStreamer-ISOFF",
    "GStreamer-MpegTS", "GStreamer-Net", "GStreamer-OpenCV", "GStreamer-PBUtils", "GStreamer-Photography",
    "GStreamer-Play", "GStreamer-Player", "GStreamer-RIFF", "GStreamer-RTP", "GStreamer-RTSP",
    "GStreamer-RTSP-Server", "GStreamer-SCTP", "GStreamer-SDP", "GStreamer-Tag", "GStreamer-Transcoder",
    "GStreamer-UriDownloader", "GStreamer-VA", "GStreamer-Video", "GStreamer-Vulkan", "GStreamer-Wayland",
    "GStreamer-WebRTC", "GStreamer-WinRT"};

void fail_on_criticals() {
  const auto levels = static_cast<GLogLevelFlags>(G_LOG_LEVEL_CRITICAL | G_LOG_LEVEL_WARNING);
  g_log_set_handler(nullptr, levels, fail_the_test, nullptr);
  for (const char* domain : kCheckDomains) g_log_set_handler(domain, levels, fail_the_test, nullptr);
  g_log_set_default_handler(
      [](const gchar* domain, GLogLevelFlags level, const gchar* message, gpointer data) {
        if (level & (G_LOG_LEVEL_CRITICAL | G_LOG_LEVEL_WARNING)) fail_the_test(domain, level, message, data);
        else g_log_default_handler(domain, level, message, data);
      },
      nullptr);
}

}  // namespace

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);  // takes its own options out of argv first
  gst_check_init(&argc, &argv);
  fail_on_criticals();
  return RUN_ALL_TESTS();
}
