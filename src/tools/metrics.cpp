// aeromosaic-metrics: accuracy of a trajectory against a rendered flight's
// truth, and the fidelity of a written mosaic to its frames.
//
//   aeromosaic-metrics TRAJECTORY.jsonl TRUTH.csv WIDTHxHEIGHT
//   aeromosaic-metrics TRAJECTORY.jsonl          (a real flight, no truth)
//   aeromosaic-metrics --fidelity MOSAIC.png TRAJECTORY.jsonl 'FRAMES_%05d.jpg' [--first N]
//       [--exposure EXPOSURE.csv] [--vignetting K] [--per-frame]
//
// Prints one JSON object: registered fraction, local registration error
// (median, p95, max, px), global drift (final and max, px and % of the
// path); without truth: registered fraction, segments, keyframes and the
// inlier reprojection error. With --fidelity: the mosaic (and its .json
// sidecar beside it) warped back into every registered frame (file number
// N + frame index of the pattern, N 0 unless --first), ZNCC in 64 px
// windows, the sharpness ratio and the brightness step where frames meet
// (sim/fidelity.h), the frames' vignetting K taken out first; with
// --exposure, the renderer's exposure truth gives K, and the sidecar's gains
// (where it has them) are scored against it.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "io/json.h"
#include "sim/fidelity.h"

#include "sim/flight.h"
#include "sim/metrics.h"
#include "io/trajectory.h"

namespace {

int fidelity_main(int argc, char** argv) {
  if (argc < 5) {
    std::fprintf(stderr, "usage: aeromosaic-metrics --fidelity MOSAIC.png TRAJECTORY.jsonl 'FRAMES_%%05d.jpg' "
                         "[--first N] [--exposure EXPOSURE.csv] [--vignetting K] [--per-frame]\n");
    return 2;
  }
  const std::string mosaic_path = argv[2], trajectory = argv[3], pattern = argv[4];
  long first = 0;
  std::string exposure;
  bool per_frame = false;
  aeromosaic::FidelityOptions options;
  for (int i = 5; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--first") && i + 1 < argc) first = std::atol(argv[++i]);
    else if (!std::strcmp(argv[i], "--vignetting") && i + 1 < argc) options.vignetting = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--exposure") && i + 1 < argc) exposure = argv[++i];
    else if (!std::strcmp(argv[i], "--per-frame")) per_frame = true;
    else {
      std::fprintf(stderr, "aeromosaic-metrics: unknown argument %s\n", argv[i]);
      return 2;
    }
  }
  try {
    const cv::Mat mosaic = cv::imread(mosaic_path, cv::IMREAD_UNCHANGED);
    if (mosaic.empty() || mosaic.type() != CV_8UC4)
      throw std::runtime_error("cannot read " + mosaic_path + " as a BGRA mosaic");
    const std::string sidecar = mosaic_path + ".json";
    const auto placed = aeromosaic::place_frames(aeromosaic::read_trajectory(trajectory), sidecar);
    const auto load = [&](std::int64_t frame) {
      char name[4096];
      std::snprintf(name, sizeof name, pattern.c_str(), static_cast<long>(first + frame));
      return cv::imread(name, cv::IMREAD_COLOR);
    };
    aeromosaic::ExposureTruth truth;
    if (!exposure.empty()) {
      truth = aeromosaic::read_exposure_csv(exposure);
      options.vignetting = truth.vignetting;  // the frames' own, known
    }
    std::string out = aeromosaic::to_json(aeromosaic::fidelity(mosaic, placed, load, options), per_frame);
    if (!exposure.empty() && aeromosaic::read_json_file(sidecar).contains("gains")) {
      const std::string gains = aeromosaic::to_json(aeromosaic::score_gains(sidecar, truth.gain));
      out.back() = ',';
      out += gains.substr(1);
    }
    std::printf("%s\n", out.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "aeromosaic-metrics: %s\n", e.what());
    return 1;
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && !std::strcmp(argv[1], "--fidelity")) return fidelity_main(argc, argv);
  int w = 0, h = 0;
  if (argc == 2) {
    try {
      std::printf("%s\n", aeromosaic::to_json(aeromosaic::consistency(aeromosaic::read_trajectory(argv[1]))).c_str());
      return 0;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "aeromosaic-metrics: %s\n", e.what());
      return 1;
    }
  }
  if (argc != 4 || std::sscanf(argv[3], "%dx%d", &w, &h) != 2 || w <= 0 || h <= 0) {
    std::fprintf(stderr, "usage: aeromosaic-metrics TRAJECTORY.jsonl [TRUTH.csv WIDTHxHEIGHT]\n");
    return 2;
  }
  try {
    const auto records = aeromosaic::read_trajectory(argv[1]);
    const auto truth = aeromosaic::read_truth_csv(argv[2]);
    std::printf("%s\n", aeromosaic::to_json(aeromosaic::evaluate(records, truth, w, h)).c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "aeromosaic-metrics: %s\n", e.what());
    return 1;
  }
}
