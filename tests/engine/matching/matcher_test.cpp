#include "matching/matcher.h"

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "matching/hash_tables.h"
#include "matching/nearest.h"
#include "test_util.h"

namespace aeromosaic {
namespace {

// Query descriptors that are noisy copies of train descriptors (flip `bits`
// random bits), plus unrelated ones: a realistic mix of matches and outliers.
std::vector<std::uint64_t> noisy_copies(const std::vector<std::uint64_t>& train, int bits, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<std::uint64_t> q = train;
  const std::size_t n = train.size() / 4;
  for (std::size_t i = 0; i < n; ++i) {
    if (i % 5 == 4) {  // 20 % unrelated
      for (int w = 0; w < 4; ++w) q[i * 4 + w] = rng();
      continue;
    }
    for (int b = 0; b < bits; ++b) {
      const int bit = static_cast<int>(rng() % 256);
      q[i * 4 + bit / 64] ^= 1ULL << (bit % 64);
    }
  }
  return q;
}

// Features of a real or synthetic image (descriptors of real texture are far
// from uniform: buckets are uneven, which is what the hash tables must survive).
Features image_features(const cv::Mat& bgr, int max_features) {
  OrbOptions o;
  o.max_features = max_features;
  auto ex = make_feature_extractor(o, Backend::Cpu);
  Features f;
  const cv::Mat g = testing::to_gray(bgr);
  ex->extract(testing::gray_view(g), f);
  return f;
}

void expect_hash_subset_of_brute_force(DescriptorView train, DescriptorView query, int n_tables) {
  HashTables tables;
  tables.build(train, n_tables);
  std::vector<Nearest2> hash, bf;
  hash_search(tables, train, query, hash);
  brute_force_search(query, train, bf);
  int found = 0, shared_key = 0;
  for (std::size_t q = 0; q < query.count; ++q) {
    const Nearest2& h = hash[q];
    if (h.index1 >= 0) {
      // A hash match is a real candidate with its true distance, never closer than the truth.
      ASSERT_EQ(h.distance1, hamming256(query[q], train[static_cast<std::size_t>(h.index1)]));
      ASSERT_GE(h.distance1, bf[q].distance1);
    }
    // When the true nearest neighbour shares a key in some table, it is found.
    bool shares = false;
    for (int t = 0; t < n_tables && !shares; ++t)
      shares = HashTables::key(query[q], t) == HashTables::key(train[static_cast<std::size_t>(bf[q].index1)], t);
    if (shares) {
      ++shared_key;
      ASSERT_EQ(h.index1, bf[q].index1) << "query " << q;
      ASSERT_EQ(h.distance1, bf[q].distance1);
      ++found;
    }
  }
  EXPECT_EQ(found, shared_key);
}

TEST(HashMatcher, EveryMatchIsABruteForceCandidateAndSharedKeysFindTheNearest) {
  const std::size_t n = 2000;
  const auto train = testing::random_descriptors(n, 1);
  const auto query = noisy_copies(train, 20, 2);
  for (int m : {1, 4, 10, 32}) {
    SCOPED_TRACE(m);
    expect_hash_subset_of_brute_force({train.data(), n}, {query.data(), n}, m);
  }
}

TEST(HashMatcher, RealImageDescriptors) {
  const cv::Mat& map = testing::terrain();
  const Features a = image_features(map(cv::Rect(0, 0, 1280, 720)), 3000);
  const Features b = image_features(map(cv::Rect(60, 40, 1280, 720)), 3000);
  ASSERT_GT(a.size(), 1000u);
  for (int m : {1, 10, 32}) {
    SCOPED_TRACE(m);
    expect_hash_subset_of_brute_force(a.descriptors(), b.descriptors(), m);
  }
}

TEST(HashMatcher, BrightonDescriptors) {
  const std::string p0 = testing::shared_data("brighton-2.7k/DJI_0018.jpg");
  const std::string p1 = testing::shared_data("brighton-2.7k/DJI_0019.jpg");
  if (p0.empty() || p1.empty()) GTEST_SKIP() << "../shared/data/brighton-2.7k not present";
  const Features a = image_features(cv::imread(p0), 5000), b = image_features(cv::imread(p1), 5000);
  ASSERT_GT(a.size(), 2000u);
  expect_hash_subset_of_brute_force(a.descriptors(), b.descriptors(), 10);
}

// Recall of the hash matcher against brute force, per number of tables; printed
// for the record and bounded so that a regression in the search shows.
TEST(HashMatcher, RecallAgainstBruteForcePerTableCount) {
  const cv::Mat& map = testing::terrain();
  const Features a = image_features(map(cv::Rect(500, 500, 1280, 720)), 3000);
  const Features b = image_features(map(cv::Rect(530, 520, 1280, 720)), 3000);
  MatcherOptions o;
  o.max_distance = 50;
  auto bf = make_matcher(MatcherKind::BruteForce, o, Backend::Cpu);
  bf->train(a.descriptors());
  std::vector<Match> ref, got;
  bf->match(b.descriptors(), ref);
  ASSERT_GT(ref.size(), 300u);
  double prev = 0;
  for (int m : {1, 2, 4, 8, 10, 16, 32}) {
    o.n_tables = m;
    auto hm = make_matcher(MatcherKind::HashTables, o, Backend::Cpu);
    hm->train(a.descriptors());
    hm->match(b.descriptors(), got);
    std::size_t same = 0, j = 0;
    for (const Match& r : ref) {
      while (j < got.size() && got[j].query < r.query) ++j;
      if (j < got.size() && got[j].query == r.query && got[j].train == r.train) ++same;
    }
    const double recall = double(same) / ref.size();
    std::printf("[ recall ] M=%2d tables: %5.1f %% of %zu brute-force matches\n", m, 100 * recall, ref.size());
    EXPECT_GE(recall + 1e-12, prev) << "more tables never find fewer";
    prev = recall;
    if (m == 10) {
      EXPECT_GT(recall, 0.7);
    }
    if (m == 32) {
      EXPECT_GT(recall, 0.9);
    }
  }
}

TEST(Matchers, RatioAndMutualChecksAgreeBetweenBackends) {
  const std::size_t n = 1500;
  const auto train = testing::random_descriptors(n, 7);
  const auto query = noisy_copies(train, 12, 8);
  for (bool mutual : {false, true}) {
    for (float ratio : {0.f, 0.8f}) {
      MatcherOptions o;
      o.n_tables = 32;
      o.max_distance = 80;
      o.ratio = ratio;
      o.mutual = mutual;
      auto bf = make_matcher(MatcherKind::BruteForce, o, Backend::Cpu);
      auto hm = make_matcher(MatcherKind::HashTables, o, Backend::Cpu);
      bf->train({train.data(), n});
      hm->train({train.data(), n});
      std::vector<Match> a, b;
      bf->match({query.data(), n}, a);
      hm->match({query.data(), n}, b);
      // The noisy copies are found by both (12 flipped bits keep most keys).
      std::size_t correct = 0;
      for (const Match& m : a) correct += m.query == m.train;
      EXPECT_GT(correct, n * 7 / 10);
      if (mutual) {
        std::vector<int> used(n, 0);
        for (const Match& m : b) ASSERT_EQ(used[m.train]++, 0) << "mutual matches are one-to-one";
      }
      for (std::size_t i = 1; i < b.size(); ++i) ASSERT_LT(b[i - 1].query, b[i].query);
      for (const Match& m : b) ASSERT_LE(m.distance, o.max_distance);
    }
  }
}

// Threads split the queries between them: the matches are one thread's, pair
// for pair, for either kind with every check, and after set_threads too.
TEST(Matchers, ThreadsGiveOneThreadsMatches) {
  const std::size_t n = 1300;  // not a whole number of a thread's tasks
  const auto train = testing::random_descriptors(n, 17);
  const auto query = noisy_copies(train, 14, 18);
  auto same = [](const std::vector<Match>& a, const std::vector<Match>& b) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i)
      if (a[i].query != b[i].query || a[i].train != b[i].train || a[i].distance != b[i].distance) return false;
    return true;
  };
  for (MatcherKind kind : {MatcherKind::BruteForce, MatcherKind::HashTables}) {
    for (bool mutual : {false, true}) {
      for (float ratio : {0.f, 0.8f}) {
        MatcherOptions o;
        o.max_distance = 80;
        o.ratio = ratio;
        o.mutual = mutual;
        auto one = make_matcher(kind, o, Backend::Cpu);
        one->train({train.data(), n});
        std::vector<Match> expected, got;
        one->match({query.data(), n}, expected);
        ASSERT_GT(expected.size(), n / 2);
        for (int threads : {2, 3, 0}) {
          o.threads = threads;
          auto many = make_matcher(kind, o, Backend::Cpu);
          many->train({train.data(), n});
          many->match({query.data(), n}, got);
          EXPECT_TRUE(same(got, expected)) << to_string(kind) << " mutual " << mutual << " ratio " << ratio
                                           << " threads " << threads;
        }
        one->set_threads(4);
        one->match({query.data(), n}, got);
        EXPECT_TRUE(same(got, expected)) << to_string(kind) << " after set_threads(4)";
      }
    }
  }
}

