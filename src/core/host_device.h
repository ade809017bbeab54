// Marks functions that CUDA kernels share with the host code.
#pragma once

#ifdef __CUDACC__
#define AEROMOSAIC_HOST_DEVICE __host__ __device__
#else
#define AEROMOSAIC_HOST_DEVICE
#endif
