#pragma once
// A truncated signed distance field (Curless & Levoy 1996) on sparse OpenVDB grids, integrated
// ray by ray as VDBFusion does: for each point p seen from the sensor origin o at range d, the
// voxels along the ray within the truncation band get the projective signed distance
// sdf(v) = d - (v - o) . (p - o) / d, clamped to [-trunc, trunc] and averaged with the voxel's
// earlier observations (weight 1 each, capped). With space carving the whole ray from the
// sensor is updated, so that free space erases stale surfaces. The mesh is the zero level set
// by marching cubes; an optional total-variation (ROF) regularisation smooths the field first,
// as the seed's TSDF pipeline does. OpenVDB stays inside tsdf_volume.cc.

#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "common/geometry.h"
#include "common/io/mesh_io.h"

namespace tether::mapping {

struct TsdfConfig {
  double voxel_m = 0.1;
  double truncation_m = 0.3;
  bool space_carving = false;
  double min_range_m = 0.0;   // closer returns are ignored (the robot itself)
  double max_range_m = 0.0;   // 0: no limit
  float max_weight = 100.0f;  // the running average forgets beyond this many observations
};

struct TsdfStats {
  uint64_t scans = 0;
  uint64_t points = 0;
  uint64_t voxel_updates = 0;
  uint64_t active_voxels = 0;
  uint64_t memory_bytes = 0;  // both grids, as OpenVDB counts them
};

struct TvConfig {
  double lambda = 20.0;  // data fidelity: larger keeps closer to the measured field
  int iterations = 50;
};

class TsdfVolume {
 public:
  explicit TsdfVolume(const TsdfConfig& config);
  ~TsdfVolume();
  TsdfVolume(const TsdfVolume&) = delete;
  TsdfVolume& operator=(const TsdfVolume&) = delete;

  // Points in the sensor frame; T_map_sensor places the sensor in the map.
  void Integrate(const std::vector<Eigen::Vector3f>& points_sensor, const Pose3& T_map_sensor);

  // Weighted ROF denoising of the observed voxels,
  //   min_u  sum_i |grad u|_i + lambda / 2 * sum_i (u_i - f_i)^2,  u, f in units of trunc,
  // by Chambolle & Pock's primal-dual iterations (tau = sigma = 1 / sqrt(12), the bound of the
  // 3D forward-difference gradient), with Neumann boundaries at the edge of the observed set.
  void Regularize(const TvConfig& tv);

  // The zero level set over voxels observed at least `min_weight` times (map frame, metres).
  io::TriangleMesh ExtractMesh(float min_weight = 1.0f) const;

  // Signed distance and weight at a map point's voxel; weight 0 where never observed.
  std::pair<float, float> Sample(const Eigen::Vector3d& p_map) const;

  TsdfStats Stats() const;
  const TsdfConfig& config() const { return config_; }

 private:
  struct Grids;
  TsdfConfig config_;
  std::unique_ptr<Grids> grids_;
  uint64_t scans_ = 0, points_ = 0, voxel_updates_ = 0;
};

}  // namespace tether::mapping
