// aeromosaic-bench-registration: the whole registration of a frame against
// the previous one (ORB extraction, hash-table matching, RANSAC) at WVGA,
// HD, 2.7K and UHD, every path in the same run, printed as Markdown.
//
//   aeromosaic-bench-registration [--quick] [--frames N] [--only NAME]
//
// --only runs the resolutions whose name begins with NAME (WVGA, HD, 2.7K,
// UHD), as a profiler run wants.
// Frames are rendered from the procedural terrain along a lawnmower flight,
// so every registration has a true answer; each path's median corner error
// against it is printed beside its times. Paths:
//   cv::ORB      cv::ORB, CPU hash tables, RANSAC (the CPU pipeline)
//   portable     our ORB stages on the CPU, CPU hash tables, RANSAC (3
//                registrations only: it is the reference, not a contender)
//   CUDA         CUDA ORB from a host frame, CUDA hash tables, RANSAC
//   CUDA, pinned frame  as CUDA, the frame in page-locked host memory (as
//                orbextract backend=cuda has upstream elements allocate)
//   CUDA, device frame  as CUDA, the frame already in GPU memory (as from a
//                hardware decoder)
//   CUDA, RANSAC scored on the device  as the device frame, RANSAC's
//                hypotheses scored by the CUDA scorer (the same result)
// The CUDA rows hand the descriptors from extractor to matcher on the device.
// Stages are wall-clock medians (a CUDA row's upload: CUDA events, taken
// out of its extract); "total" is the wall-clock median of the whole
// registration. A table sets RANSAC in the loop beside the same RANSAC
// repeated at once (warm caches); another times RANSAC of each model with
// host and device scoring on the same matches. The CUDA stage table splits
// the extractor by CUDA events.
// The stitching table places the same frames by their true transforms into
// a mosaic on each backend: the warp and blend of one frame into its tiles,
// then a 1280x720 preview of the whole mosaic, as mosaicstitch does per
// stitched frame (host clock; the CUDA calls return when their work is done),
// and for CUDA the device's own split of the warp (CUDA events): the frame's
// upload, then the warp and blend kernel; CUDA twice, the frames in ordinary
// and in page-locked host memory.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/backend.h"
#include "bench_util.h"
#include "geometry/estimate.h"
#include "sim/flight.h"
#include "matching/matcher.h"
#include "mosaic/mosaic.h"
#include "features/orb.h"
#include "mosaic/tile_device.h"

#ifdef AEROMOSAIC_HAVE_CUDA
#include "aeromosaic_cuda.h"
#include "cuda_orb.h"
#endif

using namespace aeromosaic;

namespace {

struct Resolution {
  const char* name;
  int width, height;
};

struct Frames {
  std::vector<cv::Mat> gray, bgr;
  std::vector<Eigen::Matrix3d> truth;  // frame -> map
};

Frames render(const cv::Mat& map, const Resolution& r, int n) {
  FlightOptions fo;
  fo.path = FlightPath::Lawnmower;
  fo.frames = n;
  fo.width = r.width;
  fo.height = r.height;
  fo.step = 0.06;
  fo.yaw_jitter_deg = 1.0;
  Frames f;
  f.truth = plan_flight(fo, map.cols, map.rows);
  cv::Mat bgr;
  for (const auto& H : f.truth) {
    render_frame(map, H, r.width, r.height, bgr);
    cv::Mat g;
    cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
    f.gray.push_back(g);
    f.bgr.push_back(bgr.clone());
  }
  return f;
}

// Per-frame stage times of one path, and its accuracy.
struct Stages {
  std::vector<double> upload, extract, match, estimate, total, error;
  std::vector<double> estimate_again;  // the same RANSAC once more, at once (outside the total)
  std::vector<double> features, inliers;
};

struct Row {
  std::string resolution, path;
  double upload = 0, extract = 0, match = 0, estimate = 0, total = 0, error = 0, features = 0, inliers = 0;
  double estimate_again = 0;
};

Row summarize(const std::string& res, const std::string& path, const Stages& s) {
  return {res,           path,           median(s.upload),   median(s.extract),         median(s.match),
          median(s.estimate), median(s.total), median(s.error), median(s.features), median(s.inliers),
          median(s.estimate_again)};
}

// RANSAC of each model on a path's matches, its hypotheses scored on the
// host and, with a GPU, on the device: milliseconds of each, and whether the
// two gave the same result (they should, to the last bit).
struct ScoringRow {
  std::string resolution;
  double host[2], device[2];  // similarity, homography; device -1 without a GPU
  double matches;
  bool same = true;
};

struct ScoringStudy {
  bool gpu;
  RansacEstimator host[2], device[2];
  std::vector<double> t[2][2], matches;
  bool same = true;

