#pragma once
// One 64-bit key per integer voxel coordinate: 21 bits per axis, offset by 2^20 so that
// negative cells pack too (+-1M voxels per axis; coordinates beyond wrap). Bit 63 stays clear,
// so the all-ones word never is a key.

#include <cstdint>

namespace tether {

inline uint64_t PackVoxelKey(int64_t x, int64_t y, int64_t z) {
  constexpr int64_t kOffset = int64_t{1} << 20;
  constexpr uint64_t kMask = (uint64_t{1} << 21) - 1;
  return ((static_cast<uint64_t>(x + kOffset) & kMask) << 42) |
         ((static_cast<uint64_t>(y + kOffset) & kMask) << 21) | (static_cast<uint64_t>(z + kOffset) & kMask);
}

}  // namespace tether
