#include "core/parallel.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include <opencv2/core/utility.hpp>

namespace aeromosaic {

namespace {

int clamp_threads(long n) { return static_cast<int>(std::clamp<long>(n, 1, kMaxThreads)); }

// The budget the environment gives (0 where it gives none).
int budget_from_environment() {
  if (const char* env = std::getenv("AEROMOSAIC_THREADS")) {
    char* end = nullptr;
    const long n = std::strtol(env, &end, 10);
    if (end != env && *end == '\0' && n > 0) return clamp_threads(n);
  }
  return 0;
}

std::atomic<int>& budget() {
  static std::atomic<int>* const b = [] {
    const int env = budget_from_environment();
    // A budget set in the environment is OpenCV's too; otherwise OpenCV's
    // pool stays as the host process has it (one per core by default).
    if (env) cv::setNumThreads(env);
    return new std::atomic<int>(env ? env : clamp_threads(static_cast<long>(std::max(1u, std::thread::hardware_concurrency()))));
  }();
  return *b;
}

}  // namespace

int thread_budget() { return budget().load(); }

void set_thread_budget(int threads) {
  const int n = clamp_threads(threads);
  budget().store(n);
  cv::setNumThreads(n);
}

int resolve_threads(int threads) { return threads > 0 ? threads : thread_budget(); }

namespace {

// One run_parallel call: its tasks, taken in turn by the caller and the
// helpers that join it, each on a seat of its own (the caller's is 0).
struct Batch {
  const std::function<void(int, int)>* task;
  int n;
  std::atomic<int> next{0};
  int seats;        // helpers wanted
  int joined = 0;   // helpers that took a seat (under the pool's lock)
  int running = 0;  // helpers not yet done (under the pool's lock)
  std::vector<std::exception_ptr> failed;

  // Takes tasks until none is left, on seat `seat`.
  void work(int seat) {
    try {
      for (int i = next++; i < n; i = next++) (*task)(i, seat);
    } catch (...) {
      failed[static_cast<std::size_t>(seat)] = std::current_exception();
      next = n;  // the others stop after their current task
    }
  }
};

// Helper threads, started as calls first need them and kept for the
// process: a call wakes idle helpers instead of starting threads (on the
// 2-core CI machine starting and joining one thread cost about 50 us, per
// call, several calls a frame). Calls from several threads at once (one
// element's streaming thread and another's) share the helpers, at most the
// thread budget less one of them; each call also runs its own tasks, so it
// finishes even when every helper is busy with another's.
class Pool {
 public:
  void run(Batch& b) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      open_.push_back(&b);
      // As many helpers as the calls in flight want seats, within the budget.
      wanted_ += b.seats;
      const int most = thread_budget() - 1;
      while (static_cast<int>(helpers_.size()) < std::min(wanted_, most)) helpers_.emplace_back([this] { serve(); });
    }
    if (b.seats == 1) {
      wake_.notify_one();
    } else {
      wake_.notify_all();
    }
    b.work(0);
    // No task is left to take: no helper may join now, and the call
    // returns when those that joined are done.
    std::unique_lock<std::mutex> lock(mutex_);
    const auto it = std::find(open_.begin(), open_.end(), &b);
    if (it != open_.end()) open_.erase(it);
    done_.wait(lock, [&] { return b.running == 0; });
    wanted_ -= b.seats;
  }

 private:
  void serve() {
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      wake_.wait(lock, [&] { return !open_.empty(); });
      Batch& b = *open_.front();
      const int seat = ++b.joined;
      if (b.joined == b.seats) open_.pop_front();
      ++b.running;
      lock.unlock();
      b.work(seat);
      lock.lock();
      if (--b.running == 0) done_.notify_all();
    }
  }

  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::deque<Batch*> open_;  // calls with seats left, oldest first
  int wanted_ = 0;           // seats of the calls in flight
  std::vector<std::thread> helpers_;
};

// Never destroyed: a streaming thread may still call while the process
// exits, and the helpers end with it.
Pool& pool() {
  static Pool* const p = new Pool;
  return *p;
}

}  // namespace

void run_parallel(int n, int threads, const std::function<void(int, int)>& task) {
  const int t = std::max(1, std::min({n, threads, thread_budget()}));
  if (t == 1) {
    for (int i = 0; i < n; ++i) task(i, 0);
    return;
  }
  Batch b;
  b.task = &task;
  b.n = n;
  b.seats = t - 1;
  b.failed.resize(static_cast<std::size_t>(t));
  pool().run(b);
  for (const std::exception_ptr& e : b.failed)
    if (e) std::rethrow_exception(e);
}

}  // namespace aeromosaic