  explicit ScoringStudy(bool with_gpu) : gpu(with_gpu) {
    const Model models[2] = {Model::Similarity, Model::Homography};
    for (int m = 0; m < 2; ++m) {
      RansacOptions o;
      o.model = models[m];
      host[m] = RansacEstimator(o);
      if (gpu) device[m] = RansacEstimator(o, make_cuda_hypothesis_scorer());
    }
  }
  void add(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst) {
    matches.push_back(double(src.size()));
    for (int m = 0; m < 2; ++m) {
      RansacResult a, b;
      auto t0 = Clock::now();
      host[m].estimate(src, dst, a);
      t[m][0].push_back(ms_since(t0));
      if (!gpu) continue;
      t0 = Clock::now();
      device[m].estimate(src, dst, b);
      t[m][1].push_back(ms_since(t0));
      same = same && a.H == b.H && a.inliers == b.inliers && a.iterations == b.iterations;
    }
  }
  ScoringRow row(const char* name) const {
    ScoringRow r{name, {}, {-1, -1}, median(matches), same};
    for (int m = 0; m < 2; ++m) {
      r.host[m] = median(t[m][0]);
      if (gpu) r.device[m] = median(t[m][1]);
    }
    return r;
  }
};

// RANSAC on the matches of query (frame i) onto train (frame i - 1); the
// corner error of the result against the true frame-to-frame transform.
// `src` and `dst` keep the correspondences.
void estimate(const Features& query, const Features& train, const std::vector<Match>& matches,
              const Eigen::Matrix3d& truth, RansacEstimator& ransac, Stages& s, std::vector<Eigen::Vector2d>& src,
              std::vector<Eigen::Vector2d>& dst) {
  const auto t = Clock::now();
  src.clear();
  dst.clear();
  src.reserve(matches.size());
  dst.reserve(matches.size());
  for (const Match& m : matches) {
    const Keypoint &q = query.keypoints[static_cast<std::size_t>(m.query)], &r = train.keypoints[static_cast<std::size_t>(m.train)];
    src.emplace_back(q.x, q.y);
    dst.emplace_back(r.x, r.y);
  }
  RansacResult result;
  ransac.estimate(src, dst, result);
  s.estimate.push_back(ms_since(t));
  // Once more on the same points, which are now in the caches: what the
  // estimate costs when nothing else ran on the host in between.
  const auto again = Clock::now();
  RansacResult repeat;
  ransac.estimate(src, dst, repeat);
  s.estimate_again.push_back(ms_since(again));
  s.inliers.push_back(result.n_inliers);
  s.error.push_back(result.ok ? corner_error(result.H, truth, query.width, query.height) : 1e9);
}

// One registration loop for every path. `extract(i, out)` fills frame i's
// features and returns the milliseconds of that call spent uploading the
// frame (0 when nothing crosses); every frame becomes the reference of the
// next (each is a keyframe).
using Extract = std::function<double(std::size_t, Features&)>;

// `study`, when given, also gets every frame pair's correspondences, after
// the timed registration.
Stages run(const Extract& extract, Matcher& matcher, const Frames& f, std::unique_ptr<HypothesisScorer> scorer = {},
           ScoringStudy* study = nullptr) {
  Stages s;
  RansacEstimator ransac(RansacOptions{}, std::move(scorer));
  Features prev, cur;
  extract(0, prev);
  matcher.train(prev.descriptors());
  std::vector<Match> matches;
  std::vector<Eigen::Vector2d> src, dst;
  for (std::size_t i = 1; i < f.gray.size(); ++i) {
    const auto t0 = Clock::now();
    const double upload = extract(i, cur);
    s.upload.push_back(upload);
    s.extract.push_back(ms_since(t0) - upload);
    const auto t1 = Clock::now();
    matcher.match(cur.descriptors(), matches);
    s.match.push_back(ms_since(t1));
    estimate(cur, prev, matches, f.truth[i - 1].inverse() * f.truth[i], ransac, s, src, dst);
    // The repeated estimate is not part of the registration.
    s.total.push_back(ms_since(t0) - s.estimate_again.back());
    s.features.push_back(double(cur.size()));
    const auto t2 = Clock::now();
    matcher.train(cur.descriptors());
    s.match.back() += ms_since(t2);
    s.total.back() += ms_since(t2);
    if (study) study->add(src, dst);
    std::swap(prev, cur);
  }
  return s;
}

// A CPU extractor with the CPU hash matcher.
Stages run_cpu(FeatureExtractor& ex, const Frames& f, ScoringStudy* study = nullptr) {
  auto matcher = make_matcher(MatcherKind::HashTables, MatcherOptions{}, Backend::Cpu);
  return run(
      [&](std::size_t i, Features& out) {
        const cv::Mat& g = f.gray[i];
        ex.extract({g.data, g.cols, g.rows, g.step[0]}, out);
        return 0.0;
      },
      *matcher, f, nullptr, study);
}

// Copies of frames in page-locked host memory, alive as long as this is.
struct PinnedFrames {
  std::vector<std::shared_ptr<std::uint8_t>> blocks;
  std::vector<cv::Mat> frames;
  explicit PinnedFrames(const std::vector<cv::Mat>& from) {
    for (const cv::Mat& m : from) {
      blocks.emplace_back(static_cast<std::uint8_t*>(cuda_pinned_alloc(m.total() * m.elemSize())), cuda_pinned_free);
      frames.emplace_back(m.rows, m.cols, m.type(), blocks.back().get());
      m.copyTo(frames.back());
    }
  }
};

// The frames stitched at their true places on `backend`; with `pinned`
// the colour frames are in page-locked host memory (as mosaicstitch
// backend=cuda has upstream allocate them, or converts into).
struct StitchRow {
  std::string resolution;
  Backend backend;
  bool pinned;
  double warp, preview, tiles;
  double upload = 0, kernel = 0;  // device time within `warp` (CUDA)
};

StitchRow stitch(const Frames& f, Backend backend, const char* name, bool pinned = false) {
  CanvasOptions o;
  o.backend = backend;
  Mosaic mosaic(o);
  cv::Mat preview(720, 1280, CV_8UC4);
  std::vector<double> warp, render, upload, kernel;
  const PinnedFrames copies(pinned ? f.bgr : std::vector<cv::Mat>{});
  const std::vector<cv::Mat>& frames = pinned ? copies.frames : f.bgr;
  const Eigen::Matrix3d to_first = f.truth[0].inverse();
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const auto t0 = Clock::now();
    mosaic.add(frames[i], 0, to_first * f.truth[i]);
    warp.push_back(ms_since(t0));
    if (const TileDevice* d = mosaic.canvas().device()) {
      upload.push_back(d->timing().upload_ms);
      kernel.push_back(d->timing().warp_ms);
    }
    const auto t1 = Clock::now();
    mosaic.render_preview(preview);
    render.push_back(ms_since(t1));
  }
  StitchRow r{name, backend, pinned, median(warp), median(render), double(mosaic.canvas().tiles())};
  if (!upload.empty()) {
    r.upload = median(upload);
    r.kernel = median(kernel);
  }
  return r;
}

