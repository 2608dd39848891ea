#include "frontend/loops/loop_closer.h"

#include <algorithm>
#include <cmath>
#include <memory>

#include "absl/strings/str_format.h"
#include "common/voxel_key.h"
#include "frontend/odometry/keyframe_odometry.h"

namespace tether::loops {
namespace {

uint64_t VoxelKey(const Eigen::Vector3d& p, double voxel_m, bool planar) {
  const auto cell = [voxel_m](double v) { return static_cast<int64_t>(std::floor(v / voxel_m)); };
  return PackVoxelKey(cell(p.x()), cell(p.y()), planar ? 0 : cell(p.z()));
}

std::vector<uint64_t> VoxelSet(const std::vector<Eigen::Vector3d>& points, const Pose3& T,
                               double voxel_m, bool planar) {
  std::vector<uint64_t> keys;
  keys.reserve(points.size());
  for (const auto& p : points) keys.push_back(VoxelKey(T * p, voxel_m, planar));
  std::sort(keys.begin(), keys.end());
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  return keys;
}

}  // namespace

uint64_t LoopEdgeId(uint64_t from_id, uint64_t to_id) {
  // splitmix64 of the pair, top bit set.
  uint64_t h = from_id * 0x9E3779B97F4A7C15ull ^ (to_id + 0x632BE59BD9B4E019ull);
  h ^= h >> 30;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 27;
  h *= 0x94D049BB133111EBull;
  h ^= h >> 31;
  return h | (uint64_t{1} << 63);
}

LoopCloser::LoopCloser(const LoopClosureConfig& config,
                       const registration::RegistrationConfig& registration)
    : config_(config), registration_(registration) {}

void LoopCloser::AddKeyframe(LoopKeyframe keyframe) {
  voxels_.push_back(VoxelSet(keyframe.points_base, Pose3::Identity(), config_.overlap_voxel_m,
                             registration_.planar));
  keyframes_.push_back(std::move(keyframe));
}

std::vector<Pose3> LoopCloser::CurrentEstimates(
    const std::unordered_map<uint64_t, Pose3>& optimized) const {
  // est(i) = opt(i) when the backend has it, else opt(j) * odo(j)^-1 * odo(i) for the latest
  // earlier keyframe j it has, else odo(i).
  std::vector<Pose3> estimates(keyframes_.size());
  Pose3 correction = Pose3::Identity();  // opt(j) * odo(j)^-1
  for (size_t i = 0; i < keyframes_.size(); ++i) {
    const LoopKeyframe& k = keyframes_[i];
    if (auto it = optimized.find(k.id); it != optimized.end()) {
      estimates[i] = it->second;
      correction = it->second * k.T_map_odometry.Inverse();
    } else {
      estimates[i] = correction * k.T_map_odometry;
    }
  }
  return estimates;
}

double LoopCloser::ViewOverlap(size_t query, size_t candidate,
                               const Pose3& T_query_candidate) const {
  const std::vector<uint64_t> placed =
      VoxelSet(keyframes_[candidate].points_base, T_query_candidate, config_.overlap_voxel_m,
               registration_.planar);
  const std::vector<uint64_t>& own = voxels_[query];
  if (placed.empty() || own.empty()) return 0.0;
  size_t shared = 0;
  for (size_t a = 0, b = 0; a < placed.size() && b < own.size();) {
    if (placed[a] < own[b]) {
      ++a;
    } else if (own[b] < placed[a]) {
      ++b;
    } else {
      ++shared, ++a, ++b;
    }
  }
  return static_cast<double>(shared) / static_cast<double>(std::min(placed.size(), own.size()));
}

std::unordered_set<uint64_t> LoopCloser::BeyondProximity(
    const std::unordered_map<uint64_t, Pose3>& optimized) const {
  std::unordered_set<uint64_t> out;
  if (keyframes_.size() < 2) return out;
  const size_t query = keyframes_.size() - 1;
  const std::vector<Pose3> estimates = CurrentEstimates(optimized);
  for (size_t c = 0; c < query; ++c) {
    const double separation = keyframes_[query].path_length_m - keyframes_[c].path_length_m;
    if (separation < config_.min_separation_m) continue;
    const double distance = (estimates[c].translation - estimates[query].translation).norm();
    if (distance > config_.max_distance_m + config_.max_drift_per_m * separation) continue;
    // Without proximity search every separated keyframe is beyond it.
    if (!config_.enabled || distance > config_.max_distance_m) out.insert(keyframes_[c].id);
  }
  return out;
}

std::optional<std::string> LoopCloser::UnexplainedByDrift(
    uint64_t candidate_id, const Pose3& T_candidate_query,
    const std::unordered_map<uint64_t, Pose3>& optimized) const {
  if (keyframes_.empty()) return std::nullopt;
  const auto candidate = std::find_if(keyframes_.begin(), keyframes_.end(),
                                      [&](const LoopKeyframe& k) { return k.id == candidate_id; });
  if (candidate == keyframes_.end()) return std::nullopt;
  const std::vector<Pose3> estimates = CurrentEstimates(optimized);
  const Pose3& T_map_candidate = estimates[static_cast<size_t>(candidate - keyframes_.begin())];
  const Pose3 estimated = T_map_candidate.Inverse() * estimates.back();
  const double separation = keyframes_.back().path_length_m - candidate->path_length_m;
  const double correction = (T_candidate_query.translation - estimated.translation).norm();
  const double drift_bound = config_.max_drift_per_m * std::abs(separation);
  if (correction <= drift_bound) return std::nullopt;
  return absl::StrFormat("%.2f m from the estimates, more than drift over %.1f m of path explains (%.2f m)",
                         correction, std::abs(separation), drift_bound);
}

std::vector<LoopCandidate> LoopCloser::Search(
    const std::unordered_map<uint64_t, Pose3>& optimized) const {
  std::vector<LoopCandidate> out;
  if (!config_.enabled || keyframes_.size() < 2) return out;
  const size_t query = keyframes_.size() - 1;
  const LoopKeyframe& q = keyframes_[query];
  const std::vector<Pose3> estimates = CurrentEstimates(optimized);
  const Pose3 T_map_query = estimates[query];

  struct Proximate {
    size_t index;
    double distance_m, view_overlap;
    Pose3 T_candidate_query;
  };
  std::vector<Proximate> proximate;
  const int S = std::max(1, config_.sample_every);
  for (size_t c = 0; c < query; ++c) {
    if (c % static_cast<size_t>(S) != 0) continue;  // S
    if (q.path_length_m - keyframes_[c].path_length_m < config_.min_separation_m) continue;
    const double distance = (estimates[c].translation - T_map_query.translation).norm();
    if (distance > config_.max_distance_m) continue;  // E
    const Pose3 T_candidate_query = estimates[c].Inverse() * T_map_query;
    // Computed also without an O filter: it ranks the candidates for verification.
    const double overlap = ViewOverlap(query, c, T_candidate_query.Inverse());
    if (overlap < config_.min_view_overlap) continue;  // O
    proximate.push_back({c, distance, overlap, T_candidate_query});
  }
  std::sort(proximate.begin(), proximate.end(), [](const Proximate& a, const Proximate& b) {
    return a.view_overlap > b.view_overlap;
  });
  const size_t attempts = static_cast<size_t>(
      std::max(config_.max_verified, registration_.planar ? config_.planar_max_attempts : config_.max_verified));
  if (proximate.size() > attempts) proximate.resize(attempts);
  const bool submaps_only = registration_.planar && config_.planar_submaps_only;
  if (submaps_only) proximate.clear();
  const bool drift_search =
      registration_.planar && config_.drift_search &&
      (submaps_only || query % static_cast<size_t>(std::max(1, config_.drift_search_every)) == 0);
  if (proximate.empty() && !drift_search) return out;

  const registration::PreparedCloud query_cloud(q.points_base, registration_.covariance_neighbors,
                                                registration_.num_threads, registration_.planar,
                                                registration_.viewpoint);
  LoopClosureConfig proximity = config_;
  if (!registration_.planar) proximity.min_verified_overlap = config_.min_verified_overlap_3d;
  int accepted = 0;
  for (const Proximate& p : proximate) {
    if (accepted >= config_.max_verified) break;
    const LoopKeyframe& c = keyframes_[p.index];
    const Verification v = VerifyClosure(query_cloud, q.id, c.points_base, c.id, p.T_candidate_query,
                                         config_.max_distance_m, graph::EdgeKind::kLoop, proximity,
                                         registration_);
    LoopCandidate candidate;
    candidate.from_id = c.id;
    candidate.to_id = q.id;
    candidate.distance_m = p.distance_m;
    candidate.view_overlap = p.view_overlap;
    candidate.verified = v.verified;
    candidate.reason = v.reason;
    candidate.registration = v.registration;
    candidate.edge = v.edge;
    accepted += v.verified ? 1 : 0;
    out.push_back(std::move(candidate));
  }
  // Also when a proximity candidate verified: after drift, the keyframes near the estimate
  // are often a look-alike place that registers as well as the true one, which the backend
  // then rejects (2D office run: recall 58 % -> 65 % with this, precision 100 % both).
  if (drift_search) {
    for (LoopCandidate& c : SearchSubmaps(estimates, query_cloud)) {
      // One verdict per pair: the drift search's replaces a refused proximity candidate's.
      auto same = std::find_if(out.begin(), out.end(), [&](const LoopCandidate& o) {
        return o.from_id == c.from_id && o.to_id == c.to_id;
      });
      if (same != out.end()) {
        *same = std::move(c);
      } else {
        out.push_back(std::move(c));
      }
    }
  }
  return out;
}

const LoopCloser::Submap& LoopCloser::SubmapOf(size_t block, const std::vector<Pose3>& estimates) const {
  auto it = submaps_.find(block);
  if (it == submaps_.end()) {
    const size_t m = static_cast<size_t>(config_.submap_keyframes);
    Submap submap;
    submap.first = block * m;
    submap.anchor = block * m + m / 2;
    const Pose3 T_anchor_map = estimates[submap.anchor].Inverse();
    std::vector<Eigen::Vector2d> plane;
    for (size_t i = block * m; i < (block + 1) * m; ++i) {
      const Pose3 T_anchor_i = T_anchor_map * estimates[i];
      submap.T_anchor_keyframes.push_back(T_anchor_i);
      for (const Eigen::Vector3d& p : keyframes_[i].points_base) {
        submap.points_anchor.push_back(T_anchor_i * p);
        plane.push_back(submap.points_anchor.back().head<2>());
      }
    }
    submap.grid = std::make_unique<LikelihoodGrid>(plane, config_.correlative, PyramidDepthFor(config_.correlative));
    // Keep the cache small: each grid holds a pyramid of a few MB.
    constexpr size_t kMaxCached = 16;
    if (submaps_.size() >= kMaxCached) {
      auto oldest = std::min_element(submaps_.begin(), submaps_.end(), [](const auto& a, const auto& b) {
        return a.second.last_used < b.second.last_used;
      });
      submaps_.erase(oldest);
    }
    it = submaps_.emplace(block, std::move(submap)).first;
  }
  it->second.last_used = ++submap_clock_;
  return it->second;
}

std::vector<LoopCandidate> LoopCloser::SearchSubmaps(const std::vector<Pose3>& estimates,
                                                     const registration::PreparedCloud& query_cloud) const {
  std::vector<LoopCandidate> out;
  const size_t query = keyframes_.size() - 1;
  const LoopKeyframe& q = keyframes_[query];
  const size_t m = static_cast<size_t>(std::max(1, config_.submap_keyframes));
  // Complete blocks far enough back along the path, whose anchor the drift could have moved
  // to within the search window of the query's estimate.
  struct Reachable {
    size_t block;
    double distance_m;
  };
  std::vector<Reachable> reachable;
  for (size_t block = 0; (block + 1) * m <= query; ++block) {
    const size_t last = (block + 1) * m - 1;
    const double separation = q.path_length_m - keyframes_[last].path_length_m;
    if (separation < config_.min_separation_m) break;  // later blocks are nearer still
    const size_t anchor = block * m + m / 2;
    const double distance = (estimates[anchor].translation - estimates[query].translation).norm();
    const double drift_bound = config_.max_distance_m + config_.max_drift_per_m * separation;
    if (distance > std::min(drift_bound, config_.correlative.linear_window_m)) continue;
    reachable.push_back({block, distance});
  }
  std::sort(reachable.begin(), reachable.end(),
            [](const Reachable& a, const Reachable& b) { return a.distance_m < b.distance_m; });
  if (reachable.size() > static_cast<size_t>(std::max(0, config_.drift_max_submaps))) {
    reachable.resize(static_cast<size_t>(std::max(0, config_.drift_max_submaps)));
  }
  std::vector<Eigen::Vector2d> scan;
  scan.reserve(q.points_base.size());
  for (const Eigen::Vector3d& p : q.points_base) scan.push_back(p.head<2>());
  // The correlative match in each reachable submap, best score first; the best
  // submap_matches_verified of them are verified.
  struct Match {
    size_t block;
    CorrelativeMatch match;
    double distance_m;
  };
  std::vector<Match> matches;
  for (const Reachable& r : reachable) {
    const Submap& submap = SubmapOf(r.block, estimates);
    const Eigen::Vector3d guess = PlanarFromPose(estimates[submap.anchor].Inverse() * estimates[query]);
    const CorrelativeMatch match = MatchScan(*submap.grid, scan, guess.x(), guess.y(), guess.z(), config_.correlative);
    if (match.found) matches.push_back({r.block, match, r.distance_m});
  }
  std::stable_sort(matches.begin(), matches.end(),
                   [](const Match& a, const Match& b) { return a.match.score > b.match.score; });
  const size_t attempts = std::min<size_t>(static_cast<size_t>(std::max(1, config_.submap_matches_verified)),
                                          matches.size());
  LoopClosureConfig check = config_;
  check.min_verified_overlap = std::max(config_.min_verified_overlap, config_.drift_min_verified_overlap);
  for (size_t k = 0; k < attempts; ++k) {
    const Submap& submap = SubmapOf(matches[k].block, estimates);
    const CorrelativeMatch& best = matches[k].match;
    const LoopKeyframe& anchor = keyframes_[submap.anchor];
    Verification v = VerifyClosure(query_cloud, q.id, submap.points_anchor, anchor.id,
                                   PoseFromPlanar(best.x, best.y, best.yaw), config_.drift_max_correction_m,
                                   graph::EdgeKind::kLoop, check, registration_);
    LoopCandidate candidate;
    candidate.from_id = anchor.id;
    candidate.to_id = q.id;
    if (v.verified) {
      // The edge starts at the submap's keyframe nearest to where the query was found (its pose
      // in the anchor's frame from the estimates, which hold within a submap): a short, local
      // relation. The information is unchanged: it is of the query-side perturbation.
      const Pose3 T_anchor_query = v.edge.T_from_to;
      size_t nearest = submap.anchor;
      double nearest_distance = T_anchor_query.translation.norm();
      for (size_t i = submap.first; i < submap.first + m; ++i) {
        const Pose3& T_anchor_i = submap.T_anchor_keyframes[i - submap.first];
        const double d = (T_anchor_i.translation - T_anchor_query.translation).norm();
        if (d < nearest_distance) {
          nearest_distance = d;
          nearest = i;
        }
      }
      if (nearest != submap.anchor) {
        const Pose3& T_anchor_nearest = submap.T_anchor_keyframes[nearest - submap.first];
        const uint64_t from_id = keyframes_[nearest].id;
        v.edge.id = LoopEdgeId(from_id, q.id);
        v.edge.from_id = from_id;
        v.edge.T_from_to = T_anchor_nearest.Inverse() * T_anchor_query;
        candidate.from_id = from_id;
      }
    }
    candidate.distance_m = matches[k].distance_m;
    candidate.verified = v.verified;
    candidate.reason = absl::StrFormat("submap search (score %.2f)%s%s", best.score, v.verified ? "" : ": ", v.reason);
    candidate.registration = v.registration;
    candidate.edge = v.edge;
    // Two submaps may lead to the same nearest keyframe: one verdict per pair.
    const bool duplicate = std::any_of(out.begin(), out.end(), [&](const LoopCandidate& o) {
      return o.from_id == candidate.from_id && o.to_id == candidate.to_id;
    });
    if (!duplicate) out.push_back(std::move(candidate));
  }
  return out;
}

Verification VerifyClosure(const registration::PreparedCloud& query, uint64_t query_id,
                           const std::vector<Eigen::Vector3d>& candidate_points_base,
                           uint64_t candidate_id, const Pose3& T_candidate_query,
                           double max_correction_m, graph::EdgeKind kind,
                           const LoopClosureConfig& config,
                           const registration::RegistrationConfig& registration,
                           const std::optional<Eigen::Vector3d>& candidate_viewpoint) {
  registration::RegistrationConfig coarse = registration;
  coarse.max_correspondence_m = config.coarse_correspondence_m;
  coarse.robust_kernel_m = std::max(registration.robust_kernel_m, config.coarse_correspondence_m / 4);
  const registration::PreparedCloud target(candidate_points_base, registration.covariance_neighbors,
                                           registration.num_threads, registration.planar,
                                           candidate_viewpoint.value_or(registration.viewpoint));
  const registration::RegistrationResult first = registration::Align(query, target, T_candidate_query, coarse);
  Verification v;
  v.registration = registration::Align(query, target, first.T_target_source, registration);
  registration::RegistrationResult& r = v.registration;
  const bool settled = r.converged || (registration.planar && config.accept_unconverged_planar);
  const bool accept_degenerate = registration.planar ? config.accept_degenerate_planar : config.accept_degenerate;
  if (r.degenerate && settled && accept_degenerate) {
    // Along the unobserved direction keep the guess's translation and its uncertainty, the
    // search radius.
    r.T_target_source = registration::GuessAlongDirection(r.T_target_source, r.degenerate_direction, T_candidate_query);
    r.information = registration::InformationWithPriorAlong(r.information, r.degenerate_direction, max_correction_m);
  }
  const double correction = (r.T_target_source.translation - T_candidate_query.translation).norm();
  const bool surface_asked = config.min_surface_agreement > 0.0;
  if (surface_asked && settled && r.overlap >= config.min_verified_overlap) {
    v.surface_agreement = registration::SurfaceAgreement(query, target, r.T_target_source, config.surface_tolerance_m,
                                                         registration.max_correspondence_m);
  }
  if (!settled) {
    v.reason = "registration did not converge";
  } else if (r.overlap < config.min_verified_overlap) {
    v.reason = absl::StrFormat("registered overlap %.2f below %.2f", r.overlap, config.min_verified_overlap);
  } else if (surface_asked && v.surface_agreement < config.min_surface_agreement) {
    v.reason = absl::StrFormat("%.0f %% of the query on the candidate's surfaces, below %.0f %%", 100 * v.surface_agreement,
                               100 * config.min_surface_agreement);
  } else if (r.degenerate && !accept_degenerate) {
    v.reason = "registration is degenerate";
  } else if (correction > max_correction_m) {
    // The guess was off by more than the search allows: the match is more likely a look-alike
    // place than the candidate.
    v.reason = absl::StrFormat("correction %.2f m exceeds the search radius", correction);
  } else {
    v.verified = true;
    graph::Edge& e = v.edge;
    e.id = LoopEdgeId(candidate_id, query_id);
    e.from_id = candidate_id;
    e.to_id = query_id;
    e.kind = kind;
    e.T_from_to = r.T_target_source;
    e.planar = registration.planar;
    e.information = registration.planar ? Eigen::MatrixXd(registration::PlanarInformation(r))
                                        : Eigen::MatrixXd(odometry::ToG2oInformation(r.information));
  }
  return v;
}

}  // namespace tether::loops
