// Fuzz target: trajectory files (JSON Lines) as aeromosaic-metrics reads
// them. Malformed input must be a std::runtime_error naming the line; every
// record that parses must survive a write and a read back unchanged.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "io/trajectory.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    for (const aeromosaic::TrajectoryRecord& r : aeromosaic::parse_trajectory(text, "fuzz")) {
      aeromosaic::TrajectoryRecord back;
      std::string error;
      if (!aeromosaic::parse_trajectory_line(aeromosaic::to_json_line(r), back, &error)) __builtin_trap();
      if (back.frame != r.frame || back.pts != r.pts || back.status != r.status || back.segment != r.segment ||
          back.ref != r.ref || back.inliers != r.inliers || back.recovered != r.recovered ||
          back.H_world.has_value() != r.H_world.has_value())
        __builtin_trap();
    }
  } catch (const std::runtime_error& e) {
    if (std::string(e.what()).rfind("fuzz:", 0) != 0) __builtin_trap();  // errors name the file and line
  }
  return 0;
}
