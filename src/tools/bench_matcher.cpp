// aeromosaic-bench-matcher: times the matchers on real-texture descriptors,
// every backend in the same run, and prints Markdown tables.
//
//   aeromosaic-bench-matcher [--quick]
//
// Descriptors: ORB on two overlapping views of the procedural terrain, so the
// key distribution is that of real imagery, not uniform. CPU times are the
// median of wall-clock repeats; GPU times the median of CUDA-event timings
// (kernels alone, and end to end with uploads and downloads).
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/backend.h"
#include "bench_util.h"
#include "sim/flight.h"
#include "matching/hash_tables.h"
#include "matching/matcher.h"
#include "matching/nearest.h"
#include "features/orb.h"

#ifdef AEROMOSAIC_HAVE_CUDA
#include "aeromosaic_cuda.h"
#endif

using namespace aeromosaic;

namespace {

double time_cpu_ms(const std::function<void()>& f, int reps) {
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    const auto a = Clock::now();
    f();
    t.push_back(ms_since(a));
  }
  return median(t);
}

struct Set {
  std::vector<std::uint64_t> train, query;
};

Set descriptors(const cv::Mat& map, int n) {
  OrbOptions o;
  o.max_features = n;
  o.grid_cols = 16;
  o.grid_rows = 16;
  auto ex = make_feature_extractor(o, Backend::Cpu);
  Set s;
  for (int k = 0; k < 2; ++k) {
    const cv::Mat g = [&] {
      cv::Mat x;
      cv::cvtColor(map(cv::Rect(k * 120, k * 80, 3000, 3000)), x, cv::COLOR_BGR2GRAY);
      return x;
    }();
    Features f;
    ex->extract({g.data, g.cols, g.rows, g.step[0]}, f);
    (k == 0 ? s.train : s.query) = f.descriptor_words;
  }
  const std::size_t m = std::min(s.train.size(), s.query.size());
  s.train.resize(m);
  s.query.resize(m);
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  const bool quick = argc > 1 && std::strcmp(argv[1], "--quick") == 0;
  const int cpu_reps = quick ? 3 : 7, gpu_reps = quick ? 20 : 100;
  const cv::Mat map = make_terrain(TerrainOptions{3200, 3200, 11});
#ifdef AEROMOSAIC_HAVE_CUDA
  const bool gpu = cuda_available();
  std::printf("GPU: %s\n\n", gpu ? cuda::device_name().c_str() : cuda_unavailable_reason().c_str());
#else
  const bool gpu = false;
  std::printf("GPU: this build has no CUDA backends\n\n");
#endif
  std::vector<int> sizes = quick ? std::vector<int>{1000, 5000} : std::vector<int>{1000, 2000, 5000, 10000, 20000};
  std::vector<int> tables = quick ? std::vector<int>{1, 10, 32} : std::vector<int>{1, 2, 4, 8, 10, 16, 32};

  struct Row {
    int n, m;
    double cpu_bf, cpu_hash, gpu_bf_kernel, gpu_bf_e2e, gpu_fill, gpu_search, gpu_hash_e2e;
  };
  std::vector<Row> rows;
  auto run = [&](const Set& s, int m) {
    const std::size_t n = s.train.size() / 4;
    const DescriptorView t{s.train.data(), n}, q{s.query.data(), n};
    Row r{static_cast<int>(n), m, 0, 0, 0, 0, 0, 0, 0};
    std::vector<Nearest2> out;
    HashTables tables_cpu;
    r.cpu_hash = time_cpu_ms([&] { tables_cpu.build(t, m); hash_search(tables_cpu, t, q, out); }, cpu_reps);
    r.cpu_bf = m == 10 ? time_cpu_ms([&] { brute_force_search(q, t, out); }, n > 5000 ? 1 : cpu_reps) : 0;
#ifdef AEROMOSAIC_HAVE_CUDA
    if (gpu) {
      cuda::DeviceMatcher d;
      std::vector<cuda::Nearest> res;
      std::vector<double> fill, search, e2e, bfk, bfe;
      for (int i = 0; i < gpu_reps + 3; ++i) {
        d.train(t.words, n, m);
        const cuda::Timing a = d.timing();
        d.search_hash(q.words, n, res);
        const cuda::Timing b = d.timing();
        if (i < 3) continue;  // warm-up
        fill.push_back(a.fill_ms);
        search.push_back(b.search_ms);
        e2e.push_back(a.total_ms() + b.total_ms());
      }
      r.gpu_fill = median(fill);
      r.gpu_search = median(search);
      r.gpu_hash_e2e = median(e2e);
      if (m == 10) {
        d.train(t.words, n, 0);
        for (int i = 0; i < gpu_reps / 4 + 3; ++i) {
          d.search_brute_force(q.words, n, res);
          if (i < 3) continue;
          bfk.push_back(d.timing().search_ms);
          bfe.push_back(d.timing().total_ms());
        }
        r.gpu_bf_kernel = median(bfk);
        r.gpu_bf_e2e = median(bfe);
      }
    }
#endif
    rows.push_back(r);
    std::fprintf(stderr, "measured N=%zu M=%d\n", n, m);
  };

  for (int n : sizes) run(descriptors(map, n), 10);
  const Set s5 = descriptors(map, 5000);
  for (int m : tables)
    if (m != 10) run(s5, m);

  if (!gpu) {
    // Without a device only the CPU columns mean anything.
    std::printf("### N x N descriptors, M = 10 tables (ms)\n\n");
    std::printf("| N | CPU brute force | CPU hash (build + search) | hash vs brute force |\n| --- | --- | --- | --- |\n");
    for (const Row& r : rows)
      if (r.m == 10) std::printf("| %d | %.3f | %.3f | %.1fx |\n", r.n, r.cpu_bf, r.cpu_hash, r.cpu_bf / r.cpu_hash);
    std::printf("\n### N = %zu, tables M = 1..32 (ms)\n\n| M | CPU hash (build + search) |\n| --- | --- |\n",
                s5.train.size() / 4);
    std::vector<Row> sweep;
    for (const Row& r : rows)
      if (r.n == static_cast<int>(s5.train.size() / 4)) sweep.push_back(r);
    std::sort(sweep.begin(), sweep.end(), [](const Row& a, const Row& b) { return a.m < b.m; });
    for (const Row& r : sweep) std::printf("| %d | %.3f |\n", r.m, r.cpu_hash);
    return 0;
  }
  std::printf("### N x N descriptors, M = 10 tables (ms; GPU: CUDA events)\n\n");
  std::printf("| N | CPU brute force | CPU hash (build + search) | GPU brute force kernel | GPU brute force end to end | "
              "GPU hash fill kernels | GPU hash search kernel | GPU hash fill + search | GPU hash end to end | "
              "GPU hash vs GPU brute force (kernels) | GPU hash vs CPU hash (end to end) |\n");
  std::printf("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
  for (const Row& r : rows) {
    if (r.m != 10) continue;
    const double k = r.gpu_fill + r.gpu_search;
    std::printf("| %d | %.3f | %.3f | %.4f | %.4f | %.4f | %.4f | %.4f | %.4f | %.1fx | %.1fx |\n", r.n, r.cpu_bf,
                r.cpu_hash, r.gpu_bf_kernel, r.gpu_bf_e2e, r.gpu_fill, r.gpu_search, k, r.gpu_hash_e2e,
                k > 0 ? r.gpu_bf_kernel / k : 0.0, r.gpu_hash_e2e > 0 ? r.cpu_hash / r.gpu_hash_e2e : 0.0);
  }
  std::printf("\n### N = %zu, tables M = 1..32 (ms)\n\n", s5.train.size() / 4);
  std::printf("| M | CPU hash (build + search) | GPU hash fill kernels | GPU hash search kernel | GPU hash end to end |\n");
  std::printf("| --- | --- | --- | --- | --- |\n");
  std::vector<Row> sweep;
  for (const Row& r : rows)
    if (r.n == static_cast<int>(s5.train.size() / 4)) sweep.push_back(r);
  std::sort(sweep.begin(), sweep.end(), [](const Row& a, const Row& b) { return a.m < b.m; });
  for (const Row& r : sweep)
    std::printf("| %d | %.3f | %.4f | %.4f | %.4f |\n", r.m, r.cpu_hash, r.gpu_fill, r.gpu_search, r.gpu_hash_e2e);
  return 0;
}
