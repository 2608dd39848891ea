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

// S, E and O come from bench/loop_parameters.sh over the seed's grid (S = 1..4, E = 1..5 m,
// O = none/45/50/55 %) on a simulated 2D office run (seed 3, 158 m): ATE fell with E, from
// 0.05-0.06 m at E = 1 m to 0.014 m at E = 5 m for S = 1 or 2; O = 45 % matched no filter
// and did best at (1, 5 m): 0.0137 m, with 302 of 581 candidates verified. O = 50 % or more
// cut true revisits and cost accuracy (0.047 m at E = 5 m). On 3D runs (`bench/loop_recall_runs.sh
// build 3d "3 5 7 9 11" 2 "--loop-overlap O"`, two or three replays each) O = 0.45 / 0.40 /
// 0.35: seed 5's recall 87 / 92 / 95 % (its misses: revisits whose voxels, placed by the true
// pose, share 0.37-0.45), but seed 3's precision 99.5 / 98.8 / 98.8 % (scan 155 closed with 914,
// 917 and 920 instead of 914 alone, 2.2-3.1 deg off in roll and pitch) and ATE 0.043 / 0.047 /
// 0.047 m; seeds 7 / 9 / 11 within 0.002 m. With the 3D registration pairing only surfaces
// that face the same way (odometry/keyframe_odometry.cc), 0.45 / 0.40 / 0.35: precision 100 %
// at each, seed 5's recall strict / any partner 85 / 90, 87 / 95, 87 / 92 %, seed 7's 97 / 95.5
// / 95.5 % with ATE 0.013 / 0.009-0.011 / 0.009 m, the rest within 0.001 m. 0.45 kept for both
// (the planar study's; one O serves both).
struct LoopClosureConfig {
  bool enabled = true;
  int sample_every = 1;             // S: candidate keyframes are every S-th one
  double max_distance_m = 5.0;      // E: between the current estimates of the two keyframes
  double min_separation_m = 10.0;   // path length between them
  double min_view_overlap = 0.45;   // O: fraction of voxels the two clouds share (0: no filter)
  double overlap_voxel_m = 0.5;
  // Candidates accepted per new keyframe, best O first. With 5 (3 / 5 / 8 measured): 2D office
  // recall seed 3 65 / 68 / 69 %, seed 5 38 / 40 %, ACES 0.055 / 0.054 m, but the 3D office
  // demo run's ATE 0.025 -> 0.040 m (more slightly-off loops verified and kept).
  int max_verified = 3;
  // Candidates tried per new keyframe on planar trajectories: a refused one lets the next best
  // be tried until max_verified are accepted. The refused are mostly keyframes 3-5 m off in
  // the same room (registered overlap under 0.7), with a nearer one further down the list. 2D
  // office runs (bench/loop_recall): recall of revisits closed to any earlier keyframe 84 ->
  // 90 % (seed 3) and 66 -> 70 % (seed 5), ATE unchanged (0.011 / 0.0085 m). 3D trajectories
  // try max_verified only: there the 3D office demo run's ATE went 0.025 -> 0.040 m.
  int planar_max_attempts = 6;
  // Verification: the fine registration must converge and see this much of the query
  // keyframe (its 5 cm voxels: less than of the raw scan, whose near walls are denser) within
  // its correspondence distance. This is the planar bar. 2D office runs (bench/loop_recall,
  // any-partner recall, precision, ATE), seeds 3 / 5 / 7 / 9 / 11 at 0.7 -> 0.6: 94.6 / 94.1 /
  // 92.0 / 86.3 / 88.5 -> 98.9 / 97.7 / 98.1 / 96.2 / 96.2 % (the bench's bar following),
  // precision 100 % throughout, ATE 0.0084 / 0.0065 / 0.0070 / 0.0047 / 0.0074 -> 0.0052 /
  // 0.0060 / 0.0052 / 0.0044 / 0.0055 m; ACES 0.0485 -> 0.0486 m (0.65: 0.0489). The misses at
  // 0.7 were partners 1-4 m off registered at 0.50-0.69. (Before live solves ran the solver's
  // final rounds, 0.65 kept wrong closures: precision 99.8 / 99.4 %.)
  double min_verified_overlap = 0.6;
  // Planar loop registrations that end without converging are judged like the rest (overlap,
  // correction, then the backend). Point-to-line ICP on laser scans often ends in a creep or
  // a 2-4 step cycle of 1e-4 m and 5e-5 rad steps that 300 iterations do not leave; refusing
  // them lost revisits (2D seeds 3 / 5 any-partner recall 94.6 / 88.2 -> 94.6 / 94.1 % when
  // accepted, precision 100 %, ATE unchanged; ACES unchanged). 3D ones must converge.
  bool accept_unconverged_planar = true;
  // The proximity candidates' bar on 3D trajectories. Simulated 3D office runs, seeds 3 / 5 / 7
  // (bench/loop_recall --run), at 0.7 -> 0.65: recall 98 / 89 / 98 -> 98 / 95 / 98.5 %, ATE
  // 0.042 / 0.017 / 0.014 -> 0.042 / 0.018 / 0.014 m, precision 98.5 / 100 / 99.5 -> 100 /
  // 100 / 99.5 %. At 0.6 (with the live final rounds): seed 9's ATE 0.017 -> 0.023 m. With
  // the registration pairing only surfaces that face the same way (a thin wall's other face no
  // longer counts as overlap), 0.65 -> 0.6, seeds 3 / 5 / 7 / 9 / 11, two replays each
  // (bench/loop_recall_runs.sh, the revisits counted at 0.65 for both): precision 100 % in
  // both, seed 5's recall strict / any 85 / 90-92 -> 87 / 95 %, the rest unchanged; ATE 0.018 /
  // 0.0145 / 0.010-0.013 / 0.0134-0.0137 / 0.0117-0.0125 -> 0.018 / 0.0153 / 0.010 / 0.0132 /
  // 0.0112-0.0115 m.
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
  // replaced by the guess's, sigma = the search radius; refused when false. Simulated office
  // runs (bench/loop_recall --run, recall of verifiable revisits; ATE): 3D seeds 3 / 5 / 7
  // 98 / 74 / 48 % -> 98 / 89 / 97 %, 0.025 / 0.033 / 0.015 -> 0.042 / 0.017 / 0.014 m (seed 3's
  // start region registers 0.17 m off from the truth, degenerate or not, and now has more
  // closures); 2D seeds 3 / 5 any-partner recall 90 / 80 -> 91 / 82 %, ATE unchanged; ACES
  // 0.049 -> 0.048 m. A higher overlap bar for degenerate closures (0.8) lost most of the gain
  // and on 3D seed 7 let a look-alike room's closures outnumber the true ones (ATE 1.7 m).
  bool accept_degenerate = true;
  // The same for planar scans: refused. A degenerate planar closure (a laser corridor) keeps
  // the estimates' drift along the axis, within its stated 5 m there but beyond any bar on the
  // whole relative pose (simulated 2D office seed 3: one kept 0.22 m off along it, 2 of 4 runs
  // with the odometry's wheel fusion), and the graph gains little from it. With the wheel fusion
  // (odometry/keyframe_odometry.h), accepted -> refused: ACES mean relation error 0.0442 /
  // 0.0447 -> 0.0416 / 0.0412 m (two runs each; the start's revisit 780-850 s later closed);
  // 2D office seeds 3 / 5 any-partner recall 97.9-100 / 98.9 % (four runs each) -> 95.7 /
  // 93.1 % (seed 7: 95.1 %), precision 99.8-100 / 100 -> 100 / 100 % (seed 7: 100 %), ATE
  // 0.0049-0.0052 / 0.0066-0.0068 (two of the runs) -> 0.0064 / 0.0072 m (seed 7: 0.0057 m).
  bool accept_degenerate_planar = false;
  double coarse_correspondence_m = 2.0;  // first pass, from the estimates' relative pose
  // Beyond E, place recognition and the drift search may still close a loop within the
  // trajectory, but only with keyframes the drift could have moved that far: within
  // E + max_drift_per_m x the path length between them (a look-alike room farther off is not
  // a revisit). 3D LiDAR odometry drifts ~1 %; 2D laser odometry in real buildings far more:
  // on the ACES log 10-15 m over 200-300 m of path, which 0.05 did not reach. A recognised
  // place's closure must also lie within max_drift_per_m x the path of the estimates' relative
  // pose (UnexplainedByDrift): a look-alike room registers as well as a revisit. Simulated 3D
  // office seed 9 (bench/loop_recall --run), before: 2 of 4 runs kept closures from keyframes
  // 20 / 23 to 181-291, truly 5.1-5.4 m apart after 12-20 m of path and registered 0.5 m apart
  // (ATE 1.81 m, the other runs 0.018 m); after: 3 of 3 runs none, ATE 0.017 m, recall 94 -> 100 %.
  // Seed 11's precision 99.5 -> 100 %; seeds 3 / 5 / 7, 2D seeds 3 / 5 / 11 and ACES unchanged.
  double max_drift_per_m = 0.1;
  // Planar trajectories, after drift: every drift_search_every-th keyframe is also
  // matched against submaps of the trajectory's older keyframes (blocks of submap_keyframes
  // consecutive ones, stitched by their estimates) by correlative search over +- the window
  // (correlative_matcher.h), the nearest drift_max_submaps submaps within reach of the drift
  // bound above; the best match that reaches the score is verified by registration against
  // the submap like any candidate, with drift_min_verified_overlap.
  bool drift_search = true;
  int drift_search_every = 2;  // every n-th keyframe searches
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
