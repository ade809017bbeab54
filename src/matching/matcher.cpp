#include "matching/matcher.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "matching/nearest.h"
#include "core/parallel.h"

namespace aeromosaic {

namespace {

// Queries per task when a search is split over threads: enough work to
// outweigh taking a task, few enough to keep the threads evenly loaded.
constexpr std::size_t kQueriesPerTask = 256;

// Sets out[q] = nearest(q) for every query, on up to `threads` threads.
template <typename Nearest>
void search_each(std::size_t queries, int threads, std::vector<Nearest2>& out, Nearest nearest) {
  out.assign(queries, Nearest2{});
  const int tasks = static_cast<int>((queries + kQueriesPerTask - 1) / kQueriesPerTask);
  run_parallel(tasks, threads, [&](int task, int) {
    const std::size_t begin = static_cast<std::size_t>(task) * kQueriesPerTask;
    const std::size_t end = std::min(queries, begin + kQueriesPerTask);
    for (std::size_t q = begin; q < end; ++q) out[q] = nearest(q);
  });
}

}  // namespace

void brute_force_search(DescriptorView query, DescriptorView train, std::vector<Nearest2>& out,
                        int threads) {
  search_each(query.count, threads, out, [&](std::size_t q) {
    const std::uint64_t* a = query[q];
    Nearest2 best;
    for (std::size_t t = 0; t < train.count; ++t) best.offer_if_near(static_cast<int>(t), hamming256(a, train[t]));
    return best;
  });
}

void hash_search(const HashTables& tables, DescriptorView train, DescriptorView query,
                 std::vector<Nearest2>& out, int threads) {
  const int m = tables.n_tables();
  search_each(query.count, threads, out, [&](std::size_t q) {
    const std::uint64_t* a = query[q];
    Nearest2 best;
    for (int t = 0; t < m; ++t) {
      const int k = HashTables::key(a, t);
      const std::uint32_t* offsets = tables.offsets(t);
      const std::uint32_t* idx = tables.indices(t);
      for (std::uint32_t e = offsets[k], end = offsets[k + 1]; e < end; ++e) {
        const std::uint32_t i = idx[e];
        best.offer_if_near(static_cast<int>(i), hamming256(a, train[i]));
      }
    }
    return best;
  });
}

void select_matches(const std::vector<Nearest2>& forward, const std::vector<Nearest2>* reverse,
                    const MatcherOptions& o, std::vector<Match>& out) {
  out.clear();
  for (std::size_t q = 0; q < forward.size(); ++q) {
    const Nearest2& n = forward[q];
    if (n.index1 < 0 || n.distance1 > o.max_distance) continue;
    if (o.ratio > 0.f && n.index2 >= 0 &&
        !(static_cast<float>(n.distance1) < o.ratio * static_cast<float>(n.distance2)))
      continue;
    if (reverse && (*reverse)[static_cast<std::size_t>(n.index1)].index1 != static_cast<int>(q)) continue;
    out.push_back(Match{static_cast<std::int32_t>(q), n.index1, n.distance1});
  }
}

void validate(const MatcherOptions& o) {
  if (o.n_tables < 1 || o.n_tables > HashTables::kMaxTables)
    throw std::invalid_argument("n-tables = " + std::to_string(o.n_tables) + " is outside [1, 32]");
  if (o.max_distance < 0 || o.max_distance > 256)
    throw std::invalid_argument("max-distance = " + std::to_string(o.max_distance) +
                                " is outside [0, 256]");
  if (!(o.ratio >= 0.f && o.ratio <= 1.f))
    throw std::invalid_argument("ratio = " + std::to_string(o.ratio) + " is outside [0, 1]");
  if (o.threads < 0 || o.threads > kMaxThreads)
    throw std::invalid_argument("n-threads = " + std::to_string(o.threads) + " is outside [0, " +
                                std::to_string(kMaxThreads) + "]");
}

namespace {

// Owns a copy of the train descriptors; subclasses add their index.
class CpuMatcher : public Matcher {
 public:
  explicit CpuMatcher(const MatcherOptions& o) : options_(o), threads_(resolve_threads(o.threads)) {}
  void train(DescriptorView train) override {
    train_.assign(train.words, train.words + train.count * kDescriptorWords);
    index();
  }
  void set_threads(int threads) override { threads_ = resolve_threads(threads); }
  std::size_t train_size() const override { return train_.size() / kDescriptorWords; }
  Backend backend() const override { return Backend::Cpu; }
  void match(DescriptorView query, std::vector<Match>& out) override {
    search(query, forward_);
    if (options_.mutual) {
      reverse_search(query, reverse_);
      select_matches(forward_, &reverse_, options_, out);
    } else {
      select_matches(forward_, nullptr, options_, out);
    }
  }

 protected:
  DescriptorView train_view() const { return {train_.data(), train_size()}; }
  virtual void index() = 0;
  virtual void search(DescriptorView query, std::vector<Nearest2>& out) = 0;
  // Nearest query for every train descriptor.
  virtual void reverse_search(DescriptorView query, std::vector<Nearest2>& out) = 0;

  MatcherOptions options_;
  int threads_;  // options_.threads resolved
  std::vector<std::uint64_t> train_;
  std::vector<Nearest2> forward_, reverse_;
};

class BruteForceMatcher final : public CpuMatcher {
 public:
  using CpuMatcher::CpuMatcher;
  MatcherKind kind() const override { return MatcherKind::BruteForce; }

 private:
  void index() override {}
  void search(DescriptorView query, std::vector<Nearest2>& out) override {
    brute_force_search(query, train_view(), out, threads_);
  }
  void reverse_search(DescriptorView query, std::vector<Nearest2>& out) override {
    brute_force_search(train_view(), query, out, threads_);
  }
};

class HashTableMatcher final : public CpuMatcher {
 public:
  using CpuMatcher::CpuMatcher;
  MatcherKind kind() const override { return MatcherKind::HashTables; }

 private:
  void index() override { tables_.build(train_view(), options_.n_tables); }
  void search(DescriptorView query, std::vector<Nearest2>& out) override {
    hash_search(tables_, train_view(), query, out, threads_);
  }
  void reverse_search(DescriptorView query, std::vector<Nearest2>& out) override {
    query_tables_.build(query, options_.n_tables);
    hash_search(query_tables_, query, train_view(), out, threads_);
  }

  HashTables tables_, query_tables_;
};

}  // namespace

std::unique_ptr<Matcher> make_cuda_matcher(MatcherKind kind, const MatcherOptions& options);

std::unique_ptr<Matcher> make_matcher(MatcherKind kind, const MatcherOptions& options, Backend backend) {
  validate(options);
  if (resolve(backend) == Backend::Cuda) return make_cuda_matcher(kind, options);
  if (kind == MatcherKind::BruteForce) return std::make_unique<BruteForceMatcher>(options);
  return std::make_unique<HashTableMatcher>(options);
}

const char* to_string(MatcherKind kind) {
  return kind == MatcherKind::BruteForce ? "brute-force" : "hash-tables";
}

}  // namespace aeromosaic
