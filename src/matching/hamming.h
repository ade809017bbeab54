// Hamming distance between 256-bit descriptors: popcount over 4 x 64-bit words.
#pragma once

#include <cstdint>

// Host and device: the CUDA kernels keep their candidates with the same code.
#include "core/host_device.h"

namespace aeromosaic {

inline int hamming256(const std::uint64_t* a, const std::uint64_t* b) {
  return __builtin_popcountll(a[0] ^ b[0]) + __builtin_popcountll(a[1] ^ b[1]) +
         __builtin_popcountll(a[2] ^ b[2]) + __builtin_popcountll(a[3] ^ b[3]);
}

// The two nearest distinct candidates seen so far, ordered by (distance,
// index): the order every matcher backend uses, so ties resolve identically.
struct Nearest2 {
  int index1 = -1, distance1 = 1 << 30;
  int index2 = -1, distance2 = 1 << 30;

  AEROMOSAIC_HOST_DEVICE void offer(int index, int distance) {
    if (index == index1) return;  // the same candidate seen in another table
    if (distance < distance1 || (distance == distance1 && index < index1)) {
      index2 = index1;
      distance2 = distance1;
      index1 = index;
      distance1 = distance;
    } else if (index != index2 && (distance < distance2 || (distance == distance2 && index < index2))) {
      index2 = index;
      distance2 = distance;
    }
  }
  // offer() behind one compare: a candidate farther than the second best,
  // which offer() leaves alone, is most of a search's candidates.
  AEROMOSAIC_HOST_DEVICE void offer_if_near(int index, int distance) {
    if (distance <= distance2) offer(index, distance);
  }
};

}  // namespace aeromosaic
