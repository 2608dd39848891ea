#pragma once
// Loop-closure candidates and their verification, per trajectory, as the seed design describes
// them: three proximity filters on the keyframes — time sampling (every S-th keyframe),
// Euclidean distance below E between the current pose estimates (with a minimum separation
// along the path, so that a robot does not close a loop with its own recent past), and view
// overlap above O (voxel overlap of the two clouds placed by those estimates) — then each
// surviving candidate is verified by registration, coarse then fine, and becomes a loop edge
// with the registration's information. The backend decides what survives relaxation.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "common/geometry.h"
#include "common/graph/pose_graph.h"
#include "frontend/loops/correlative_matcher.h"
#include "frontend/registration/registration.h"

namespace tether::loops {

// Every default below was chosen by a study; the studies are in docs/tuning.md, "Loop closure".
struct LoopClosureConfig {
  bool enabled = true;
  int sample_every = 1;             // S: candidate keyframes are every S-th one
  double max_distance_m = 5.0;      // E: between the current estimates of the two keyframes
  double min_separation_m = 10.0;   // path length between them
  double min_view_overlap = 0.45;   // O: fraction of voxels the two clouds share (0: no filter)
  double overlap_voxel_m = 0.5;
  // Candidates accepted per new keyframe, best O first.
  int max_verified = 3;
  // Candidates tried per new keyframe on planar trajectories: a refused one lets the next best
  // be tried until max_verified are accepted. 3D trajectories try max_verified only.
  int planar_max_attempts = 6;
  // Verification: the fine registration must converge and see this much of the query
  // keyframe (its 5 cm voxels: less than of the raw scan, whose near walls are denser) within
  // its correspondence distance. This is the planar bar.
  double min_verified_overlap = 0.6;
  // Planar loop registrations that end without converging are judged like the rest (overlap,
  // correction, then the backend): point-to-line ICP on laser scans often ends in a creep or a
  // short cycle of sub-millimetre steps. 3D ones must converge.
  bool accept_unconverged_planar = true;
  // The proximity candidates' bar on 3D trajectories.
  double min_verified_overlap_3d = 0.6;
  // Verification may also ask this share of the query's points to lie on the candidate's
  // surfaces, within surface_tolerance_m (registration::SurfaceAgreement; 0: not asked).
  // Proximity closures do not: their candidates are where the estimates put them. Place
  // recognition does (PlaceRecognitionConfig::min_surface_agreement).
  double min_surface_agreement = 0.0;
  double surface_tolerance_m = 0.05;  // a few times a LiDAR's range noise (1 cm simulated)
  // A degenerate registration (alignability below the registration's degenerate_ratio: a
  // corridor's axis, or the height where a 3D scan sees walls only) is accepted with its
  // translation along the unobserved direction taken from the guess and its information there
  // replaced by the guess's, sigma = the search radius; refused when false.
  bool accept_degenerate = true;
  // The same for planar scans: refused. A degenerate laser closure keeps the estimates' drift
  // along the corridor's axis, within its stated sigma there but beyond any bar on the whole
  // relative pose, and the graph gains little from it.
  bool accept_degenerate_planar = false;
  double coarse_correspondence_m = 2.0;  // first pass, from the estimates' relative pose
  // Beyond E, place recognition and the drift search may still close a loop within the
  // trajectory, but only with keyframes the drift could have moved that far: within
  // E + max_drift_per_m x the path length between them (a look-alike room farther off is not
  // a revisit). A recognised place's closure must also lie within max_drift_per_m x the path
  // of the estimates' relative pose (UnexplainedByDrift): a look-alike room registers as well
  // as a revisit.
  double max_drift_per_m = 0.1;
  // Planar trajectories, after drift: every drift_search_every-th keyframe is also
  // matched against submaps of the trajectory's older keyframes (blocks of submap_keyframes
  // consecutive ones, stitched by their estimates) by correlative search over +- the window
  // (correlative_matcher.h), the nearest drift_max_submaps submaps within reach of the drift
  // bound above; the best match that reaches the score is verified by registration against
  // the submap like any candidate, with drift_min_verified_overlap.
  bool drift_search = true;
  int drift_search_every = 2;  // every n-th keyframe searches
  // Planar trajectories: every loop closure comes from the submap search, run at every
  // keyframe, and none from registering proximity candidates from the estimates' guess (which
  // in a corridor of look-alike doors converges to the nearest alignment, not the best one):
  // the best-scoring correlative matches are verified (submap_matches_verified). False:
  // proximity candidates registered from the estimates, and the submap search on every
  // drift_search_every-th keyframe.
  bool planar_submaps_only = true;
  // How many of the reachable submaps' correlative matches, best score first, are verified:
  // below the best, look-alikes (ACES, 3: one closure 17 m off kept).
  int submap_matches_verified = 1;
  int submap_keyframes = 15;
  int drift_max_submaps = 8;
  double drift_min_verified_overlap = 0.85;
  double drift_max_correction_m = 1.0;  // registration may move the correlative match this far
  CorrelativeMatchConfig correlative;
};

struct LoopKeyframe {
  uint64_t id = 0;
  int64_t stamp_ns = 0;
  Pose3 T_map_odometry;  // the frontend's odometry estimate
  double path_length_m = 0.0;  // travelled from the trajectory's start
  std::vector<Eigen::Vector3d> points_base;  // downsampled keyframe cloud
};

struct LoopCandidate {
  uint64_t from_id = 0;  // the older keyframe
  uint64_t to_id = 0;    // the new one
  double distance_m = 0.0;
  double view_overlap = 0.0;
  bool verified = false;  // false: verification refused it, `reason` says why
  std::string reason;
  registration::RegistrationResult registration;  // T_target_source = T_from_to
  graph::Edge edge;  // when verified: kind loop, id from the endpoints
};

// Loop edges get ids with the top bit set, derived from their endpoints: no clash with the
// node-derived odometry edge ids, and a retried search writes the same id.
uint64_t LoopEdgeId(uint64_t from_id, uint64_t to_id);

// The check every closure passes, proximity-found or recognised: the query keyframe registered
// to the candidate's cloud from a guess, coarse then fine; verified when it converges (planar:
// see LoopClosureConfig::accept_unconverged_planar), sees
// config.min_verified_overlap of the query and moves the guess by at most `max_correction_m`
// (a degenerate one: see LoopClosureConfig::accept_degenerate). When verified, `edge` (from =
// candidate, to = query, of `kind`) carries the registration with its information.
struct Verification {
  bool verified = false;
  std::string reason;
  registration::RegistrationResult registration;
  double surface_agreement = -1.0;  // when config.min_surface_agreement asked for it
  graph::Edge edge;
};
// The candidate's cloud is seen from `candidate_viewpoint` (its sensor's position in its base
// frame: another robot's mount), from the query's (registration.viewpoint) when absent.
Verification VerifyClosure(const registration::PreparedCloud& query, uint64_t query_id,
                           const std::vector<Eigen::Vector3d>& candidate_points_base,
                           uint64_t candidate_id, const Pose3& T_candidate_query,
                           double max_correction_m, graph::EdgeKind kind,
                           const LoopClosureConfig& config,
                           const registration::RegistrationConfig& registration,
                           const std::optional<Eigen::Vector3d>& candidate_viewpoint = std::nullopt);

class LoopCloser {
 public:
  // `registration`: the trajectory's keyframe registration settings (planar or 3D).
  LoopCloser(const LoopClosureConfig& config, const registration::RegistrationConfig& registration);

