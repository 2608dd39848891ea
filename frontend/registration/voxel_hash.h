#pragma once
// Voxel keys and an open-addressing hash from voxel key to a dense index: the cells of voxel
// downsampling, of VGICP's Gaussian voxel map and of the covariance neighbourhoods. Linear
// probing in a power-of-two table kept at most half full: a lookup is a multiply, a shift and
// usually one cache line, where std::unordered_map chases a node per entry.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "common/voxel_key.h"

namespace tether::registration {

struct VoxelCoord {
  int64_t x, y, z;
};

// floor(x) for |x| < 2^62 without a libm call (x86-64's baseline has no rounding instruction).
inline int64_t FloorToInt(double x) {
  const int64_t truncated = static_cast<int64_t>(x);
  return truncated - (x < static_cast<double>(truncated) ? 1 : 0);
}

inline VoxelCoord VoxelOf(const Eigen::Vector3d& p, double inverse_size) {
  return {FloorToInt(p.x() * inverse_size), FloorToInt(p.y() * inverse_size), FloorToInt(p.z() * inverse_size)};
}

inline uint64_t VoxelKey(const VoxelCoord& c) { return PackVoxelKey(c.x, c.y, c.z); }

class VoxelHashIndex {
 public:
  static constexpr uint64_t kEmpty = ~uint64_t{0};

  explicit VoxelHashIndex(size_t expected_keys) {
    size_t capacity = 16;
    while (capacity < 2 * expected_keys) capacity *= 2;
    keys_.assign(capacity, kEmpty);
    values_.resize(capacity);
    mask_ = capacity - 1;
  }

  // The index stored for `key`, storing `value_if_new` when the key is new (*inserted says
  // which). The table grows when it would pass half full.
  int32_t FindOrInsert(uint64_t key, int32_t value_if_new, bool* inserted) {
    if (2 * (size_ + 1) > keys_.size()) Grow();
    for (size_t slot = Slot(key);; slot = (slot + 1) & mask_) {
      if (keys_[slot] == key) {
        *inserted = false;
        return values_[slot];
      }
      if (keys_[slot] == kEmpty) {
        keys_[slot] = key;
        values_[slot] = value_if_new;
        ++size_;
        *inserted = true;
        return value_if_new;
      }
    }
  }

  // The index stored for `key`, or -1.
  int32_t Find(uint64_t key) const {
    for (size_t slot = Slot(key);; slot = (slot + 1) & mask_) {
      if (keys_[slot] == key) return values_[slot];
      if (keys_[slot] == kEmpty) return -1;
    }
  }

 private:
  size_t Slot(uint64_t key) const {
    // Fibonacci hashing: the multiply mixes all 63 key bits into the high ones.
    return static_cast<size_t>((key * 0x9E3779B97F4A7C15ull) >> 32) & mask_;
  }

  void Grow() {
    std::vector<uint64_t> keys = std::move(keys_);
    std::vector<int32_t> values = std::move(values_);
    keys_.assign(2 * keys.size(), kEmpty);
    values_.resize(keys_.size());
    mask_ = keys_.size() - 1;
    for (size_t i = 0; i < keys.size(); ++i) {
      if (keys[i] == kEmpty) continue;
      size_t slot = Slot(keys[i]);
      while (keys_[slot] != kEmpty) slot = (slot + 1) & mask_;
      keys_[slot] = keys[i];
      values_[slot] = values[i];
    }
  }

  std::vector<uint64_t> keys_;
  std::vector<int32_t> values_;
  size_t mask_ = 0;
  size_t size_ = 0;
};

}  // namespace tether::registration
