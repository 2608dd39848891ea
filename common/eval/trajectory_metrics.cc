#include "common/eval/trajectory_metrics.h"

#include <algorithm>
#include <unordered_set>
#include <cmath>
#include <numeric>

#include <Eigen/Geometry>

namespace tether::eval {
namespace {

constexpr double kDeg = 180.0 / M_PI;

// Index of the pose nearest in time to `stamp` in a trajectory sorted by stamp, or -1 when
// none lies within tolerance.
long NearestIndex(const std::vector<double>& stamps, double stamp, double tolerance_s) {
  auto it = std::lower_bound(stamps.begin(), stamps.end(), stamp);
  long best = -1;
  double best_dt = tolerance_s;
  for (auto candidate : {it, it == stamps.begin() ? it : it - 1}) {
    if (candidate == stamps.end()) continue;
    const double dt = std::abs(*candidate - stamp);
    if (dt <= best_dt) {
      best_dt = dt;
      best = candidate - stamps.begin();
    }
  }
  return best;
}

std::vector<double> Stamps(const io::Trajectory& t) {
  std::vector<double> s;
  s.reserve(t.size());
  for (const auto& p : t) s.push_back(p.stamp_s);
  return s;
}

// Sorted copy indices: metrics need stamps in increasing order.
std::vector<size_t> SortedOrder(const io::Trajectory& t) {
  std::vector<size_t> order(t.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return t[a].stamp_s < t[b].stamp_s; });
  return order;
}

}  // namespace

size_t KeepFirstPoseAtEachStamp(io::Trajectory* trajectory) {
  std::unordered_set<double> seen;
  const size_t before = trajectory->size();
  trajectory->erase(std::remove_if(trajectory->begin(), trajectory->end(),
                                   [&](const io::StampedPose& p) { return !seen.insert(p.stamp_s).second; }),
                    trajectory->end());
  return before - trajectory->size();
}

Statistics Summarize(std::vector<double> values) {
  Statistics s;
  s.count = values.size();
  if (values.empty()) return s;
  double sum = 0.0, sum_sq = 0.0;
  for (double v : values) {
    sum += v;
    sum_sq += v * v;
    s.max = std::max(s.max, v);
  }
  const double n = static_cast<double>(values.size());
  s.mean = sum / n;
  s.rmse = std::sqrt(sum_sq / n);
  s.std_dev = std::sqrt(std::max(0.0, sum_sq / n - s.mean * s.mean));
  std::sort(values.begin(), values.end());
  const size_t mid = values.size() / 2;
  s.median = values.size() % 2 ? values[mid] : 0.5 * (values[mid - 1] + values[mid]);
  s.p90 = values[std::min(values.size() - 1, (values.size() * 9 + 9) / 10 - 1)];
  return s;
}

Association AssociateByStamp(const io::Trajectory& estimate, const io::Trajectory& truth,
                             double tolerance_s) {
  const std::vector<size_t> order = SortedOrder(truth);
  std::vector<double> stamps;
  for (size_t i : order) stamps.push_back(truth[i].stamp_s);
  Association a;
  for (size_t e = 0; e < estimate.size(); ++e) {
    const long k = NearestIndex(stamps, estimate[e].stamp_s, tolerance_s);
    if (k < 0) {
      ++a.unmatched;
    } else {
      a.pairs.emplace_back(e, order[static_cast<size_t>(k)]);
    }
  }
  std::sort(a.pairs.begin(), a.pairs.end(), [&](const auto& x, const auto& y) {
    return estimate[x.first].stamp_s < estimate[y.first].stamp_s;
  });
  return a;
}

