// CPU parallelism shared by the engine's extractors and matchers: a task
// loop over a few threads, and the one meaning of a threads option.
#pragma once

#include <functional>

namespace aeromosaic {

// Most threads a threads option may ask for.
constexpr int kMaxThreads = 64;

// A threads option as a thread count: itself when positive, 0 one per core
// (at most kMaxThreads).
int resolve_threads(int threads);

// Runs task(i, w) for every i in [0, n) on up to `threads` threads: the
// caller's (w 0) and helpers kept between calls (w in [1, threads), one
// each), each taking the next task when done with one. Calls from several
// threads at once each get their own helpers. After a task throws no new
// task starts; the first exception (by w) is rethrown once the threads of
// the call are done.
void run_parallel(int n, int threads, const std::function<void(int, int)>& task);

}  // namespace aeromosaic
