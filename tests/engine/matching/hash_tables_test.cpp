#include "matching/hash_tables.h"

#include <gtest/gtest.h>

#include "test_util.h"

namespace aeromosaic {
namespace {

TEST(HashTables, KeyIsTheTthByteOfTheDescriptor) {
  const auto d = testing::random_descriptors(1, 3);
  const auto* bytes = reinterpret_cast<const std::uint8_t*>(d.data());
  for (int t = 0; t < HashTables::kMaxTables; ++t) EXPECT_EQ(HashTables::key(d.data(), t), bytes[t]);
}

TEST(HashTables, FlatLayoutHistogramPrefixSumAndSortedBuckets) {
  const std::size_t n = 3000;
  const auto d = testing::random_descriptors(n, 11);
  const DescriptorView view{d.data(), n};
  HashTables tables;
  tables.build(view, 32);
  ASSERT_EQ(tables.n_tables(), 32);
  for (int t = 0; t < 32; ++t) {
    const std::uint32_t* h = tables.histogram(t);
    const std::uint32_t* p = tables.offsets(t);
    const std::uint32_t* idx = tables.indices(t);
    EXPECT_EQ(p[0], 0u);
    EXPECT_EQ(p[256], n);
    std::vector<int> seen(n, 0);
    for (int k = 0; k < 256; ++k) {
      EXPECT_EQ(p[k + 1] - p[k], h[k]) << "table " << t << " key " << k;
      for (std::uint32_t e = p[k]; e < p[k + 1]; ++e) {
        EXPECT_EQ(HashTables::key(view[idx[e]], t), k);
        if (e > p[k]) {
          EXPECT_LT(idx[e - 1], idx[e]) << "bucket entries keep index order";
        }
        ++seen[idx[e]];
      }
    }
    for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(seen[i], 1) << "every descriptor once per table";
  }
}

TEST(HashTables, RebuildReusesStorageAndHandlesEmptyInput) {
  HashTables tables;
  const auto d = testing::random_descriptors(100, 5);
  tables.build({d.data(), 100}, 10);
  tables.build({nullptr, 0}, 10);
  EXPECT_EQ(tables.size(), 0u);
  EXPECT_EQ(tables.offsets(9)[256], 0u);
  EXPECT_THROW(tables.build({d.data(), 100}, 0), std::invalid_argument);
  EXPECT_THROW(tables.build({d.data(), 100}, 33), std::invalid_argument);
}

}  // namespace
}  // namespace aeromosaic
