// The squared reprojection error RANSAC scores a hypothesis by, one
// correspondence at a time, and the MSAC term it adds. The host estimator
// (estimate.cpp) and the CUDA scorer (cuda/ransac.cu) both use these, so
// both compute the same bits.
#pragma once

#include <limits>

#include "core/host_device.h"

namespace aeromosaic::msac {

// Squared distance from dst to src mapped by the row-major 3x3 `h`. With
// `affine` the last row is 0 0 1 and there is no division; a point the
// homography sends behind the camera (w <= 1e-12) is infinitely far.
AEROMOSAIC_HOST_DEVICE inline double squared_error(const double* h, bool affine, double sx, double sy, double dx,
                                                   double dy) {
  if (affine) {
    const double x = h[0] * sx + h[1] * sy + h[2] - dx;
    const double y = h[3] * sx + h[4] * sy + h[5] - dy;
    return x * x + y * y;
  }
  const double w = h[6] * sx + h[7] * sy + h[8];
  if (w <= 1e-12) return std::numeric_limits<double>::infinity();
  const double x = (h[0] * sx + h[1] * sy + h[2]) / w - dx;
  const double y = (h[3] * sx + h[4] * sy + h[5]) / w - dy;
  return x * x + y * y;
}

// An error's share of the score: itself under t2, else t2.
AEROMOSAIC_HOST_DEVICE inline double truncated(double e, double t2) { return e < t2 ? e : t2; }

}  // namespace aeromosaic::msac
