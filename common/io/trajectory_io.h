#pragma once
// Readers for the trajectory and log formats users bring: TUM and KITTI trajectories, CARMEN
// logs (.clf, or .clf.bz2 read directly) and Freiburg relation files. Malformed input is an
// InvalidArgument naming the source and the line, never a crash.

#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry.h"

namespace tether::io {

struct StampedPose {
  double stamp_s = 0.0;
  Pose3 T_world_body;
};
using Trajectory = std::vector<StampedPose>;

// "stamp x y z qx qy qz qw" per line; '#' comments and blank lines are skipped.
absl::StatusOr<Trajectory> ReadTum(std::string_view text, std::string_view source);

// KITTI: 12 values per line (3x4 row-major [R | t]). Stamps from `times` (one per line) when
// given, else the line index.
absl::StatusOr<Trajectory> ReadKitti(std::string_view text, std::string_view source,
                                     std::string_view times = {});

// One KITTI line (no newline) for a pose, every number in its shortest exact form, so that
// ReadKitti gives the same pose back.
std::string FormatKittiPose(const Pose3& T);

// One laser reading of a CARMEN log (FLASER or ROBOTLASER1).
struct LaserScan {
  double stamp_s = 0.0;           // ipc timestamp
  double start_angle_rad = 0.0;   // relative to the robot's heading
  double angular_step_rad = 0.0;
  double max_range_m = 0.0;       // 0 when the log does not say
  std::vector<float> ranges_m;
  Pose3 T_world_laser;            // the log's laser pose
  Pose3 T_odom_robot;             // the robot's odometry at the scan
};

struct CarmenLog {
  std::vector<LaserScan> scans;
  Trajectory odometry;  // ODOM lines
  std::map<std::string, std::string> params;
};

absl::StatusOr<CarmenLog> ReadCarmen(std::string_view text, std::string_view source);

// Freiburg relations: "t1 t2 x y z roll pitch yaw", the true pose of t2 in the frame of t1.
struct Relation {
  double t1_s = 0.0;
  double t2_s = 0.0;
  Pose3 T_1_2;
};
absl::StatusOr<std::vector<Relation>> ReadRelations(std::string_view text,
                                                    std::string_view source);

// Reads a file whole; a name ending in .bz2 is decompressed.
absl::StatusOr<std::string> ReadFileMaybeCompressed(const std::string& path);

enum class TrajectoryFormat { kAuto, kTum, kKitti, kCarmen };

// True for the names CARMEN logs go by: .clf, .log, each optionally .bz2-compressed.
bool IsCarmenLogPath(const std::string& path);

// Loads a trajectory file: TUM, KITTI (with an optional times file), or the robot odometry
// at each laser scan of a CARMEN log. kAuto picks CARMEN for .clf/.clf.bz2, else TUM for
// 8 columns and KITTI for 12.
absl::StatusOr<Trajectory> LoadTrajectory(const std::string& path,
                                          TrajectoryFormat format = TrajectoryFormat::kAuto,
                                          const std::string& kitti_times_path = "");

// A rigid transform written as a 4x4 row-major matrix (16 numbers; the rotation block is
// re-orthonormalised), as registration truth files are.
absl::StatusOr<Pose3> ReadTransformFile(const std::string& path);

// Roll-pitch-yaw (x-y-z fixed axes, as ROS and the relations files use) to a rotation.
Eigen::Quaterniond QuaternionFromRpy(double roll, double pitch, double yaw);
Eigen::Vector3d RpyFromQuaternion(const Eigen::Quaterniond& q);

}  // namespace tether::io
