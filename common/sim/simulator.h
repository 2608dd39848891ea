#pragma once
// `tether simulate`: robots drive routes through a procedural world while a 2D or 3D LiDAR
// scans it by ray casting and wheel odometry drifts. Seeded and deterministic: the same
// configuration writes the same bytes, whatever the thread count.
//
// Output folder:
//   world.ply                       triangle mesh of the world (for reconstruction checks)
//   robot_K/scans/NNNNNN.ply        binary PLY, sensor frame, per-point time offset (and ring)
//   robot_K/odometry.tum            wheel odometry, in the robot's own odom frame
//   robot_K/groundtruth.tum         T_world_base at each scan
//   robot_K/meta.json               sensor model, T_base_sensor, noise, seed, and the
//                                   ground-truth T_world_odom (unknown to the pipeline)

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry.h"

namespace tether::sim {

struct LidarModel {
  bool planar = false;
  // 3D spinning: `beams` rings over vertical_fov_deg, `columns` azimuths over 360 degrees.
  int beams = 16;
  double vertical_fov_deg = 30.0;
  // 2D: `columns` beams over horizontal_fov_deg, centred on the sensor's x axis.
  int columns = 1024;
  double horizontal_fov_deg = 360.0;
  double max_range_m = 50.0;
  double min_range_m = 0.3;
  double range_sigma_m = 0.02;
  double dropout_probability = 0.02;   // a return is lost
  double spurious_probability = 0.001; // a return at a random range (dust, reflections)
  double rate_hz = 10.0;
  // True: every point in the sensor frame at the scan's start (deskewed with the true motion,
  // as a driver with good odometry delivers it). False: in the sensor frame at the point's own
  // capture time, as the LiDAR measures it; the per-point time lets a consumer deskew.
  bool motion_compensated = true;
  Pose3 T_base_sensor;
};

// Standard 3D (16 x 1024, 360 x 30 degrees, 10 Hz, 1.0 m above the base) and 2D (1081 beams
// over 270 degrees, 0.25 degree steps, 30 m, 0.3 m above the base) sensors.
LidarModel Default3dLidar();
LidarModel Default2dLidar();

struct OdometryNoise {
  double translation_sigma_fraction = 0.02;  // of each increment's length
  double lateral_sigma_per_m = 0.005;
  double yaw_sigma_per_rad = 0.02;           // of each increment's rotation
  double yaw_sigma_per_m = 0.002;            // rad per metre travelled
  double yaw_bias_rad_per_s = 0.001;         // a slowly turning bias
};

struct SimulationConfig {
  std::string preset = "office";
  uint64_t seed = 1;
  int robots = 1;
  LidarModel lidar = Default3dLidar();
  OdometryNoise odometry;
  double speed_m_per_s = 1.0;
  int max_scans = 0;  // per robot; 0: until the route ends
  int moving_objects = 0;  // people walking through the scene (not in world.ply)
  int threads = 2;
};

struct RobotSummary {
  std::string folder;
  int scans = 0;
  size_t points = 0;
  double path_length_m = 0.0;
  double odometry_final_error_m = 0.0;  // drift of the odometry at the last scan
};

struct SimulationSummary {
  std::vector<RobotSummary> robots;
  double seconds = 0.0;
};

absl::StatusOr<SimulationSummary> Simulate(const SimulationConfig& config,
                                           const std::string& out_dir);

}  // namespace tether::sim
