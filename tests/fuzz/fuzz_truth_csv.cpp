// Fuzz target: ground-truth CSV files as aeromosaic-metrics reads them.
// Malformed input must be a std::runtime_error; what parses is finite.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "sim/flight.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    for (const Eigen::Matrix3d& H : aeromosaic::parse_truth_csv(text, "fuzz"))
      if (!H.allFinite()) __builtin_trap();
  } catch (const std::runtime_error&) {
  }
  return 0;
}
