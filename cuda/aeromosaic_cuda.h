// Host interface of the CUDA backends: plain C++, no CUDA types.
#pragma once

#include <string>

namespace aeromosaic::cuda {

// Number of usable CUDA devices (0 when there is no driver or no device).
int device_count();
// Why device_count() is 0, from the CUDA runtime ("" when a device is present).
std::string device_error();
// Name and compute capability of device 0, e.g. "NVIDIA H100 80GB HBM3 (sm_90)".
std::string device_name();

}  // namespace aeromosaic::cuda
