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

// How a frame's samples are laid out. Bgr: one plane of 3 bytes a pixel;
// Gray: one plane of luma; Nv12: luma, then interleaved Cb Cr at half
// resolution each way; I420: luma, Cb and Cr planes at half resolution.
enum class FrameLayout : std::uint8_t { Bgr, Gray, Nv12, I420 };

// The Y'CbCr to R'G'B' matrix of a YUV frame: the luma weights of red and
// blue (BT.601: 0.299, 0.114; BT.709: 0.2126, 0.0722) and whether the
// samples use the full 0-255 range or the studio range (luma 16-235,
// chroma 16-240).
struct YuvMatrix {
  float kr = 0.299f, kb = 0.114f;
  bool full_range = false;
};

// A frame to stitch: `plane[i]` with `pitch[i]` bytes a row, as `layout`
// says (unused planes null), in host memory, or in CUDA device memory where
// `on_device` (of the CUDA context `device_context`, a CUcontext; null for
// the runtime's own).
struct FrameView {
  FrameLayout layout = FrameLayout::Bgr;
  const std::uint8_t* plane[3] = {nullptr, nullptr, nullptr};
  std::size_t pitch[3] = {0, 0, 0};
  int width = 0, height = 0;
  YuvMatrix yuv;
  bool on_device = false;
  const void* device_context = nullptr;
};

inline FrameView bgr_frame(const std::uint8_t* data, std::size_t pitch, int width, int height) {
  FrameView f;
  f.plane[0] = data;
  f.pitch[0] = pitch;
  f.width = width;
  f.height = height;
  return f;
}

// The planes of a layout, and plane i's size in bytes a row and rows.
inline int frame_planes(FrameLayout layout) {
  return layout == FrameLayout::I420 ? 3 : layout == FrameLayout::Nv12 ? 2 : 1;
}
inline void frame_plane_size(FrameLayout layout, int width, int height, int i, std::size_t& row_bytes, int& rows) {
  const int cw = (width + 1) / 2, chh = (height + 1) / 2;
  if (i == 0) {
    row_bytes = std::size_t(width) * (layout == FrameLayout::Bgr ? 3 : 1);
    rows = height;
  } else {
    row_bytes = std::size_t(cw) * (layout == FrameLayout::Nv12 ? 2 : 1);
    rows = chh;
  }
}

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
