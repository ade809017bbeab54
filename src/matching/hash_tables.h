// The seed paper's hash tables (section 4): M tables, table t keyed by the
// t-th byte (8-bit slice) of the 256-bit descriptor. Flat arrays only: per
// table a 256-bin key histogram, its exclusive prefix sum (257 offsets) and
// one index array sorted by key, so the bucket of key k in table t is
// indices[t * N + offsets[t * 257 + k]] .. indices[t * N + offsets[t * 257 + k + 1] - 1].
// The CUDA kernels build and read exactly this layout.
#pragma once

#include <cstdint>
#include <vector>

#include "core/image.h"

namespace aeromosaic {

class HashTables {
 public:
  static constexpr int kMaxTables = kDescriptorBytes;  // 32 slices of 8 bits
  static constexpr int kKeys = 256;
  static constexpr int kOffsets = kKeys + 1;

  // The key of descriptor `d` in table `t`: its t-th byte.
  static int key(const std::uint64_t* d, int t) {
    return static_cast<int>((d[t >> 3] >> ((t & 7) * 8)) & 0xffu);
  }

  // Builds the tables over `descriptors` (histogram, prefix sum, scatter).
  // Within a bucket entries keep ascending descriptor index. Storage is reused.
  void build(DescriptorView descriptors, int n_tables);

  int n_tables() const { return n_tables_; }
  std::size_t size() const { return n_; }
  const std::uint32_t* histogram(int t) const { return histogram_.data() + static_cast<std::size_t>(t) * kKeys; }
  const std::uint32_t* offsets(int t) const { return offsets_.data() + static_cast<std::size_t>(t) * kOffsets; }
  // A pointer, never a reference into an empty vector (n_ may be 0).
  const std::uint32_t* indices(int t) const { return indices_.data() + static_cast<std::size_t>(t) * n_; }

 private:
  int n_tables_ = 0;
  std::size_t n_ = 0;
  std::vector<std::uint32_t> histogram_;  // n_tables x 256
  std::vector<std::uint32_t> offsets_;    // n_tables x 257
  std::vector<std::uint32_t> indices_;    // n_tables x N
  std::vector<std::uint32_t> cursor_;     // scatter cursors, 256
};

}  // namespace aeromosaic
