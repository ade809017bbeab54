#include "matching/hash_tables.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace aeromosaic {

void HashTables::build(DescriptorView d, int n_tables) {
  if (n_tables < 1 || n_tables > kMaxTables)
    throw std::invalid_argument("n-tables = " + std::to_string(n_tables) + " is outside [1, 32]");
  n_tables_ = n_tables;
  n_ = d.count;
  histogram_.assign(static_cast<std::size_t>(n_tables) * kKeys, 0);
  offsets_.resize(static_cast<std::size_t>(n_tables) * kOffsets);
  indices_.resize(static_cast<std::size_t>(n_tables) * n_);
  cursor_.resize(kKeys);

  // Histograms of all tables in one pass over the descriptors.
  for (std::size_t i = 0; i < n_; ++i) {
    const std::uint64_t* desc = d[i];
    for (int t = 0; t < n_tables; ++t) ++histogram_[static_cast<std::size_t>(t) * kKeys + key(desc, t)];
  }
  for (int t = 0; t < n_tables; ++t) {
    const std::uint32_t* h = &histogram_[static_cast<std::size_t>(t) * kKeys];
    std::uint32_t* p = &offsets_[static_cast<std::size_t>(t) * kOffsets];
    std::uint32_t sum = 0;
    for (int k = 0; k < kKeys; ++k) {
      p[k] = sum;
      sum += h[k];
    }
    p[kKeys] = sum;
    // Scatter: entries land in ascending index order inside each bucket.
    std::copy(p, p + kKeys, cursor_.begin());
    std::uint32_t* out = indices_.data() + static_cast<std::size_t>(t) * n_;  // n_ may be 0
    for (std::size_t i = 0; i < n_; ++i) out[cursor_[key(d[i], t)]++] = static_cast<std::uint32_t>(i);
  }
}

}  // namespace aeromosaic
