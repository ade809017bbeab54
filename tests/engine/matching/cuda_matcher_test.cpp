// GPU equivalence: the CUDA matchers give the same best index and distance
// (and second best) as the CPU matchers for every query. Skips without a GPU.
#include <algorithm>

#include <gtest/gtest.h>

#include "core/backend.h"
#include "matching/hash_tables.h"
#include "matching/matcher.h"
#include "matching/nearest.h"
#include "test_util.h"

#include "gpu.h"

#ifdef AEROMOSAIC_HAVE_CUDA
#include "aeromosaic_cuda.h"
#endif

namespace aeromosaic {
namespace {

#ifdef AEROMOSAIC_HAVE_CUDA

std::vector<std::uint64_t> terrain_descriptors(int x, int y, int n) {
  OrbOptions o;
  o.max_features = n;
  Features f;
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(x, y, 1600, 1000)));
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), f);
  return f.descriptor_words;
}

void expect_same(const std::vector<Nearest2>& cpu, const std::vector<cuda::Nearest>& gpu) {
  ASSERT_EQ(cpu.size(), gpu.size());
  for (std::size_t q = 0; q < cpu.size(); ++q) {
    ASSERT_EQ(cpu[q].index1, gpu[q].index1) << "query " << q;
    ASSERT_EQ(cpu[q].distance1, gpu[q].distance1) << "query " << q;
    ASSERT_EQ(cpu[q].index2, gpu[q].index2) << "query " << q;
    ASSERT_EQ(cpu[q].distance2, gpu[q].distance2) << "query " << q;
  }
}

GPU_TEST(CudaMatcher, TablesHaveTheCpuLayout) {
  const auto d = terrain_descriptors(0, 0, 4000);
  const std::size_t n = d.size() / 4;
  for (int m : {1, 10, 32}) {
    HashTables cpu;
    cpu.build({d.data(), n}, m);
    cuda::DeviceMatcher gpu;
    gpu.train(d.data(), n, m);
    std::vector<std::uint32_t> offsets, indices;
    gpu.download_tables(offsets, indices);
    for (int t = 0; t < m; ++t) {
      ASSERT_TRUE(std::equal(cpu.offsets(t), cpu.offsets(t) + 257, offsets.begin() + t * 257)) << "table " << t;
      ASSERT_TRUE(std::equal(cpu.indices(t), cpu.indices(t) + n, indices.begin() + t * n)) << "table " << t;
    }
  }
}

GPU_TEST(CudaMatcher, HashSearchIsBitIdenticalToCpu) {
  struct Case { std::vector<std::uint64_t> train, query; };
  std::vector<Case> cases;
  cases.push_back({testing::random_descriptors(5000, 1), testing::random_descriptors(5000, 2)});
  cases.push_back({terrain_descriptors(0, 0, 5000), terrain_descriptors(90, 60, 5000)});
  cases.push_back({testing::random_descriptors(1, 3), testing::random_descriptors(7, 4)});
  for (const Case& c : cases) {
    const DescriptorView train{c.train.data(), c.train.size() / 4}, query{c.query.data(), c.query.size() / 4};
    for (int m : {1, 4, 10, 17, 32}) {
      SCOPED_TRACE(m);
      HashTables tables;
      tables.build(train, m);
      std::vector<Nearest2> cpu;
      hash_search(tables, train, query, cpu);
      cuda::DeviceMatcher gpu;
      gpu.train(train.words, train.count, m);
      std::vector<cuda::Nearest> out;
      gpu.search_hash(query.words, query.count, out);
      expect_same(cpu, out);
    }
  }
}

GPU_TEST(CudaMatcher, BruteForceIsBitIdenticalToCpu) {
  const auto train = terrain_descriptors(0, 0, 3000), query = terrain_descriptors(70, 40, 3000);
  const DescriptorView t{train.data(), train.size() / 4}, q{query.data(), query.size() / 4};
  std::vector<Nearest2> cpu;
  brute_force_search(q, t, cpu);
  cuda::DeviceMatcher gpu;
  gpu.train(t.words, t.count, 0);
  std::vector<cuda::Nearest> out;
  gpu.search_brute_force(q.words, q.count, out);
  expect_same(cpu, out);
}

GPU_TEST(CudaMatcher, MatcherInterfaceGivesTheCpuMatches) {
  const auto train = terrain_descriptors(0, 0, 3000), query = terrain_descriptors(50, 30, 3000);
  for (MatcherKind k : {MatcherKind::HashTables, MatcherKind::BruteForce}) {
    for (bool mutual : {false, true}) {
      MatcherOptions o;
      o.mutual = mutual;
      o.ratio = 0.9f;
      auto cpu = make_matcher(k, o, Backend::Cpu);
      auto gpu = make_matcher(k, o, Backend::Cuda);
      ASSERT_EQ(gpu->backend(), Backend::Cuda);
      cpu->train({train.data(), train.size() / 4});
      gpu->train({train.data(), train.size() / 4});
      std::vector<Match> a, b;
      cpu->match({query.data(), query.size() / 4}, a);
      gpu->match({query.data(), query.size() / 4}, b);
      ASSERT_EQ(a.size(), b.size());
      for (std::size_t i = 0; i < a.size(); ++i) {
        ASSERT_EQ(a[i].query, b[i].query);
        ASSERT_EQ(a[i].train, b[i].train);
        ASSERT_EQ(a[i].distance, b[i].distance);
      }
    }
  }
}

#else

TEST(CudaMatcher, NotBuilt) { GTEST_SKIP() << "this build has no CUDA backends"; }

#endif

}  // namespace
}  // namespace aeromosaic
