#include "common/mapping/octree_map.h"

#include <cmath>
#include <iostream>

#include <octomap/OcTree.h>

#include "absl/strings/str_cat.h"

namespace tether::mapping {

struct OctreeMap::Impl {
  explicit Impl(double resolution) : tree(resolution) {}
  octomap::OcTree tree;
  double max_range = -1.0;
};

OctreeMap::OctreeMap(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
OctreeMap::~OctreeMap() = default;

absl::StatusOr<std::unique_ptr<OctreeMap>> OctreeMap::Create(double resolution_m,
                                                             const InverseSensorModel& model,
                                                             double max_range_m) {
  if (auto s = ValidateSensorModel(model); !s.ok()) return s;
  if (std::abs(model.p_prior - 0.5) > 1e-9) {
    return absl::InvalidArgumentError("OctoMap keeps a prior of 0.5; use --prior 0.5 for octrees");
  }
  if (!(resolution_m > 0)) return absl::InvalidArgumentError("the octree resolution must be > 0");
  auto impl = std::make_unique<Impl>(resolution_m);
  impl->tree.setProbHit(model.p_occupied);
  impl->tree.setProbMiss(model.p_free);
  impl->tree.setClampingThresMin(model.p_clamp_min);
  impl->tree.setClampingThresMax(model.p_clamp_max);
  impl->max_range = max_range_m;
  return std::unique_ptr<OctreeMap>(new OctreeMap(std::move(impl)));
}

void OctreeMap::InsertScan(const Eigen::Vector3d& origin, const std::vector<Eigen::Vector3d>& points_map) {
  octomap::Pointcloud cloud;
  cloud.reserve(points_map.size());
  for (const auto& p : points_map) cloud.push_back(float(p.x()), float(p.y()), float(p.z()));
  // Discretised insertion: each cell once per scan, occupied winning over free.
  impl_->tree.insertPointCloud(cloud, octomap::point3d(float(origin.x()), float(origin.y()), float(origin.z())),
                               impl_->max_range, /*lazy_eval=*/false, /*discretize=*/true);
}

double OctreeMap::Probability(const Eigen::Vector3d& p) const {
  const octomap::OcTreeNode* node = impl_->tree.search(p.x(), p.y(), p.z());
  return node ? node->getOccupancy() : 0.5;
}

OctreeStats OctreeMap::Stats() const {
  OctreeStats s;
  for (auto it = impl_->tree.begin_leafs(); it != impl_->tree.end_leafs(); ++it) {
    ++s.leaves;
    if (impl_->tree.isNodeOccupied(*it)) ++s.occupied_leaves;
  }
  s.memory_bytes = impl_->tree.memoryUsage();
  return s;
}

absl::Status OctreeMap::WriteBinary(const std::string& path) const {
  // The library reports progress on std::cout; keep the tool's output its own.
  std::streambuf* saved = std::cout.rdbuf(nullptr);
  const bool written = impl_->tree.writeBinaryConst(path);
  std::cout.rdbuf(saved);
  if (!written) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot write the octree"));
  return absl::OkStatus();
}

}  // namespace tether::mapping
