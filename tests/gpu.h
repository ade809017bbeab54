// Tests that need a CUDA device, and so can only skip on a machine without
// one, are declared here and nowhere else: GPU_TEST instead of TEST, and
// SKIP_WITHOUT_GPU() for the GPU cases of a parameterised suite. The skip
// says why, so a run without a device lists exactly these as skipped
// (pipelines/gpu/gpu-run.sh runs them on a GPU host).
#pragma once

#include <gtest/gtest.h>

#include "core/backend.h"

#define SKIP_WITHOUT_GPU()                         \
  if (!::aeromosaic::cuda_available())             \
  GTEST_SKIP() << "needs a CUDA device, and none is usable: " << ::aeromosaic::cuda_unavailable_reason()

// TEST(suite, name) whose body runs only where a CUDA device is usable.
#define GPU_TEST(suite, name)       \
  void suite##_##name##_on_gpu();   \
  TEST(suite, name) {               \
    SKIP_WITHOUT_GPU();             \
    suite##_##name##_on_gpu();      \
  }                                 \
  void suite##_##name##_on_gpu()
