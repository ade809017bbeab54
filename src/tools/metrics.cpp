// aeromosaic-metrics: accuracy of a trajectory against a rendered flight's truth.
//
//   aeromosaic-metrics TRAJECTORY.jsonl TRUTH.csv WIDTHxHEIGHT
//   aeromosaic-metrics TRAJECTORY.jsonl          (a real flight, no truth)
//
// Prints one JSON object: registered fraction, local registration error
// (median, p95, max, px), global drift (final and max, px and % of the
// path); without truth: registered fraction, segments, keyframes and the
// inlier reprojection error.
#include <cstdio>
#include <exception>

#include "sim/flight.h"
#include "sim/metrics.h"
#include "io/trajectory.h"

int main(int argc, char** argv) {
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