  // Keyframes arrive in order; the last one added is the query of Search.
  void AddKeyframe(LoopKeyframe keyframe);
  size_t size() const { return keyframes_.size(); }

  // Candidates for the newest keyframe that pass S, E and O, verified best-first.
  // `optimized`: the backend's latest poses by node id (keyframes it has not optimised yet are
  // placed by odometry from the latest one it has).
  std::vector<LoopCandidate> Search(const std::unordered_map<uint64_t, Pose3>& optimized) const;

  // The keyframes the newest one may close a loop with that Search cannot reach: far enough
  // along the path, farther than E by the current estimates (the drift is too large for
  // proximity) but not farther than drift could explain (max_drift_per_m). Place recognition
  // may still find them.
  std::unordered_set<uint64_t> BeyondProximity(const std::unordered_map<uint64_t, Pose3>& optimized) const;

  // A closure of the newest keyframe found without a proximity prior (place recognition),
  // registered as T_candidate_query, is a revisit only if drift explains how far it lies from
  // the current estimates' relative pose: within max_drift_per_m x the path between the two.
  // A look-alike room a few metres off registers as well as a revisit would, and its closure
  // disagrees with the estimates by those metres over a short path. Returns why not, or
  // nothing when drift explains it (or the candidate is not one of this trajectory's).
  std::optional<std::string> UnexplainedByDrift(uint64_t candidate_id, const Pose3& T_candidate_query,
                                                const std::unordered_map<uint64_t, Pose3>& optimized) const;

 private:
  std::vector<Pose3> CurrentEstimates(const std::unordered_map<uint64_t, Pose3>& optimized) const;
  double ViewOverlap(size_t query, size_t candidate, const Pose3& T_query_candidate) const;
  // The drift search of the newest keyframe (see LoopClosureConfig::drift_search).
  std::vector<LoopCandidate> SearchSubmaps(const std::vector<Pose3>& estimates,
                                           const registration::PreparedCloud& query_cloud) const;
  struct Submap {
    size_t first = 0;                           // keyframe index of its first keyframe
    size_t anchor = 0;                          // keyframe index; the submap's frame
    std::vector<Pose3> T_anchor_keyframes;      // first, first + 1, ... as stitched
    std::vector<Eigen::Vector3d> points_anchor;  // every keyframe's points in that frame
    std::unique_ptr<LikelihoodGrid> grid;
    uint64_t last_used = 0;
  };
  const Submap& SubmapOf(size_t block, const std::vector<Pose3>& estimates) const;


  LoopClosureConfig config_;
  registration::RegistrationConfig registration_;
  std::vector<LoopKeyframe> keyframes_;
  std::vector<std::vector<uint64_t>> voxels_;  // sorted voxel keys of each keyframe, base frame
  // Built on first use, the most recently used kept (a trajectory is searched by one worker
  // at a time).
  mutable std::unordered_map<size_t, Submap> submaps_;
  mutable uint64_t submap_clock_ = 0;
};

}  // namespace tether::loops