#ifdef AEROMOSAIC_HAVE_CUDA

// CUDA ORB and the CUDA hash matcher; with `resident` the frames are uploaded
// before timing, so only the descriptors' and keypoints' trips are left.
// Either way the matcher reads the extractor's device copy of the descriptors.
// Where a CUDA row's frames are: ordinary (pageable) host memory, page-locked
// host memory (as orbextract has upstream allocate), or the device.
enum class Source { Pageable, Pinned, Device };

Stages run_cuda(const OrbOptions& oo, const Frames& f, Source source, bool device_ransac = false) {
  CudaOrb orb(oo);
  auto matcher = make_matcher(MatcherKind::HashTables, MatcherOptions{}, Backend::Cuda);
  std::vector<std::unique_ptr<cuda::DeviceFrame>> on_device;
  if (source == Source::Device)
    for (const cv::Mat& g : f.gray) {
      on_device.push_back(std::make_unique<cuda::DeviceFrame>());
      on_device.back()->upload(g.data, g.cols, g.rows, g.step[0]);
    }
  const PinnedFrames pinned(source == Source::Pinned ? f.gray : std::vector<cv::Mat>{});
  return run(
      [&](std::size_t i, Features& out) {
        const cv::Mat& g = source == Source::Pinned ? pinned.frames[i] : f.gray[i];
        if (source == Source::Device) orb.extract(on_device[i]->data(), g.cols, g.rows, on_device[i]->pitch(), true, out);
        else orb.extract(g.data, g.cols, g.rows, g.step[0], false, out);
        return double(orb.device().timing().upload_ms);
      },
      *matcher, f, device_ransac ? make_cuda_hypothesis_scorer() : nullptr);
}

