#include "parallel.h"

#include <algorithm>
#include <atomic>
#include <exception>
#include <thread>
#include <vector>

namespace aeromosaic {

int resolve_threads(int threads) {
  if (threads > 0) return threads;
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  return static_cast<int>(std::min(static_cast<unsigned>(kMaxThreads), cores));
}

void run_parallel(int n, int threads, const std::function<void(int, int)>& task) {
  const int t = std::max(1, std::min(n, threads));
  std::vector<std::exception_ptr> failed(static_cast<std::size_t>(t));
  std::atomic<int> next{0};
  auto worker = [&](int w) {
    try {
      for (int i = next++; i < n; i = next++) task(i, w);
    } catch (...) {
      failed[static_cast<std::size_t>(w)] = std::current_exception();
    }
  };
  std::vector<std::thread> pool;
  for (int w = 1; w < t; ++w) pool.emplace_back(worker, w);
  worker(0);
  for (std::thread& th : pool) th.join();
  for (const std::exception_ptr& e : failed)
    if (e) std::rethrow_exception(e);
}

}  // namespace aeromosaic