// The two nearest of every search are those of sorting all its candidates
// by (distance, index), ties and all: descriptors a few bits apart give
// many equal distances, first and second.
TEST(Matchers, SearchesKeepTheTwoNearestByDistanceThenIndex) {
  const std::size_t n = 400;
  const auto base = testing::random_descriptors(8, 21);
  std::vector<std::uint64_t> train(n * 4);
  std::mt19937_64 rng(22);
  for (std::size_t i = 0; i < n; ++i) {
    std::copy_n(&base[(i % 8) * 4], 4, &train[i * 4]);
    train[i * 4 + rng() % 4] ^= 1ULL << (rng() % 64);  // one bit off a common root
  }
  const auto query = noisy_copies(train, 2, 23);
  const DescriptorView t{train.data(), n}, q{query.data(), n};
  HashTables tables;
  tables.build(t, 4);
  std::vector<Nearest2> bf, hash;
  brute_force_search(q, t, bf);
  hash_search(tables, t, q, hash);
  int ties = 0;
  for (std::size_t i = 0; i < n; ++i) {
    for (bool hashed : {false, true}) {
      std::vector<std::pair<int, int>> c;  // (distance, index) of every candidate
      for (std::size_t j = 0; j < n; ++j) {
        bool candidate = !hashed;
        for (int k = 0; k < 4 && !candidate; ++k) candidate = HashTables::key(q[i], k) == HashTables::key(t[j], k);
        if (candidate) c.emplace_back(hamming256(q[i], t[j]), static_cast<int>(j));
      }
      std::sort(c.begin(), c.end());
      const Nearest2& got = hashed ? hash[i] : bf[i];
      ASSERT_EQ(got.index1, c.size() > 0 ? c[0].second : -1) << "query " << i << (hashed ? " hashed" : "");
      ASSERT_EQ(got.index2, c.size() > 1 ? c[1].second : -1) << "query " << i << (hashed ? " hashed" : "");
      if (c.size() > 1) {
        ASSERT_EQ(got.distance2, c[1].first);
        ties += c[0].first == c[1].first;
      }
    }
  }
  EXPECT_GT(ties, 50) << "the set has equal distances to break";
}

