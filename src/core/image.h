// Plain image and descriptor views shared by every stage of the engine.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace aeromosaic {

// A borrowed 8-bit single-channel image: `stride` is the real row pitch in
// bytes, which may exceed `width` (GStreamer planes are padded).
struct GrayView {
  const std::uint8_t* data = nullptr;
  int width = 0;
  int height = 0;
  std::size_t stride = 0;
};

// Bytes in one ORB descriptor (256 bits).
inline constexpr int kDescriptorBytes = 32;
// 64-bit words in one descriptor.
inline constexpr int kDescriptorWords = 4;

// A borrowed block of `count` descriptors, each 4 consecutive 64-bit words.
// `device`, when set, is the same block in CUDA device memory: the CUDA
// matcher reads it there instead of uploading `words`; CPU code ignores it.
struct DescriptorView {
  const std::uint64_t* words = nullptr;
  std::size_t count = 0;
  const std::uint64_t* device = nullptr;

  const std::uint64_t* operator[](std::size_t i) const { return words + i * kDescriptorWords; }
  const std::uint8_t* bytes() const { return reinterpret_cast<const std::uint8_t*>(words); }
};

}  // namespace aeromosaic
