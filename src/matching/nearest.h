// Nearest-neighbour search kernels shared by the CPU matchers, and the one
// place where candidates become accepted matches (threshold, ratio, mutual).
// Internal to the engine; the CUDA matcher reuses select_matches().
#pragma once

#include <vector>

#include "matching/hamming.h"
#include "matching/hash_tables.h"
#include "matching/matcher.h"

namespace aeromosaic {

// For every query: the two nearest train descriptors over all of `train`.
// `threads` (a count, at least 1) split the queries; the result is the same.
void brute_force_search(DescriptorView query, DescriptorView train, std::vector<Nearest2>& out,
                        int threads = 1);

// For every query: the two nearest train descriptors among those that share
// its key in at least one table (the best per table, then the best over tables).
// `threads` as for brute_force_search.
void hash_search(const HashTables& tables, DescriptorView train, DescriptorView query,
                 std::vector<Nearest2>& out, int threads = 1);

// Applies max_distance and the ratio test to `forward` and, when `reverse`
// is given, the mutual check (reverse[train].index1 must be the query).
void select_matches(const std::vector<Nearest2>& forward, const std::vector<Nearest2>* reverse,
                    const MatcherOptions& options, std::vector<Match>& out);

}  // namespace aeromosaic
