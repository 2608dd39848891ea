#pragma once
// 2D occupancy grid in log-odds (Moravec & Elfes 1985; Thrun et al., Probabilistic Robotics,
// ch. 9): each ray marks the cells it crosses free and its end cell occupied through an inverse
// sensor model, l <- clamp(l + logit(p_meas) - logit(p_prior), l_min, l_max). The clamp (Yguel
// et al. 2007, as OctoMap does) keeps a cell able to change its mind after many observations.
// Within one scan a cell is updated once, occupied winning over free, so that the many rays of
// a dense scan near the sensor do not count as independent evidence. Grids of several sensors
// fuse by adding their evidence (log-odds minus prior): the Bayes filter under independent
// observations. Rays are traced with Bresenham's algorithm.
//
// Written as ROS map_server PGM + YAML: 254 free, 0 occupied, 205 unknown (trinary mode).

#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

namespace tether::mapping {

struct InverseSensorModel {
  double p_free = 0.4;       // a cell a ray passes through
  double p_occupied = 0.7;   // the cell a ray ends in
  double p_prior = 0.5;      // before any observation
  double p_clamp_min = 0.12;  // OctoMap's defaults (0.1192, 0.971)
  double p_clamp_max = 0.97;
};

// absl::InvalidArgument unless 0 < p_free < p_prior < p_occupied < 1 and the clamps bracket them.
absl::Status ValidateSensorModel(const InverseSensorModel& model);

double LogOdds(double p);
double Probability(double log_odds);

enum class CellState : uint8_t { kUnknown, kFree, kOccupied };

class OccupancyGrid2d {
 public:
  OccupancyGrid2d(double resolution_m, const InverseSensorModel& model);

  // One scan: rays from `origin` to each endpoint (map frame, metres). Endpoints flagged as
  // no-return (beyond range) clear their ray but mark nothing occupied.
  void InsertScan(const Eigen::Vector2d& origin, const std::vector<Eigen::Vector2d>& endpoints,
                  const std::vector<bool>& no_return = {});

  // One 3D scan (map frame): returns inside the slab z_min <= z <= z_max are obstacles; the
  // other rays clear their part inside the slab (up to where they leave it).
  void InsertScan3d(const Eigen::Vector3d& origin, const std::vector<Eigen::Vector3d>& points_map,
                    double z_min, double z_max);

  // Adds another grid's evidence (same resolution; InvalidArgument otherwise).
  absl::Status Fuse(const OccupancyGrid2d& other);

  Eigen::Vector2i CellOf(const Eigen::Vector2d& p) const;
  Eigen::Vector2d CellCentre(const Eigen::Vector2i& c) const;
  double LogOddsAt(const Eigen::Vector2i& c) const;  // the prior's where unobserved
  // Occupied above 0.65, free below 0.196 (map_server's thresholds), else unknown.
  CellState StateAt(const Eigen::Vector2i& c) const;
  bool Observed(const Eigen::Vector2i& c) const;

  // Bounds of the observed cells (inclusive); false when nothing was observed.
  bool Bounds(Eigen::Vector2i* lo, Eigen::Vector2i* hi) const;
  size_t ObservedCells() const { return cells_.size(); }
  double resolution() const { return resolution_; }
  const InverseSensorModel& model() const { return model_; }

  // PATH_STEM.pgm and PATH_STEM.yaml (image, resolution, origin, thresholds).
  absl::Status WriteMapServer(const std::string& path_stem) const;

 private:
  static uint64_t Key(const Eigen::Vector2i& c);
  static Eigen::Vector2i Unkey(uint64_t key);
  double resolution_;
  InverseSensorModel model_;
  double l_free_, l_occupied_, l_prior_, l_min_, l_max_;
  std::unordered_map<uint64_t, float> cells_;  // log-odds of observed cells
};

// A map_server map read back (for `tether render` and the tests).
struct MapServerMap {
  double resolution = 0.05;
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  // of the lower-left pixel
  int width = 0, height = 0;
  std::vector<uint8_t> pixels;  // row 0 is the top of the image (largest y)
};
absl::StatusOr<MapServerMap> ReadMapServer(const std::string& yaml_path);

}  // namespace tether::mapping
