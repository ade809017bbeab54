// Inputs the engine tests make themselves.
#pragma once

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "sim/flight.h"
#include "features/orb.h"

namespace aeromosaic::testing {

inline std::vector<std::uint64_t> random_descriptors(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<std::uint64_t> d(n * kDescriptorWords);
  for (auto& w : d) w = rng();
  return d;
}

// The homography of a shift by (x, y).
inline Eigen::Matrix3d translation(double x, double y) {
  Eigen::Matrix3d T = Eigen::Matrix3d::Identity();
  T(0, 2) = x;
  T(1, 2) = y;
  return T;
}

inline GrayView gray_view(const cv::Mat& g) { return {g.data, g.cols, g.rows, g.step[0]}; }

inline cv::Mat to_gray(const cv::Mat& bgr) {
  cv::Mat g;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  return g;
}

// ../shared/data beside the checkout, or "" when it is not there.
inline std::string shared_data(const std::string& rel) {
  const char* root = std::getenv("AEROMOSAIC_SHARED_DATA");
  if (!root || !*root) return "";
  const std::string p = std::string(root) + "/" + rel;
  return std::filesystem::exists(p) ? p : "";
}

// A shared terrain for all tests of one binary (rendering it costs ~0.5 s).
inline const cv::Mat& terrain() {
  static const cv::Mat map = make_terrain(TerrainOptions{3072, 3072, 7});
  return map;
}

}  // namespace aeromosaic::testing
