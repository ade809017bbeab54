// The CUDA extractor's features against the portable extractor's, whose
// stages it runs: the same keypoints (the angle to 1e-3 degrees: the
// device's atan2f may differ from the host's in its last bit), and the same
// descriptors but for a pattern point on a rounding boundary of the angle.
// For engine and element tests alike.
#pragma once

#include <cstdio>

#include <gtest/gtest.h>

#include "features/orb.h"

namespace aeromosaic {

inline void expect_same_features(const Features& cpu, const Features& gpu, const char* what) {
  ASSERT_EQ(cpu.size(), gpu.size()) << what;
  ASSERT_GT(cpu.size(), 0u) << what;
  std::size_t identical = 0, bits = 0;
  for (std::size_t i = 0; i < cpu.size(); ++i) {
    const Keypoint &a = cpu.keypoints[i], &b = gpu.keypoints[i];
    ASSERT_EQ(a.x, b.x) << what << " keypoint " << i;
    ASSERT_EQ(a.y, b.y) << what << " keypoint " << i;
    ASSERT_EQ(a.octave, b.octave) << what << " keypoint " << i;
    ASSERT_EQ(a.size, b.size) << what << " keypoint " << i;
    ASSERT_EQ(a.response, b.response) << what << " keypoint " << i;
    ASSERT_NEAR(a.angle, b.angle, 1e-3) << what << " keypoint " << i;
    int d = 0;
    for (int w = 0; w < kDescriptorWords; ++w)
      d += __builtin_popcountll(cpu.descriptor_words[i * kDescriptorWords + w] ^ gpu.descriptor_words[i * kDescriptorWords + w]);
    identical += d == 0;
    bits += static_cast<std::size_t>(d);
  }
  std::printf("[ %s ] %zu keypoints, %zu descriptors identical\n", what, cpu.size(), identical);
  EXPECT_GE(double(identical), 0.99 * double(cpu.size())) << what;
  EXPECT_LT(double(bits) / double(cpu.size() * 256), 1e-3) << what;
}

}  // namespace aeromosaic
