// Descriptor matchers: siblings behind one interface with deterministic output.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/backend.h"
#include "core/image.h"

namespace aeromosaic {

struct Match {
  std::int32_t query = -1;   // index into the query descriptors
  std::int32_t train = -1;   // index into the train (reference) descriptors
  std::int32_t distance = 0; // Hamming distance, bits [0, 256]
};

enum class MatcherKind {
  BruteForce,  // every train descriptor is a candidate: the reference
  HashTables,  // the seed paper's M hash tables over 8-bit descriptor slices
};

struct MatcherOptions {
  int n_tables = 10;      // hash tables, [1, 32] (HashTables only)
  int max_distance = 64;  // accept when the best distance is at most this, [0, 256]
  // Lowe's ratio test: accept only when best < ratio * second best among the
  // candidates (0 disables; a query with a single candidate passes).
  float ratio = 0.f;
  // Keep a pair only when the query is also the best match of its train
  // descriptor among all query descriptors (searched the same way).
  bool mutual = false;
  // CPU threads of the search, [0, 64]; 0: one per core. Every query is
  // searched on its own, so the matches are the same on any number of
  // threads. The CUDA matcher ignores it.
  int threads = 1;
};

void validate(const MatcherOptions& options);

class Matcher {
 public:
  virtual ~Matcher() = default;
  // Copies the train descriptors and builds whatever index the matcher needs.
  virtual void train(DescriptorView train) = 0;
  // Matches every query against the train set. `out` is overwritten, sorted by
  // query index, at most one match per query.
  virtual void match(DescriptorView query, std::vector<Match>& out) = 0;
  // CPU threads of later searches, as MatcherOptions::threads (validated by
  // the caller); the matches stay the same. Matchers off the CPU ignore it.
  virtual void set_threads(int threads) { (void)threads; }
  virtual std::size_t train_size() const = 0;
  virtual MatcherKind kind() const = 0;
  virtual Backend backend() const = 0;
};

// Throws std::invalid_argument for bad options, std::runtime_error when the
// backend is unavailable (Backend::Cuda without a device).
std::unique_ptr<Matcher> make_matcher(MatcherKind kind, const MatcherOptions& options,
                                      Backend backend = Backend::Auto);

const char* to_string(MatcherKind kind);

}  // namespace aeromosaic
