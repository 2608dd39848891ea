#pragma once
// The standard SLAM accuracy metrics on stamped trajectories:
//  - ATE: position errors after the rigid (or similarity) motion that best aligns the estimate
//    to the ground truth (Umeyama 1991), in SE(3) or, for planar runs, SE(2);
//  - RPE, KITTI style: relative pose error over path segments of fixed lengths, translation in
//    percent of the length and rotation in degrees per 100 m (Geiger et al., CVPR 2012);
//  - the Freiburg relations metric (Kuemmerle et al., Autonomous Robots 2009).

#include <cstddef>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/io/trajectory_io.h"

namespace tether::eval {

struct Statistics {
  double rmse = 0.0, mean = 0.0, median = 0.0, std_dev = 0.0, max = 0.0;
  double p90 = 0.0;  // 90th percentile (nearest rank)
  size_t count = 0;
};
Statistics Summarize(std::vector<double> values);

// Matching by time needs distinct stamps. Real recordings repeat some (sensor clocks jitter),
// and the poses at one stamp cannot be told apart by time: the first of each is kept, the
// others removed. Returns how many were removed.
size_t KeepFirstPoseAtEachStamp(io::Trajectory* trajectory);

// Pairs (estimate index, ground-truth index) whose stamps are nearest neighbours within
// tolerance_s; estimate poses without a partner are counted.
struct Association {
  std::vector<std::pair<size_t, size_t>> pairs;
  size_t unmatched = 0;
};
Association AssociateByStamp(const io::Trajectory& estimate, const io::Trajectory& truth,
                             double tolerance_s);

struct AlignOptions {
  bool planar = false;      // SE(2) / Sim(2) about z instead of SE(3) / Sim(3)
  bool with_scale = false;  // similarity alignment (monocular-style estimates)
};

struct AteResult {
  Statistics translation_m;
  Statistics rotation_deg;
  Pose3 T_truth_estimate;  // the alignment applied to the estimate
  double scale = 1.0;
  size_t matched = 0;
  size_t unmatched = 0;
};
absl::StatusOr<AteResult> ComputeAte(const io::Trajectory& estimate, const io::Trajectory& truth,
                                     const Association& association, const AlignOptions& options);

struct RpeSegment {
  double length_m = 0.0;
  size_t count = 0;
  double translation_percent = 0.0;  // mean over the segments of this length
  double rotation_deg_per_100m = 0.0;
};
struct RpeResult {
  std::vector<RpeSegment> by_length;
  double translation_percent = 0.0;  // mean over every segment of every length
  double rotation_deg_per_100m = 0.0;
  size_t segments = 0;
};
// Segments start every `stride` matched poses; lengths are measured along the ground truth.
RpeResult ComputeKittiRpe(const io::Trajectory& estimate, const io::Trajectory& truth,
                          const Association& association, const std::vector<double>& lengths_m,
                          size_t stride = 10);

struct RelationsResult {
  Statistics translation_m;
  Statistics rotation_deg;
  size_t matched = 0;
  size_t total = 0;
};
// For each relation, the estimate's poses nearest to t1 and t2 (within tolerance_s) give
// delta = [x y z roll pitch yaw](est^-1(t1) est(t2)) - the same of the truth, angles wrapped;
// the errors are |delta_xyz| in metres and |delta_rpy| in degrees.
RelationsResult ComputeRelationsError(const io::Trajectory& estimate,
                                      const std::vector<io::Relation>& relations,
                                      double tolerance_s = 0.1);

}  // namespace tether::eval
