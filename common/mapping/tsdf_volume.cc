#include "common/mapping/tsdf_volume.h"

#include <algorithm>
#include <cmath>
#include <mutex>

#include <openvdb/openvdb.h>

#include "common/mapping/marching_cubes.h"

namespace tether::mapping {

struct TsdfVolume::Grids {
  openvdb::FloatGrid::Ptr sdf;
  openvdb::FloatGrid::Ptr weight;
};

namespace {

void InitializeOpenVdbOnce() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

// Visits the voxels (centres on the integer lattice, in voxel units) that the segment from a to
// b crosses, in order: Amanatides & Woo's traversal.
template <typename Visit>
void TraverseSegment(const Eigen::Vector3d& a, const Eigen::Vector3d& b, Visit&& visit) {
  const Eigen::Vector3d d = b - a;
  Eigen::Vector3i cell, step;
  Eigen::Vector3d t_max, t_delta;
  for (int k = 0; k < 3; ++k) {
    cell[k] = static_cast<int>(std::floor(a[k] + 0.5));
    if (d[k] > 0) {
      step[k] = 1;
      t_delta[k] = 1.0 / d[k];
      t_max[k] = (cell[k] + 0.5 - a[k]) / d[k];
    } else if (d[k] < 0) {
      step[k] = -1;
      t_delta[k] = -1.0 / d[k];
      t_max[k] = (cell[k] - 0.5 - a[k]) / d[k];
    } else {
      step[k] = 0;
      t_delta[k] = t_max[k] = std::numeric_limits<double>::infinity();
    }
  }
  const Eigen::Vector3i last(static_cast<int>(std::floor(b.x() + 0.5)),
                             static_cast<int>(std::floor(b.y() + 0.5)),
                             static_cast<int>(std::floor(b.z() + 0.5)));
  // A segment of n voxels crosses at most n - 1 + 3 boundaries; the bound guards rounding.
  const int max_steps = static_cast<int>(d.cwiseAbs().sum()) + 4;
  for (int i = 0; i <= max_steps; ++i) {
    visit(cell);
    if (cell == last) return;
    int k = 0;
    if (t_max[1] < t_max[k]) k = 1;
    if (t_max[2] < t_max[k]) k = 2;
    if (t_max[k] > 1.0) return;
    cell[k] += step[k];
    t_max[k] += t_delta[k];
  }
}

}  // namespace

TsdfVolume::TsdfVolume(const TsdfConfig& config) : config_(config), grids_(new Grids) {
  InitializeOpenVdbOnce();
  const auto transform = openvdb::math::Transform::createLinearTransform(config.voxel_m);
  grids_->sdf = openvdb::FloatGrid::create(static_cast<float>(config.truncation_m));
  grids_->sdf->setTransform(transform);
  grids_->sdf->setGridClass(openvdb::GRID_LEVEL_SET);
  grids_->weight = openvdb::FloatGrid::create(0.0f);
  grids_->weight->setTransform(transform);
}

TsdfVolume::~TsdfVolume() = default;

void TsdfVolume::Integrate(const std::vector<Eigen::Vector3f>& points_sensor,
                           const Pose3& T_map_sensor) {
  auto sdf = grids_->sdf->getAccessor();
  auto weight = grids_->weight->getAccessor();
  const double voxel = config_.voxel_m, trunc = config_.truncation_m;
  const Eigen::Vector3d origin = T_map_sensor.translation;
  const Eigen::Matrix3d R = T_map_sensor.rotation.toRotationMatrix();
  const float max_weight = config_.max_weight > 0 ? config_.max_weight : std::numeric_limits<float>::max();
  for (const Eigen::Vector3f& q : points_sensor) {
    const Eigen::Vector3d ray = R * q.cast<double>();
    const double range = ray.norm();
    if (!std::isfinite(range) || range <= config_.min_range_m ||
        (config_.max_range_m > 0 && range > config_.max_range_m)) {
      continue;
    }
    const Eigen::Vector3d dir = ray / range;
    const double start = config_.space_carving ? 0.0 : std::max(0.0, range - trunc);
    const Eigen::Vector3d a = (origin + start * dir) / voxel;
    const Eigen::Vector3d b = (origin + (range + trunc) * dir) / voxel;
    TraverseSegment(a, b, [&](const Eigen::Vector3i& cell) {
      const openvdb::Coord ijk(cell.x(), cell.y(), cell.z());
      const Eigen::Vector3d centre = voxel * cell.cast<double>();
      const double distance = range - (centre - origin).dot(dir);
      if (distance < -trunc) return;
      const float observed = static_cast<float>(std::min(distance, trunc));
      const float w = weight.getValue(ijk);
      const float updated = (sdf.getValue(ijk) * w + observed) / (w + 1.0f);
      sdf.setValue(ijk, w > 0 ? updated : observed);
      weight.setValue(ijk, std::min(w + 1.0f, max_weight));
      ++voxel_updates_;
    });
    ++points_;
  }
  ++scans_;
}

void TsdfVolume::Regularize(const TvConfig& tv) {
  if (tv.iterations <= 0) return;
  const double trunc = config_.truncation_m;
  // Index the observed voxels; neighbours through an index grid (-1 where unobserved).
  std::vector<openvdb::Coord> coords;
  openvdb::Int32Grid::Ptr index_grid = openvdb::Int32Grid::create(-1);
  auto index = index_grid->getAccessor();
  std::vector<float> f;
  {
    auto sdf = grids_->sdf->getConstAccessor();
    for (auto it = grids_->weight->cbeginValueOn(); it; ++it) {
      if (*it <= 0) continue;
      index.setValue(it.getCoord(), static_cast<int32_t>(coords.size()));
      coords.push_back(it.getCoord());
      f.push_back(static_cast<float>(sdf.getValue(it.getCoord()) / trunc));
    }
  }
  const size_t n = coords.size();
  std::vector<std::array<int32_t, 3>> plus(n), minus(n);
  for (size_t i = 0; i < n; ++i) {
    for (int a = 0; a < 3; ++a) {
      openvdb::Coord up = coords[i], down = coords[i];
      up[a] += 1;
      down[a] -= 1;
      plus[i][a] = index.getValue(up);
      minus[i][a] = index.getValue(down);
    }
  }
  index_grid.reset();
  std::vector<float> u = f, u_bar = f, u_old(n);
  std::vector<std::array<float, 3>> p(n, {0.f, 0.f, 0.f});
  const float tau = static_cast<float>(1.0 / std::sqrt(12.0)), sigma = tau;
  const float lambda = static_cast<float>(tv.lambda);
  for (int iteration = 0; iteration < tv.iterations; ++iteration) {
    for (size_t i = 0; i < n; ++i) {
      float norm2 = 0;
      for (int a = 0; a < 3; ++a) {
        const float grad = plus[i][a] >= 0 ? u_bar[plus[i][a]] - u_bar[i] : 0.0f;
        p[i][a] += sigma * grad;
        norm2 += p[i][a] * p[i][a];
      }
      const float scale = 1.0f / std::max(1.0f, std::sqrt(norm2));
      for (int a = 0; a < 3; ++a) p[i][a] *= scale;
    }
    u_old = u;
    for (size_t i = 0; i < n; ++i) {
      // div p = -grad^T p for forward differences with Neumann boundaries.
      float div = 0;
      for (int a = 0; a < 3; ++a) {
        if (plus[i][a] >= 0) div += p[i][a];
        if (minus[i][a] >= 0) div -= p[minus[i][a]][a];
      }
      u[i] = (u[i] + tau * div + tau * lambda * f[i]) / (1.0f + tau * lambda);
      u_bar[i] = 2.0f * u[i] - u_old[i];
    }
  }
  auto sdf = grids_->sdf->getAccessor();
  for (size_t i = 0; i < n; ++i) {
    sdf.setValue(coords[i], static_cast<float>(std::clamp(u[i], -1.0f, 1.0f) * trunc));
  }
}

io::TriangleMesh TsdfVolume::ExtractMesh(float min_weight) const {
  std::vector<Eigen::Vector3i> cubes;
  for (auto it = grids_->weight->cbeginValueOn(); it; ++it) {
    if (*it >= min_weight) cubes.emplace_back(it.getCoord().x(), it.getCoord().y(), it.getCoord().z());
  }
  auto sdf = grids_->sdf->getConstAccessor();
  auto weight = grids_->weight->getConstAccessor();
  const auto value = [&](const Eigen::Vector3i& c, float* v) {
    const openvdb::Coord ijk(c.x(), c.y(), c.z());
    if (weight.getValue(ijk) < min_weight) return false;
    *v = sdf.getValue(ijk);
    return true;
  };
  // A Euclidean distance changes by at most one voxel along an edge, but the projective one
  // grows as 1 / cos(incidence) on surfaces seen at grazing angles (the floor far from the
  // sensor), so only a jump of half the band or more marks the seam between free space
  // (+trunc) and a surface observed from elsewhere.
  return ExtractZeroSurface(cubes, value, config_.voxel_m, Eigen::Vector3d::Zero(),
                            config_.truncation_m);
}

std::pair<float, float> TsdfVolume::Sample(const Eigen::Vector3d& p_map) const {
  const Eigen::Vector3d g = p_map / config_.voxel_m;
  const openvdb::Coord ijk(static_cast<int>(std::floor(g.x() + 0.5)),
                           static_cast<int>(std::floor(g.y() + 0.5)),
                           static_cast<int>(std::floor(g.z() + 0.5)));
  return {grids_->sdf->getConstAccessor().getValue(ijk),
          grids_->weight->getConstAccessor().getValue(ijk)};
}

TsdfStats TsdfVolume::Stats() const {
  TsdfStats stats;
  stats.scans = scans_;
  stats.points = points_;
  stats.voxel_updates = voxel_updates_;
  stats.active_voxels = grids_->weight->activeVoxelCount();
  stats.memory_bytes = grids_->sdf->memUsage() + grids_->weight->memUsage();
  return stats;
}

}  // namespace tether::mapping
