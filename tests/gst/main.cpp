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

}  // namespace

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);  // takes its own options out of argv first
  gst_check_init(&argc, &argv);
  // gst_check_init's own handlers report through libcheck, which a
  // GoogleTest binary does not run: the same domains report here instead.
  const auto levels = static_cast<GLogLevelFlags>(G_LOG_LEVEL_CRITICAL | G_LOG_LEVEL_WARNING);
  for (const char* domain : {static_cast<const char*>(nullptr), "GStreamer", "GLib", "GLib-GObject", "GLib-GIO"})
    g_log_set_handler(domain, levels, fail_the_test, nullptr);
  return RUN_ALL_TESTS();
}