absl::StatusOr<AteResult> ComputeAte(const io::Trajectory& estimate, const io::Trajectory& truth,
                                     const Association& association,
                                     const AlignOptions& options) {
  const size_t n = association.pairs.size();
  if (n < 3) return absl::InvalidArgumentError("fewer than 3 poses matched by timestamp");
  AteResult result;
  result.matched = n;
  result.unmatched = association.unmatched;
  const int dim = options.planar ? 2 : 3;
  Eigen::MatrixXd src(dim, n), dst(dim, n);
  for (size_t k = 0; k < n; ++k) {
    src.col(k) = estimate[association.pairs[k].first].T_world_body.translation.head(dim);
    dst.col(k) = truth[association.pairs[k].second].T_world_body.translation.head(dim);
  }
  const Eigen::MatrixXd T = Eigen::umeyama(src, dst, options.with_scale);
  const Eigen::MatrixXd sR = T.topLeftCorner(dim, dim);
  result.scale = options.with_scale ? std::cbrt(sR.determinant()) : 1.0;
  if (options.planar) result.scale = options.with_scale ? std::sqrt(sR.determinant()) : 1.0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  R.topLeftCorner(dim, dim) = sR / result.scale;
  t.head(dim) = T.topRightCorner(dim, 1);
  result.T_truth_estimate = Pose3{Eigen::Quaterniond(R).normalized(), t};
  std::vector<double> dt, dr;
  for (const auto& [e, g] : association.pairs) {
    const Pose3& E = estimate[e].T_world_body;
    const Pose3& G = truth[g].T_world_body;
    Eigen::Vector3d p = E.translation;
    if (options.planar) p.z() = G.translation.z();  // compare in the plane only
    const Eigen::Vector3d aligned = result.scale * (R * p) + t;
    dt.push_back((aligned - G.translation).norm());
    dr.push_back((result.T_truth_estimate.rotation * E.rotation).angularDistance(G.rotation) *
                 kDeg);
  }
  result.translation_m = Summarize(dt);
  result.rotation_deg = Summarize(dr);
  return result;
}

RpeResult ComputeKittiRpe(const io::Trajectory& estimate, const io::Trajectory& truth,
                          const Association& association, const std::vector<double>& lengths_m,
                          size_t stride) {
  RpeResult result;
  const size_t n = association.pairs.size();
  if (n < 2) return result;
  std::vector<double> distance(n, 0.0);  // along the ground truth
  for (size_t k = 1; k < n; ++k) {
    distance[k] = distance[k - 1] + (truth[association.pairs[k].second].T_world_body.translation -
                                     truth[association.pairs[k - 1].second].T_world_body.translation)
                                        .norm();
  }
  double sum_t = 0.0, sum_r = 0.0;
  for (double length : lengths_m) {
    RpeSegment seg;
    seg.length_m = length;
    double seg_t = 0.0, seg_r = 0.0;
    size_t last = 0;
    for (size_t i = 0; i < n; i += std::max<size_t>(stride, 1)) {
      last = std::max(last, i);
      while (last < n && distance[last] < distance[i] + length) ++last;
      if (last >= n) break;
      const Pose3& gi = truth[association.pairs[i].second].T_world_body;
      const Pose3& gj = truth[association.pairs[last].second].T_world_body;
      const Pose3& ei = estimate[association.pairs[i].first].T_world_body;
      const Pose3& ej = estimate[association.pairs[last].first].T_world_body;
      const Pose3 error = (gi.Inverse() * gj).Inverse() * (ei.Inverse() * ej);
      seg_t += error.translation.norm() / length;
      seg_r += error.rotation.angularDistance(Eigen::Quaterniond::Identity()) * kDeg / length;
      ++seg.count;
    }
    if (seg.count == 0) continue;
    sum_t += seg_t;
    sum_r += seg_r;
    result.segments += seg.count;
    seg.translation_percent = 100.0 * seg_t / seg.count;
    seg.rotation_deg_per_100m = 100.0 * seg_r / seg.count;
    result.by_length.push_back(seg);
  }
  if (result.segments > 0) {
    result.translation_percent = 100.0 * sum_t / result.segments;
    result.rotation_deg_per_100m = 100.0 * sum_r / result.segments;
  }
  return result;
}