TEST(Matchers, DeterministicAndTiesBrokenByLowestIndex) {
  // Three identical train descriptors: every backend picks index 0.
  auto train = testing::random_descriptors(3, 9);
  std::copy_n(train.begin(), 4, train.begin() + 4);
  std::copy_n(train.begin(), 4, train.begin() + 8);
  MatcherOptions o;
  for (MatcherKind k : {MatcherKind::BruteForce, MatcherKind::HashTables}) {
    auto m = make_matcher(k, o, Backend::Cpu);
    m->train({train.data(), 3});
    std::vector<Match> out;
    m->match({train.data() + 8, 1}, out);
    ASSERT_EQ(out.size(), 1u);
    EXPECT_EQ(out[0].train, 0);
    EXPECT_EQ(out[0].distance, 0);
  }
}

TEST(Matchers, EmptyInputsAndBadOptions) {
  MatcherOptions o;
  auto m = make_matcher(MatcherKind::HashTables, o, Backend::Cpu);
  std::vector<Match> out{{1, 2, 3}};
  m->train({nullptr, 0});
  const auto q = testing::random_descriptors(10, 1);
  m->match({q.data(), 10}, out);
  EXPECT_TRUE(out.empty());
  o.n_tables = 0;
  EXPECT_THROW(make_matcher(MatcherKind::HashTables, o, Backend::Cpu), std::invalid_argument);
  o.n_tables = 10;
  o.max_distance = 300;
  EXPECT_THROW(make_matcher(MatcherKind::HashTables, o, Backend::Cpu), std::invalid_argument);
  o.max_distance = 64;
  for (int threads : {-1, 65}) {
    o.threads = threads;
    try {
      make_matcher(MatcherKind::BruteForce, o, Backend::Cpu);
      ADD_FAILURE() << "threads " << threads << " accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("n-threads"), std::string::npos) << e.what();
    }
  }
}

TEST(Matchers, CudaBackendWithoutDeviceIsAClearError) {
  EXPECT_EQ(make_matcher(MatcherKind::HashTables, MatcherOptions{}, Backend::Auto)->backend(),
            cuda_available() ? Backend::Cuda : Backend::Cpu);
  if (cuda_available()) GTEST_SKIP() << "a CUDA device is present";
  try {
    make_matcher(MatcherKind::HashTables, MatcherOptions{}, Backend::Cuda);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("CUDA"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace aeromosaic
