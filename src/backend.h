// Which implementation of a stage runs.
#pragma once

#include <string>

namespace aeromosaic {

enum class Backend {
  Auto,  // CUDA when the build has it and a device is present, else CPU
  Cpu,
  Cuda,
};

// True when the CUDA backends were compiled in and a CUDA device is usable.
bool cuda_available();
// Human-readable reason why CUDA is not available ("" when it is).
std::string cuda_unavailable_reason();

const char* to_string(Backend backend);

}  // namespace aeromosaic