RelationsResult ComputeRelationsError(const io::Trajectory& estimate,
                                      const std::vector<io::Relation>& relations,
                                      double tolerance_s) {
  const std::vector<size_t> order = SortedOrder(estimate);
  std::vector<double> stamps;
  for (size_t i : order) stamps.push_back(estimate[i].stamp_s);
  RelationsResult result;
  result.total = relations.size();
  std::vector<double> dt, dr;
  for (const io::Relation& rel : relations) {
    const long a = NearestIndex(stamps, rel.t1_s, tolerance_s);
    const long b = NearestIndex(stamps, rel.t2_s, tolerance_s);
    if (a < 0 || b < 0) continue;
    const Pose3& x1 = estimate[order[static_cast<size_t>(a)]].T_world_body;
    const Pose3& x2 = estimate[order[static_cast<size_t>(b)]].T_world_body;
    const Pose3 est = x1.Inverse() * x2;
    const Eigen::Vector3d d_xyz = est.translation - rel.T_1_2.translation;
    const Eigen::Vector3d rpy_est = io::RpyFromQuaternion(est.rotation);
    const Eigen::Vector3d rpy_true = io::RpyFromQuaternion(rel.T_1_2.rotation);
    Eigen::Vector3d d_rpy;
    for (int k = 0; k < 3; ++k) d_rpy[k] = WrapAngle(rpy_est[k] - rpy_true[k]);
    dt.push_back(d_xyz.norm());
    dr.push_back(d_rpy.norm() * kDeg);
    ++result.matched;
  }
  result.translation_m = Summarize(dt);
  result.rotation_deg = Summarize(dr);
  return result;
}

absl::StatusOr<TrajectoryError> CompareToTruth(const graph::PoseGraph& estimate, const graph::PoseGraph& truth) {
  io::Trajectory est, gt;
  Association association;
  for (const graph::Node& n : estimate.nodes) {
    if (const graph::Node* t = truth.FindNode(n.id)) {
      association.pairs.emplace_back(est.size(), gt.size());
      est.push_back({0.0, n.T_map_node});
      gt.push_back({0.0, t->T_map_node});
    } else {
      ++association.unmatched;
    }
  }
  if (association.pairs.size() < 3) {
    return absl::InvalidArgumentError("fewer than 3 nodes match the ground truth by id");
  }
  auto ate = ComputeAte(est, gt, association, AlignOptions{});
  if (!ate.ok()) return ate.status();
  TrajectoryError error;
  error.matched = ate->matched;
  error.unmatched = ate->unmatched;
  error.rmse_translation_m = ate->translation_m.rmse;
  error.max_translation_m = ate->translation_m.max;
  error.rmse_rotation_deg = ate->rotation_deg.rmse;
  error.max_rotation_deg = ate->rotation_deg.max;
  return error;
}

EdgeConsistency EdgeNees(const graph::PoseGraph& graph,
                         const std::unordered_map<uint64_t, Pose3>& true_T_map_node) {
  EdgeConsistency out;
  std::vector<double> nees;
  bool planar = false;
  for (const graph::Edge& e : graph.edges) {
    if (e.kind == graph::EdgeKind::kPrior) continue;
    auto from = true_T_map_node.find(e.from_id), to = true_T_map_node.find(e.to_id);
    if (from == true_T_map_node.end() || to == true_T_map_node.end()) continue;
    // g2o's error: the measurement's inverse composed with the true relative pose.
    const Pose3 delta = e.T_from_to.Inverse() * (from->second.Inverse() * to->second);
    Eigen::VectorXd error;
    if (e.planar) {
      const Eigen::Vector3d xyt = PlanarFromPose(delta);
      error = xyt;
      planar = true;
    } else {
      error = G2oSe3Error(delta);
    }
    if (e.information.rows() != error.size()) continue;
    nees.push_back(error.dot(e.information * error));
  }
  out.edges = nees.size();
  out.dof = planar ? 3 : 6;
  if (nees.empty()) return out;
  // chi2 95 % quantiles for 3 and 6 degrees of freedom.
  const double bound = planar ? 7.8147 : 12.5916;
  double sum = 0.0;
  size_t within = 0;
  for (double v : nees) {
    sum += v;
    within += v <= bound ? 1 : 0;
  }
  out.mean_nees = sum / static_cast<double>(nees.size());
  std::vector<double> sorted = nees;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  out.median_nees = sorted[sorted.size() / 2];
  out.fraction_within_95 = static_cast<double>(within) / static_cast<double>(nees.size());
  return out;
}

}  // namespace tether::eval
