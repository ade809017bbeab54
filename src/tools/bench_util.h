// What the benchmark tools share: wall-clock milliseconds and the median.
#pragma once

#include <algorithm>
#include <chrono>
#include <vector>

namespace aeromosaic {

using Clock = std::chrono::steady_clock;

inline double ms_since(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}

// The middle value (the upper of the two middle ones for an even count), 0
// for none.
inline double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

}  // namespace aeromosaic
