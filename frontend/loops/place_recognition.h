#pragma once
// Place recognition for closures that proximity cannot find: between robots whose frames are
// unknown to each other, or within one robot after large drift. Scan Context (Kim & Kim,
// IROS 2018): a keyframe cloud (base frame) becomes a rings x sectors polar grid around the
// robot, each bin holding the height of its highest point (3D, within a band of heights that
// leaves out floor and ceiling) or whether it holds a return (planar scans). Its ring key, the share of occupied bins per
// ring, does not change when the robot turns: it ranks the map's keyframes cheaply; the best
// by ring key are compared in full at every column shift (mean cosine distance of the
// non-empty columns), and the best shift is the yaw between the two keyframes, the guess that
// seeds verification by registration.

#include <cstdint>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include <Eigen/Core>

namespace tether::loops {

struct PlaceRecognitionConfig {
  bool enabled = true;
  int rings = 20;
  int sectors = 60;
  double max_radius_m = 20.0;
  // Only points in this band of base-frame heights count: indoors the floor and the ceiling
  // are hit at the same ranges everywhere and would make every place look alike.
  double min_height_m = 0.25;
  double max_height_m = 2.5;
  int ring_key_candidates = 10;  // ranked by ring key, then compared in full (per pool:
                                 // other trajectories, and the query's own)
  double max_distance = 0.3;     // Scan Context distance (0: identical, 1: unrelated)
  int max_verified = 2;          // matches verified per new keyframe, best first: of other
                                 // trajectories, and as many of its own
  double max_correction_m = 3.0; // the registration may move the yaw-only guess this far
  // A recognised place has no proximity prior to back it: its registration must see more of
  // the query keyframe than a proximity closure's (LoopClosureConfig::min_verified_overlap).
  double min_verified_overlap = 0.85;
  // ... and this share of its points must lie on the candidate's surfaces
  // (LoopClosureConfig::min_surface_agreement, within 5 cm): overlap within a metre lets a
  // corridor shifted by a few doors or turned end for end through; this does not (the study:
  // docs/tuning.md, "Place recognition").
  double min_surface_agreement = 0.8;
};

struct ScanContext {
  Eigen::MatrixXf bins;      // rings x sectors
  Eigen::VectorXf ring_key;  // rings
  bool planar = false;
};

ScanContext MakeScanContext(const std::vector<Eigen::Vector3d>& points_base, bool planar,
                            const PlaceRecognitionConfig& config);

// Distance in [0, 1] at the best column shift, and that shift as the yaw of b's frame in a's
// (the rotation that maps b's bins onto a's).
struct ScanContextMatch {
  double distance = 1.0;
  double yaw_rad = 0.0;
};
ScanContextMatch CompareScanContexts(const ScanContext& a, const ScanContext& b);

struct PlaceMatch {
  uint64_t node_id = 0;
  std::string trajectory;
  double distance = 1.0;
  double yaw_rad = 0.0;  // of the query's base frame in the match's
};

// The keyframes of one map; not thread-safe (the caller holds a lock).
class PlaceIndex {
 public:
  explicit PlaceIndex(const PlaceRecognitionConfig& config) : config_(config) {}
  // A node already indexed is left as it is.
  void Add(uint64_t node_id, const std::string& trajectory, ScanContext descriptor);
  bool Contains(uint64_t node_id) const { return index_of_.count(node_id) > 0; }
  size_t size() const { return entries_.size(); }
  // Matches below config.max_distance, best first, among other trajectories' keyframes and
  // those of the query's own trajectory named in `own_admitted` (the ones its loop closer
  // cannot reach by proximity: see LoopCloser::BeyondProximity).
  std::vector<PlaceMatch> Query(const ScanContext& descriptor, const std::string& trajectory,
                                const std::unordered_set<uint64_t>& own_admitted = {}) const;

 private:
  struct Entry {
    uint64_t node_id;
    std::string trajectory;
    ScanContext descriptor;
  };
  PlaceRecognitionConfig config_;
  std::vector<Entry> entries_;
  std::unordered_map<uint64_t, size_t> index_of_;
};

}  // namespace tether::loops
