// Which implementation of a stage runs.
#pragma once

#include <cstddef>
#include <string>

namespace aeromosaic {

enum class Backend {
  Auto,  // the default: see resolve()
  Cpu,
  Cuda,
};

// True when the CUDA backends were compiled in and a CUDA device is usable.
bool cuda_available();
// Human-readable reason why CUDA is not available ("" when it is).
std::string cuda_unavailable_reason();

// Bytes of the CUDA device's memory in use (by every process on it), for
// soak runs to watch; 0 without CUDA.
std::size_t cuda_memory_used();

const char* to_string(Backend backend);

// The backend a request runs on: Auto is the CPU, as the CUDA backends have
// not been verified on a GPU yet (docs/gpu.md); Cpu and Cuda are themselves.
Backend resolve(Backend backend);

}  // namespace aeromosaic
