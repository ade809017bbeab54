// CPU parallelism shared by the engine's extractors and matchers: a task
// loop over a few threads, the one meaning of a threads option, and the
// process's one thread budget.
#pragma once

#include <functional>

namespace aeromosaic {

// Most threads a threads option may ask for.
constexpr int kMaxThreads = 64;

// The thread budget, which sizes the engine's pools: no run_parallel call
// runs on more threads, the helper pool holds at most the budget less one
// (every caller's thread works too), and the frame converter takes its
// threads from it. The environment's AEROMOSAIC_THREADS (1 - kMaxThreads)
// sets it, and then OpenCV's pool too (cv::setNumThreads: the canvas's warp
// bands, cv::ORB); without it the budget is the machine's cores (at most
// kMaxThreads) and OpenCV's pool is left as the host process has it. Read
// when first asked.
int thread_budget();
// Sets the budget (clamped to [1, kMaxThreads]) and OpenCV's pool with it,
// for programs that link the engine (the tools, the tests).
void set_thread_budget(int threads);

// A threads option as a thread count: itself when positive, 0 the thread
// budget. It says how the work is split (the ORB bands), so the results do
// not depend on the budget; how many run at once does (run_parallel).
int resolve_threads(int threads);

// Runs task(i, w) for every i in [0, n) on up to `threads` threads, never
// more than the thread budget: the caller's (w 0) and helpers kept between
// calls (w in [1, threads)), each taking the next task when done with one.
// Calls from several threads at once share the helpers, of which there are
// never more than the budget less one; each call also runs tasks on its
// own thread, so it finishes even when every helper is busy. After a task
// throws no new task starts; the first exception (by w) is rethrown once
// the threads of the call are done.
void run_parallel(int n, int threads, const std::function<void(int, int)>& task);

}  // namespace aeromosaic