// The CUDA ORB stages of one resolution, medians over its frames.
struct StageRow {
  std::string resolution;
  double upload, pyramid, corners, caps, select, describe;
};

StageRow cuda_stages(const OrbOptions& oo, const Frames& f, const char* name) {
  CudaOrb orb(oo);
  Features out;
  std::vector<double> u, p, c, k, s, b;
  for (const cv::Mat& g : f.gray) {
    orb.extract(g.data, g.cols, g.rows, g.step[0], false, out);
    const cuda::OrbTiming& t = orb.device().timing();
    u.push_back(t.upload_ms);
    p.push_back(t.pyramid_ms);
    c.push_back(t.corners_ms);
    k.push_back(t.caps_ms);
    s.push_back(t.select_ms);
    b.push_back(t.describe_ms);
  }
  return {name, median(u), median(p), median(c), median(k), median(s), median(b)};
}

#endif

}  // namespace

int main(int argc, char** argv) {
  bool quick = false;
  int frames = 0;
  std::string only;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--quick")) quick = true;
    else if (!std::strcmp(argv[i], "--frames") && i + 1 < argc) frames = std::max(3, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--only") && i + 1 < argc) only = argv[++i];
    else {
      std::fprintf(stderr, "usage: %s [--quick] [--frames N] [--only WVGA|HD|2.7K|UHD]\n", argv[0]);
      return 2;
    }
  }
  if (frames == 0) frames = quick ? 6 : 24;
  std::vector<Resolution> resolutions = {{"WVGA 800x480", 800, 480}, {"HD 1280x720", 1280, 720},
                                         {"2.7K 2704x1521", 2704, 1521}, {"UHD 3840x2160", 3840, 2160}};
  if (quick) resolutions.resize(2);
  if (!only.empty()) {
    resolutions.erase(std::remove_if(resolutions.begin(), resolutions.end(),
                                     [&](const Resolution& r) { return std::string(r.name).rfind(only, 0) != 0; }),
                      resolutions.end());
    if (resolutions.empty()) {
      std::fprintf(stderr, "--only %s: no such resolution (WVGA, HD, 2.7K, UHD)\n", only.c_str());
      return 2;
    }
  }
  const bool gpu = cuda_available();
#ifdef AEROMOSAIC_HAVE_CUDA
  std::printf("GPU: %s\n", gpu ? cuda::device_name().c_str() : cuda_unavailable_reason().c_str());
#else
  std::printf("GPU: %s\n", cuda_unavailable_reason().c_str());
#endif
  std::printf("%d frames per resolution, each registered against the one before (%d registrations)\n\n", frames,
              frames - 1);
  std::fprintf(stderr, "rendering the terrain...\n");
  const cv::Mat map = make_terrain(TerrainOptions{7168, 7168, 7});
  OrbOptions oo;  // defaults: 2000 features, 8 levels, 8x6 grid
  std::vector<Row> rows;
  std::vector<StitchRow> stitch_rows;
#ifdef AEROMOSAIC_HAVE_CUDA
  std::vector<StageRow> stage_rows;
#endif
  std::vector<ScoringRow> scoring_rows;
  for (const Resolution& r : resolutions) {
    std::fprintf(stderr, "%s: rendering %d frames\n", r.name, frames);
    const Frames f = render(map, r, frames);
    auto cv_orb = make_feature_extractor(oo, Backend::Cpu);
    std::fprintf(stderr, "%s: cv::ORB\n", r.name);
    ScoringStudy study(gpu);
    rows.push_back(summarize(r.name, "cv::ORB + CPU hash + RANSAC", run_cpu(*cv_orb, f, &study)));
    scoring_rows.push_back(study.row(r.name));
    // The portable extractor is the CUDA one's reference, not a contender
    // (one thread, no SIMD): a few registrations are enough.
    auto portable = make_portable_orb_extractor(oo);
    std::fprintf(stderr, "%s: portable\n", r.name);
    Frames few = f;
    few.gray.resize(std::min<std::size_t>(few.gray.size(), 4));
    rows.push_back(summarize(r.name, "portable ORB + CPU hash + RANSAC", run_cpu(*portable, few)));
#ifdef AEROMOSAIC_HAVE_CUDA
    if (gpu) {
      std::fprintf(stderr, "%s: CUDA\n", r.name);
      run_cuda(oo, f, Source::Pageable);  // warm-up: module load, allocations
      rows.push_back(summarize(r.name, "CUDA ORB + CUDA hash + RANSAC", run_cuda(oo, f, Source::Pageable)));
      rows.push_back(summarize(r.name, "CUDA, frame in pinned host memory", run_cuda(oo, f, Source::Pinned)));
      rows.push_back(summarize(r.name, "CUDA, frame already on the device", run_cuda(oo, f, Source::Device)));
      rows.push_back(summarize(r.name, "CUDA, frame on the device, RANSAC scored on the device",
                               run_cuda(oo, f, Source::Device, true)));
      stage_rows.push_back(cuda_stages(oo, f, r.name));
    }
#endif
    std::fprintf(stderr, "%s: stitching\n", r.name);
    stitch_rows.push_back(stitch(f, Backend::Cpu, r.name));
    if (gpu) {
      stitch(f, Backend::Cuda, r.name);  // warm-up
      stitch_rows.push_back(stitch(f, Backend::Cuda, r.name));
      stitch_rows.push_back(stitch(f, Backend::Cuda, r.name, true));
    }
  }
  std::printf("### Registration of one frame (ms, medians; speed-up: total against the cv::ORB row)\n\n");
  std::printf("| resolution | path | upload | extract | match | estimate | total | frames/s | speed-up | features | "
              "inliers | corner error px |\n");
  std::printf("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
  double base = 0;
  for (const Row& r : rows) {
    if (r.path.rfind("cv::ORB", 0) == 0) base = r.total;
    std::printf("| %s | %s | %.3f | %.3f | %.3f | %.3f | %.3f | %.0f | %.1fx | %.0f | %.0f | %.3f |\n",
                r.resolution.c_str(), r.path.c_str(), r.upload, r.extract, r.match, r.estimate, r.total,
                r.total > 0 ? 1000.0 / r.total : 0.0, r.total > 0 ? base / r.total : 0.0, r.features, r.inliers,
                r.error);
  }
  std::printf("\n### RANSAC in the loop and once more on the same matches (ms, medians)\n\n");
  std::printf("The estimate column above, beside the same estimate repeated at once, with its points in the caches\n"
              "and no other work in between.\n\n");
  std::printf("| resolution | path | in the loop | repeated |\n| --- | --- | --- | --- |\n");
  for (const Row& r : rows)
    std::printf("| %s | %s | %.3f | %.3f |\n", r.resolution.c_str(), r.path.c_str(), r.estimate, r.estimate_again);
  std::printf("\n### RANSAC with its hypotheses scored on the host or on the device (ms, medians)\n\n");
  std::printf("The same matches (cv::ORB with the CPU hash matcher, frame to frame) through each; the hashmatch\n"
              "tracker runs both models on every frame. Same result: host and device found the same transform,\n"
              "inliers and iteration count.\n\n");
  std::printf("| resolution | matches | similarity, host | similarity, device | homography, host | homography, device "
              "| same result |\n| --- | --- | --- | --- | --- | --- | --- |\n");
  for (const ScoringRow& r : scoring_rows) {
    char dev[2][16] = {"-", "-"};
    for (int m = 0; m < 2; ++m)
      if (r.device[m] >= 0) std::snprintf(dev[m], sizeof dev[m], "%.3f", r.device[m]);
    std::printf("| %s | %.0f | %.3f | %s | %.3f | %s | %s |\n", r.resolution.c_str(), r.matches, r.host[0], dev[0],
                r.host[1], dev[1], r.device[0] < 0 ? "-" : r.same ? "yes" : "no");
  }
#ifdef AEROMOSAIC_HAVE_CUDA
  if (!stage_rows.empty()) {
    std::printf("\n### CUDA ORB by stage (ms, medians of CUDA events)\n\n");
    std::printf("| resolution | upload | pyramid | FAST + corners | caps (sort + merge) | grid selection "
                "| describe + download |\n");
    std::printf("| --- | --- | --- | --- | --- | --- | --- |\n");
    for (const StageRow& s : stage_rows)
      std::printf("| %s | %.3f | %.3f | %.3f | %.3f | %.3f | %.3f |\n", s.resolution.c_str(), s.upload, s.pyramid,
                  s.corners, s.caps, s.select, s.describe);
  }
#endif
  std::printf("\n### Stitching one frame at its true place (ms, medians; speed-up: total against the CPU row)\n\n");
  std::printf("| resolution | backend | warp + blend | of it: upload (device) | of it: kernel (device) | preview 1280x720 "
              "| total | speed-up | tiles at the end |\n");
  std::printf("| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
  double stitch_base = 0;
  for (const StitchRow& r : stitch_rows) {
    const double total = r.warp + r.preview;
    if (r.backend == Backend::Cpu) stitch_base = total;
    char upload[32] = "-", kernel[32] = "-";
    if (r.backend == Backend::Cuda) {
      std::snprintf(upload, sizeof upload, "%.3f", r.upload);
      std::snprintf(kernel, sizeof kernel, "%.3f", r.kernel);
    }
    std::printf("| %s | %s%s | %.3f | %s | %s | %.3f | %.3f | %.1fx | %.0f |\n", r.resolution.c_str(),
                to_string(r.backend), r.pinned ? ", pinned frame" : "", r.warp, upload, kernel, r.preview, total,
                total > 0 ? stitch_base / total : 0.0, r.tiles);
  }
  if (!gpu) std::printf("\n(no CUDA rows: %s)\n", cuda_unavailable_reason().c_str());
  return 0;
}
