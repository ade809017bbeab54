#include "core/parallel.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core/utility.hpp>

namespace aeromosaic {
namespace {

// Each seat (the w of a task) is held by one task at a time: a task that
// finds its seat taken counts a clash.
struct Seats {
  explicit Seats(int n) : busy(static_cast<std::size_t>(n)) {}
  void enter(int w) {
    if (w < 0 || w >= static_cast<int>(busy.size())) {
      ++out_of_range;
      return;
    }
    if (busy[static_cast<std::size_t>(w)].exchange(true)) ++clashes;
  }
  void leave(int w) {
    if (w >= 0 && w < static_cast<int>(busy.size())) busy[static_cast<std::size_t>(w)] = false;
  }
  std::vector<std::atomic<bool>> busy;
  std::atomic<int> clashes{0}, out_of_range{0};
};

// One call of n tasks on `threads`: how many tasks did not run exactly
// once, plus the seat clashes and seats out of range.
int faults_of_one_call(int n, int threads) {
  std::vector<std::atomic<int>> ran(static_cast<std::size_t>(n));
  Seats seats(threads);
  run_parallel(n, threads, [&](int i, int w) {
    seats.enter(w);
    ++ran[static_cast<std::size_t>(i)];
    seats.leave(w);
  });
  int faults = seats.clashes + seats.out_of_range;
  for (int i = 0; i < n; ++i) faults += ran[static_cast<std::size_t>(i)] != 1;
  return faults;
}

TEST(Parallel, EveryTaskRunsOnceOnASeatOfItsOwn) {
  for (const int threads : {1, 2, 3, 8})
    for (int call = 0; call < 50; ++call) {
      const int n = 1 + call * 7;
      EXPECT_EQ(faults_of_one_call(n, threads), 0) << n << " tasks on " << threads << " threads";
    }
}

TEST(Parallel, OneThreadRunsOnTheCaller) {
  const std::thread::id caller = std::this_thread::get_id();
  int others = 0;
  run_parallel(20, 1, [&](int, int w) { others += std::this_thread::get_id() != caller || w != 0; });
  EXPECT_EQ(others, 0);
}

// Two tasks that each wait for the other to start finish only if they run
// at the same time: the helper does take a task.
TEST(Parallel, TheHelpersRunTasksBesideTheCaller) {
  for (int call = 0; call < 20; ++call) {
    std::atomic<int> started{0};
    std::atomic<bool> timed_out{false};
    run_parallel(2, 2, [&](int, int) {
      ++started;
      const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
      while (started < 2) {
        if (std::chrono::steady_clock::now() > until) {
          timed_out = true;
          return;
        }
        std::this_thread::yield();  // valgrind runs one thread at a time
      }
    });
    ASSERT_FALSE(timed_out) << "call " << call << ": the two tasks never ran at the same time";
  }
}

// Calls from several threads at once, as from two elements' streaming
// threads: each call's tasks all run, once, on seats of that call.
TEST(Parallel, CallsFromSeveralThreadsAtOnce) {
  constexpr int kCallers = 4, kCalls = 100, kThreads = 3;
  std::atomic<int> wrong{0};
  std::vector<std::thread> callers;
  for (int c = 0; c < kCallers; ++c)
    callers.emplace_back([&, c] {
      for (int k = 0; k < kCalls; ++k) wrong += faults_of_one_call(5 + (c * 13 + k) % 40, kThreads);
    });
  for (std::thread& t : callers) t.join();
  EXPECT_EQ(wrong, 0);
}

// A throwing task: the call rethrows its exception, and only after every
// task it had started has ended (none runs on after the call).
TEST(Parallel, AnExceptionIsRethrownOnceTheCallsTasksHaveEnded) {
  for (const int threads : {1, 2, 4}) {
    std::atomic<int> running{0}, ran{0};
    bool caught = false;
    try {
      run_parallel(200, threads, [&](int i, int) {
        ++running;
        ++ran;
        std::this_thread::sleep_for(std::chrono::microseconds(200));
        --running;
        if (i == 10) throw std::runtime_error("task 10");
      });
    } catch (const std::runtime_error& e) {
      caught = std::string(e.what()) == "task 10";
      EXPECT_EQ(running, 0) << threads << " threads";
    }
    EXPECT_TRUE(caught) << threads << " threads";
    // No new task starts after the throw: far fewer than all ran.
    EXPECT_LT(ran, 200) << threads << " threads";
  }
}

TEST(Parallel, ZeroThreadsIsTheThreadBudget) {
  EXPECT_EQ(resolve_threads(0), thread_budget());
  EXPECT_EQ(resolve_threads(3), 3) << "an explicit count splits the work so, whatever the budget";
}

// The budget is the environment's AEROMOSAIC_THREADS where it is set
// (tests/meson.build runs these tests once more with it at 3), else the
// cores, and OpenCV's pool follows it.
TEST(Parallel, TheBudgetIsTheEnvironmentsElseTheCores) {
  const char* env = std::getenv("AEROMOSAIC_THREADS");
  const int expected = env ? std::atoi(env)
                           : std::min(kMaxThreads, static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
  EXPECT_EQ(thread_budget(), expected);
  EXPECT_EQ(cv::getNumThreads(), expected);
}

// Most tasks running at once in one call of `threads` threads.
int most_at_once(int threads) {
  std::atomic<int> running{0}, most{0};
  run_parallel(64, threads, [&](int, int) {
    const int now = ++running;
    for (int m = most; now > m && !most.compare_exchange_weak(m, now);) {
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    --running;
  });
  return most;
}

// One budget for the process: a call asking for more threads than the
// budget runs on the budget (the work is still split as asked), calls from
// several threads share it, and OpenCV's pool is set with it.
TEST(Parallel, NoCallRunsOnMoreThreadsThanTheBudget) {
  const int saved = thread_budget();
  set_thread_budget(2);
  EXPECT_EQ(cv::getNumThreads(), 2);
  EXPECT_LE(most_at_once(kMaxThreads), 2);
  EXPECT_EQ(most_at_once(2), 2) << "the budget is used";
  set_thread_budget(3);
  EXPECT_EQ(cv::getNumThreads(), 3);
  EXPECT_LE(most_at_once(16), 3);
  set_thread_budget(0);
  EXPECT_EQ(thread_budget(), 1) << "clamped";
  EXPECT_EQ(most_at_once(8), 1);
  set_thread_budget(saved);
  EXPECT_EQ(cv::getNumThreads(), saved);
}

}  // namespace
}  // namespace aeromosaic
