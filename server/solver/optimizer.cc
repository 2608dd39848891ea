#include "server/solver/optimizer.h"

#include <algorithm>
#include <array>
#include <optional>
#include <set>
#include <limits>
#include <functional>
#include <numeric>
#include <chrono>
#include <cmath>
#include <memory>
#include <unordered_set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/solver/edge_prediction.h"
#include "server/solver/factor_density.h"
#include "server/solver/factors.h"
#include "server/solver/gauge.h"
#include "server/solver/initialization.h"
#include "server/solver/pairwise_consistency.h"
#include "server/solver/problem_blocks.h"

namespace tether::solver {
namespace {

using graph::Edge;
using graph::EdgeKind;
using graph::Node;
using graph::PoseGraph;

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// g2o's EDGE_SE2 error of estimate delta_est = T_a^-1 T_b against measurement z.
Eigen::Vector3d Se2Error(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                         const Eigen::Vector3d& z) {
  const Eigen::Rotation2Dd R_a(a[2]), R_z(z[2]);
  Eigen::Vector3d e;
  e.head<2>() = R_z.inverse() * (R_a.inverse() * (b.head<2>() - a.head<2>()) - z.head<2>());
  e[2] = WrapAngle(b[2] - a[2] - z[2]);
  return e;
}

double EdgeChi2(const PoseGraph& graph, const Edge& e) {
  const Node& to = graph.nodes[graph.node_index.at(e.to_id)];
  if (e.planar) {
    const Eigen::Vector3d a = e.kind == EdgeKind::kPrior
                                  ? Eigen::Vector3d::Zero()
                                  : PlanarFromPose(graph.nodes[graph.node_index.at(e.from_id)].T_map_node);
    const Eigen::Vector3d err = Se2Error(a, PlanarFromPose(to.T_map_node), PlanarFromPose(e.T_from_to));
    return err.dot(e.information * err);
  }
  const Pose3 T_from = e.kind == EdgeKind::kPrior
                           ? Pose3::Identity()
                           : graph.nodes[graph.node_index.at(e.from_id)].T_map_node;
  const Vector6d err = G2oSe3Error(e.T_from_to.Inverse() * (T_from.Inverse() * to.T_map_node));
  return err.dot(e.information * err);
}

std::string TerminationName(const ceres::Solver::Summary& summary) {
  return ceres::TerminationTypeToString(summary.termination_type);
}

bool IsRobustKind(const Edge& e) {
  return e.kind == EdgeKind::kLoop || e.kind == EdgeKind::kInterRobot;
}

// The robust edges the final rounds test one by one: between two distinct nodes.
bool IsTestableLoop(const Edge& e) { return IsRobustKind(e) && e.from_id != e.to_id; }

double Chi2Threshold(const Edge& e, double configured) {
  if (configured > 0.0) return configured;
  return e.planar ? 7.8147 : 12.5916;  // chi-squared 95 % quantiles, 3 and 6 degrees of freedom
}

// The final verdict at the inliers' optimum: beyond the 99.9 % quantile. The 95 % bound that
// shapes GNC's kernel would call one true edge in twenty an outlier, while a false loop closure
// is far beyond either.
double OutlierChi2(const Edge& e, double configured) {
  if (configured > 0.0) return configured;
  return e.planar ? 16.2662 : 22.4577;  // chi-squared 99.9 % quantiles, 3 and 6 dof
}

// The value chi-squared with d degrees of freedom exceeds with probability `tail`, by Wilson
// and Hilferty's cube-root normal approximation, chi2_p(d) ~ d (1 - 2/(9d) + z_p
// sqrt(2/(9d)))^3, accurate to ~1 % here.
double Chi2UpperQuantile(double d, double tail) {
  // z with P(Z > z) = tail: bisection on erfc.
  double lo = 0.0, hi = 40.0;
  for (int i = 0; i < 100; ++i) {
    const double mid = 0.5 * (lo + hi);
    (0.5 * std::erfc(mid / std::sqrt(2.0)) > tail ? lo : hi) = mid;
  }
  const double z = 0.5 * (lo + hi);
  const double c = 2.0 / (9.0 * d);
  return d * std::pow(1.0 - c + z * std::sqrt(c), 3.0);
}

// The chi-squared bound that N tests of an edge's errors exceed with probability 0.1 % in all
// (Bonferroni: each at 0.001 / N).
double FamilyChi2Bound(bool planar, size_t tests) {
  return Chi2UpperQuantile(planar ? 3.0 : 6.0, 0.001 / static_cast<double>(std::max<size_t>(1, tests)));
}

// Residual dimensions of the graph's edges minus the free nodes' parameters: the degrees of
// freedom of its optimal chi2.
double DegreesOfFreedom(const PoseGraph& graph, const Gauge& gauge) {
  double dof = 0.0;
  for (const Edge& e : graph.edges) dof += e.planar ? 3.0 : 6.0;
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    if (!gauge.is_constant[i]) dof -= graph.nodes[i].planar ? 3.0 : 6.0;
  }
  return dof;
}

// The q-quantile of x (reordered in place; x not empty).
double QuantileInPlace(std::vector<double>& x, double q) {
  const size_t k = std::min(x.size() - 1, static_cast<size_t>(q * static_cast<double>(x.size())));
  std::nth_element(x.begin(), x.begin() + static_cast<std::ptrdiff_t>(k), x.end());
  return x[k];
}

// Chi-squared lower quartiles, medians, 90 % and 99 % quantiles for 3 and 6 degrees of freedom.
double Chi2LowerQuartile(bool planar) { return planar ? 1.213 : 3.455; }
double Chi2Median(bool planar) { return planar ? 2.366 : 5.348; }
double Chi2Quantile90(bool planar) { return planar ? 6.251 : 10.645; }
double Chi2Quantile99(bool planar) { return planar ? 11.345 : 16.812; }
double Chi2Quantile999(bool planar) { return planar ? 16.266 : 22.458; }

// How far the information matrices misstate the spread of the loop closures' errors, from
// values v_k that follow chi-squared with the edges' dimension when they are right: > 1 when
// the errors are larger than stated, < 1 when smaller (intel's: 0.02-0.06, manhattan's: 0.4).
// The largest of the estimates at the median, the 90th and (from 100 values) the 99th
// percentile: the benchmarks' true loop closures have heavier tails than a Gaussian
// (manhattan: the 90th percentile says 0.75 where the median says 0.39; intel: the 99th says
// 0.058 where the 90th says 0.025, and its largest true loop closure's w is 57 times the
// latter), and a factor fitted to the bulk alone calls that tail outliers. A test of value i
// takes the factor of the others (Without(i)): a large value does not raise its own bar, and
// among smallGrid3D's 173 loop closures with two false ones kept, the 99th percentile of all is
// the smaller false one. False values beyond a tenth (a hundredth) push the percentiles up:
// the factor grows and the tests it scales reject less, never more. 1 with fewer than 10 values.
class SpreadScale {
 public:
  explicit SpreadScale(const std::vector<std::pair<double, bool>>& values_planar) : n_(values_planar.size()) {
    std::vector<double> raw, at_median, at_90, at_99, at_999;
    for (const auto& [v, planar] : values_planar) {
      raw.push_back(v);
      at_median.push_back(v / Chi2Median(planar));
      at_90.push_back(v / Chi2Quantile90(planar));
      at_99.push_back(v / Chi2Quantile99(planar));
      at_999.push_back(v / Chi2Quantile999(planar));
    }
    median_ = Sorted(std::move(at_median));
    q90_ = Sorted(std::move(at_90));
    q99_ = Sorted(std::move(at_99));
    q999_ = Sorted(std::move(at_999));
    raw_ = Sorted(std::move(raw));
  }
  double Factor() const { return Without(SIZE_MAX); }
  // With (from 1000 values) the estimate at the 99.9th percentile as well.
  double FactorWithTail() const {
    const double factor = Factor();
    return n_ >= 1000 ? std::max(factor, q999_.Quantile(0.999, SIZE_MAX)) : factor;
  }
  // The value exceeded with probability `tail` (below 0.001: the bound of a family of tests) on
  // a power-law tail through the values' 95th and 99.9th percentiles, P(V > v) ~ v^-alpha:
  // v(p) = v_99.9 (0.001 / p)^(1/alpha), 1/alpha = ln(v_99.9 / v_95) / ln 50. From 1000 values
  // (0 below; a graph of 2D and 3D edges pools both). Chi-squared's own tail is lighter, so
  // that on Gaussian errors this lies 2-3 times above the exact quantile (6 dof, 4600 values,
  // p = 0.001 / 4600: 124 for 44); heavy-tailed
  // true loop closures reach it (parking-garage at its clean optimum: 1/alpha 0.57, where
  // chi-squared's slope there is ~0.18). Percentiles, not a fit to the largest values: up to
  // one value in a thousand beyond the rest (a false loop closure kept) leaves it as it is.
  double TailValue(double tail) const {
    if (n_ < 1000) return 0.0;
    const double v95 = raw_.Quantile(0.95, SIZE_MAX), v999 = raw_.Quantile(0.999, SIZE_MAX);
    if (!(v95 > 0.0) || tail >= 0.001) return v999;
    const double inverse_alpha = std::max(0.0, std::log(v999 / v95) / std::log(50.0));
    return v999 * std::pow(0.001 / tail, inverse_alpha);
  }
  // The factor of every value but the i-th (i >= the count: of all).
  double Without(size_t i) const {
    const size_t m = n_ - (i < n_ ? 1 : 0);
    if (m < 10) return 1.0;
    double factor = std::max(median_.Quantile(0.5, i), q90_.Quantile(0.9, i));
    if (m >= 100) factor = std::max(factor, q99_.Quantile(0.99, i));
    return std::max(factor, kMinVarianceFactor);
  }
  // Below this the values are rounding, not a spread (a noise-free graph's are ~1e-16; the
  // most precise shared graph's factor is 3e-5): tests over the factor would magnify rounding.
  static constexpr double kMinVarianceFactor = 1e-9;

 private:
  struct Sorted {
    Sorted() = default;
    explicit Sorted(std::vector<double> values) : rank(values.size()) {
      std::vector<size_t> order(values.size());
      for (size_t i = 0; i < order.size(); ++i) order[i] = i;
      std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return values[a] < values[b]; });
      for (size_t r = 0; r < order.size(); ++r) {
        rank[order[r]] = r;
        ascending.push_back(values[order[r]]);
      }
    }
    // The q-quantile (as QuantileInPlace) of the values without the skip-th.
    double Quantile(double q, size_t skip) const {
      const bool skipping = skip < rank.size();
      const size_t m = rank.size() - (skipping ? 1 : 0);
      size_t k = std::min(m - 1, static_cast<size_t>(q * static_cast<double>(m)));
      if (skipping && rank[skip] <= k) ++k;
      return ascending[k];
    }
    std::vector<double> ascending;
    std::vector<size_t> rank;  // of each value in `ascending`
  };
  size_t n_;
  Sorted median_, q90_, q99_, q999_, raw_;
};

// The kept values' tail (SpreadScale::TailValue) at the level of a family of `tests` tests,
// never beyond the stated family-wise bound.
double FamilyTailBound(const SpreadScale& kept, bool planar, size_t tests) {
  const size_t family = std::max<size_t>(1, tests);
  return std::min(kept.TailValue(0.001 / static_cast<double>(family)), FamilyChi2Bound(planar, family));
}

// Supernodal CHOLMOD for factors with large dense column blocks, CXSparse's simplicial
// factorisation otherwise (factor_density.h). The cut, 120 flops per factor entry, lies between
// the graphs each side wins on (docs/tuning.md, "Solver: why each robust step is there").
ceres::SparseLinearAlgebraLibraryType SparseLibraryFor(const PoseGraph& graph) {
  const bool any_3d = std::any_of(graph.nodes.begin(), graph.nodes.end(), [](const Node& node) { return !node.planar; });
  const double block_size = any_3d ? 6.0 : 3.0;
  const double work_per_entry = PredictFactorDensity(graph, [](const Edge&) { return true; }).work_per_entry * block_size;
  return work_per_entry > 120.0 ? ceres::SUITE_SPARSE : ceres::CX_SPARSE;
}

// At most this many kept loop closures are left out per round (one relaxation each).
constexpr size_t kMaxLeftOutPerRound = 16;
// Graphs with at most this many kept loop closures have each left out when their optimum fails
// the global chi-squared test (one relaxation each per round).
constexpr size_t kMaxExhaustiveLeftOut = 64;

// The kept loop closures not yet tested that stand out from the others, as positions in
// kept_loops (indices into graph.edges), largest first: their own chi2 over the variance
// factor of the others' chi2, or their standardised chi2 w (Baarda's, parallel to kept_loops;
// empty when it could not be computed) over `w_factor` (the others' factor of w, parallel
// too), beyond the family-wise bound. w is the linearised rise in the optimal cost the edge
// causes: it singles out a false loop closure the graph bent to absorb, whose own chi2 is
// small (intel with 50 % false loop closures: own chi2 0.14, w 14.0, the exact rise 14.0; the
// largest true one's w 1.4).
std::vector<size_t> LeaveOneOutCandidates(const PoseGraph& graph, const std::vector<size_t>& kept_loops,
                                          const std::vector<double>& w, const std::vector<double>& w_factor,
                                          const std::unordered_set<uint64_t>& tested) {
  if (kept_loops.size() < 10) return {};
  std::vector<std::pair<double, bool>> chi2s;
  for (const size_t k : kept_loops) chi2s.emplace_back(EdgeChi2(graph, graph.edges[k]), graph.edges[k].planar);
  const SpreadScale chi2_scale(chi2s);
  std::vector<std::pair<double, size_t>> standing_out;
  for (size_t t = 0; t < kept_loops.size(); ++t) {
    const Edge& e = graph.edges[kept_loops[t]];
    const double scaled = std::max(chi2s[t].first / chi2_scale.Without(t), w.empty() ? 0.0 : w[t] / w_factor[t]);
    if (!tested.count(e.id) && scaled > FamilyChi2Bound(e.planar, kept_loops.size())) standing_out.emplace_back(scaled, t);
  }
  std::sort(standing_out.begin(), standing_out.end(), std::greater<>());
  std::vector<size_t> out;
  for (size_t i = 0; i < standing_out.size() && i < kMaxLeftOutPerRound; ++i) out.push_back(standing_out[i].second);
  return out;
}

}  // namespace

absl::StatusOr<double> LeaveOneOutChi2Rise(const PoseGraph& solved, uint64_t edge_id, const OptimizerOptions& options) {
  PoseGraph without = solved;
  const auto it = std::find_if(without.edges.begin(), without.edges.end(), [&](const Edge& e) { return e.id == edge_id; });
  if (it == without.edges.end()) return absl::NotFoundError(absl::StrCat("no edge ", edge_id));
  without.edges.erase(it);
  OptimizerOptions relax = options;
  relax.robust = RobustMode::kNone;
  relax.initialization = Initialization::kNone;  // from the optimum with the edge
  auto summary = Optimize(&without, relax);
  if (!summary.ok()) return summary.status();
  return Chi2(solved) - Chi2(without);
}

namespace {

// A graph with few loop closures (MIT: 20 for 808 poses) bends its long odometry chains
// to fit a false one at little cost to that loop closure's own chi2, so that neither it
// nor the linearised tests single it out; the optimum as a whole fails the chi-squared
// test of its degrees of freedom (MIT with 9 false among its 29 loop closures: chi2 262
// for 45 degrees of freedom in the first round, rises up to 78).
// Then every kept loop closure is left out in turn, and the one whose absence lowers
// the optimal chi2 most is dropped when that rise, over the others' spread (their lower
// quartile against chi-squared's: with half the kept ones false a median is theirs; at
// least the stated spread), exceeds the family-wise bound. One per round: leaving out
// a true loop closure that contends with a false one lowers the cost too, but less
// than the false one while the true ones agree (what it gained on MIT: docs/tuning.md).
// `graph` holds every edge, `inliers` the solved graph without the outliers, `kept_loops` the
// kept loop closures' indices into graph.edges; the id of the loop closure to drop, if any.
std::optional<uint64_t> WorstLeftOutLoop(const PoseGraph& graph, const PoseGraph& inliers, const Gauge& inlier_gauge,
                                         const std::vector<size_t>& kept_loops, const OptimizerOptions& plain) {
  const double dof = DegreesOfFreedom(inliers, inlier_gauge);
  if (!(dof > 0.0) || Chi2(inliers) <= Chi2UpperQuantile(dof, 0.001)) return std::nullopt;
  std::vector<std::pair<double, size_t>> rises;  // (rise, edge index)
  std::vector<double> scaled;
  for (const size_t k : kept_loops) {
    const Edge& e = graph.edges[k];
    auto rise = LeaveOneOutChi2Rise(inliers, e.id, plain);
    if (!rise.ok()) continue;
    rises.emplace_back(*rise, k);
    scaled.push_back(*rise / Chi2LowerQuartile(e.planar));
  }
  const double variance_factor = scaled.size() >= 10 ? std::max(1.0, QuantileInPlace(scaled, 0.25)) : 1.0;
  const auto worst = std::max_element(rises.begin(), rises.end());
  if (worst == rises.end()) return std::nullopt;
  const Edge& e = graph.edges[worst->second];
  if (worst->first / variance_factor <= FamilyChi2Bound(e.planar, kept_loops.size())) return std::nullopt;
  return e.id;
}

}  // namespace

absl::Status ValidateForSolve(const PoseGraph& graph) {
  for (const Edge& e : graph.edges) {
    const Node* from = graph.FindNode(e.from_id);
    const Node* to = graph.FindNode(e.to_id);
    if (!from || !to) {
      return absl::FailedPreconditionError(absl::StrCat(
          "edge ", e.id, " names node ", from ? e.to_id : e.from_id, ", which does not exist"));
    }
    if (from->planar != e.planar || to->planar != e.planar) {
      return absl::FailedPreconditionError(absl::StrCat(
          "edge ", e.id, ": a ", e.planar ? "planar" : "3D", " edge must join ",
          e.planar ? "planar" : "3D", " nodes"));
    }
  }
  return absl::OkStatus();
}

double Chi2(const PoseGraph& graph) {
  double chi2 = 0.0;
  for (const Edge& e : graph.edges) chi2 += EdgeChi2(graph, e);
  return chi2;
}

namespace {

// Inter-robot edges that join separate components go through the merge gate: each component
// is first solved alone (the robots' own maps), the gate judges the links on those solutions,
// the components it merges are placed rigidly by their first consistent link, and everything
// but the held edges is then solved from there. `handled` is false when no inter-robot edge
// joins two components (the ordinary solve applies).
// Odometry chi2 (and its degrees of freedom) of each component: a merge on links that agree
// with each other but not with the world (a look-alike place seen again and again) has to bend
// the robots' own maps.
struct ComponentChi2 {
  std::vector<double> chi2;
  std::vector<size_t> dof;
};
ComponentChi2 OdometryChi2ByComponent(const PoseGraph& g, const graph::ComponentInfo& components) {
  ComponentChi2 out{std::vector<double>(components.count, 0.0), std::vector<size_t>(components.count, 0)};
  for (const Edge& e : g.edges) {
    if (e.kind != EdgeKind::kOdometry) continue;
    const int c = components.component_of_node[g.node_index.at(e.from_id)];
    out.chi2[c] += EdgeChi2(g, e);
    out.dof[c] += e.planar ? 3 : 6;
  }
  return out;
}

// Places merged components: moves the side of each merging edge that is not yet placed so that
// the edge holds exactly. The group holding the earliest node stays where it is: it keeps the
// map's frame (the gauge of the merged solve is that node).
void PlaceMergedComponents(PoseGraph* working, const graph::ComponentInfo& components,
                           const std::vector<uint64_t>& merging_edge_ids,
                           const std::unordered_map<uint64_t, const Edge*>& edge_by_id) {
  std::vector<int> group(components.count);
  std::iota(group.begin(), group.end(), 0);
  std::vector<size_t> first_node(components.count, working->nodes.size());
  for (size_t i = 0; i < working->nodes.size(); ++i) {
    first_node[components.component_of_node[i]] = std::min(first_node[components.component_of_node[i]], i);
  }
  const std::function<int(int)> find = [&](int c) { return group[c] == c ? c : group[c] = find(group[c]); };
  for (uint64_t id : merging_edge_ids) {
    const Edge& e = *edge_by_id.at(id);
    size_t a = working->node_index.at(e.from_id), b = working->node_index.at(e.to_id);
    int ga = find(components.component_of_node[a]), gb = find(components.component_of_node[b]);
    if (ga == gb) continue;
    // T_map_b := T_map_a * T_a_b moves b's group; swap roles when b's group holds the frame.
    Pose3 T_a_b = e.T_from_to;
    if (first_node[gb] < first_node[ga]) {
      std::swap(a, b);
      std::swap(ga, gb);
      T_a_b = T_a_b.Inverse();
    }
    const Pose3 move = working->nodes[a].T_map_node * T_a_b * working->nodes[b].T_map_node.Inverse();
    for (size_t i = 0; i < working->nodes.size(); ++i) {
      if (find(components.component_of_node[i]) == gb) working->nodes[i].T_map_node = move * working->nodes[i].T_map_node;
    }
    group[gb] = ga;
    first_node[ga] = std::min(first_node[ga], first_node[gb]);
  }
}

// Undoes merges that bend a robot's map: its odometry chi2 may grow by what the links' own
// degrees of freedom explain plus three standard deviations of a chi2 of its dimension.
// Whether any was undone.
bool UndoBendingMerges(const ComponentChi2& before, const ComponentChi2& after, const std::vector<uint64_t>& lowest,
                       bool planar, std::vector<ComponentLink>* links) {
  bool undone = false;
  for (ComponentLink& link : *links) {
    if (!link.merged) continue;
    double growth = 0.0, allowed = static_cast<double>(link.consistent) * (planar ? 3 : 6);
    for (uint64_t name : {link.component_a, link.component_b}) {
      int c = -1;
      for (int k = 0; k < static_cast<int>(lowest.size()); ++k)
        if (lowest[k] == name) c = k;
      if (c < 0) continue;
      growth += after.chi2[c] - before.chi2[c];
      allowed += 3.0 * std::sqrt(2.0 * static_cast<double>(before.dof[c]));
    }
    if (growth <= allowed) continue;
    link.merged = false;
    link.reason = absl::StrCat("not merged: the ", link.consistent,
                               " mutually consistent inter-robot edges would bend the robots' maps (odometry chi2 +",
                               absl::StrFormat("%.0f", growth), ", at most ", absl::StrFormat("%.0f", allowed),
                               " expected)");
    undone = true;
  }
  return undone;
}

// Holds every link of the pairs no longer merged.
void HoldUndoneLinks(const PoseGraph& judged, const graph::ComponentInfo& components, const std::vector<uint64_t>& lowest,
                     const std::unordered_map<uint64_t, const Edge*>& edge_by_id, MergeGateResult* gate) {
  std::set<std::pair<uint64_t, uint64_t>> undone_pairs;
  for (const ComponentLink& link : gate->links)
    if (!link.merged) undone_pairs.insert({link.component_a, link.component_b});
  std::vector<uint64_t> still_merging;
  for (uint64_t id : gate->merging_edge_ids) {
    const Edge& e = *edge_by_id.at(id);
    uint64_t ca = lowest[components.component_of_node[judged.node_index.at(e.from_id)]];
    uint64_t cb = lowest[components.component_of_node[judged.node_index.at(e.to_id)]];
    if (ca > cb) std::swap(ca, cb);
    (undone_pairs.count({ca, cb}) ? gate->held_edge_ids : still_merging).push_back(id);
  }
  gate->merging_edge_ids = still_merging;
  std::sort(gate->held_edge_ids.begin(), gate->held_edge_ids.end());
}

absl::StatusOr<OptimizeSummary> OptimizeThroughMergeGate(PoseGraph* graph, const OptimizerOptions& options,
                                                         bool* handled) {
  *handled = false;
  const MergeGateResult before = GateInterRobotEdges(*graph, options.merge_gate);
  if (before.links.empty()) return OptimizeSummary{};
  *handled = true;
  OptimizerOptions inner = options;
  inner.merge_gate.min_links = 0;
  std::unordered_set<uint64_t> crossing(before.merging_edge_ids.begin(), before.merging_edge_ids.end());
  crossing.insert(before.held_edge_ids.begin(), before.held_edge_ids.end());
  PoseGraph separate = *graph;
  separate.edges.erase(std::remove_if(separate.edges.begin(), separate.edges.end(),
                                      [&](const Edge& e) { return crossing.count(e.id) > 0; }),
                       separate.edges.end());
  auto alone = Optimize(&separate, inner);
  if (!alone.ok()) return alone.status();

  PoseGraph judged = *graph;
  for (size_t i = 0; i < judged.nodes.size(); ++i) judged.nodes[i].T_map_node = separate.nodes[i].T_map_node;
  MergeGateResult gate = GateInterRobotEdges(judged, options.merge_gate);
  const graph::ComponentInfo components = graph::ConnectedComponents(separate);
  // Each component's lowest node id: how the gate names it.
  std::vector<uint64_t> lowest(components.count, std::numeric_limits<uint64_t>::max());
  for (size_t i = 0; i < judged.nodes.size(); ++i) {
    lowest[components.component_of_node[i]] = std::min(lowest[components.component_of_node[i]], judged.nodes[i].id);
  }
  std::unordered_map<uint64_t, const Edge*> edge_by_id;
  for (const Edge& e : judged.edges) edge_by_id[e.id] = &e;
  const ComponentChi2 before_chi2 = OdometryChi2ByComponent(judged, components);

  PoseGraph working;
  absl::StatusOr<OptimizeSummary> summary = absl::InternalError("no merged solve");
  for (int attempt = 0; attempt <= static_cast<int>(gate.links.size()); ++attempt) {
    working = judged;
    PlaceMergedComponents(&working, components, gate.merging_edge_ids, edge_by_id);
    const std::unordered_set<uint64_t> held(gate.held_edge_ids.begin(), gate.held_edge_ids.end());
    working.edges.erase(std::remove_if(working.edges.begin(), working.edges.end(),
                                       [&](const Edge& e) { return held.count(e.id) > 0; }),
                        working.edges.end());
    inner.initialization = Initialization::kNone;  // from the placed solutions of the components
    summary = Optimize(&working, inner);
    if (!summary.ok()) return summary.status();
    const ComponentChi2 after_chi2 = OdometryChi2ByComponent(working, components);
    if (!UndoBendingMerges(before_chi2, after_chi2, lowest, graph->nodes.front().planar, &gate.links)) break;
    HoldUndoneLinks(judged, components, lowest, edge_by_id, &gate);  // and solve again
  }
  for (size_t i = 0; i < graph->nodes.size(); ++i) graph->nodes[i].T_map_node = working.nodes[i].T_map_node;
  summary->edges = graph->edges.size();
  summary->init_seconds += alone->init_seconds + alone->solve_seconds;
  summary->held_edge_ids = gate.held_edge_ids;
  summary->merges = gate.links;
  return summary;
}

// The loop closures the pairwise filter found no neighbour for (isolated: one per revisit, or
// false ones between random places) that the rest predicts beyond the family-wise bound on their
// stated information. The rest: every edge but the robust ones the filter removed or could not
// check, relaxed on its own (the odometry and the runs of mutually consistent loop closures).
// An isolated loop closure that fits that optimum within the bound is predicted within it too
// (the poses' uncertainty only widens S = I + J P J^T), so only the others are predicted.
// Random false loop closures are mostly isolated and fill the factor GNC relaxes; a true
// isolated one predicted beyond the bound is taken back by the rounds once it fits (docs/
// tuning.md, "Solver: why each robust step is there"). Loop closures between components of the
// rest (across an odometry gap) are not tested. Empty when nothing is isolated or the
// prediction cannot be made (a rank-deficient rest).
std::vector<uint64_t> IsolatedLoopsOffPrediction(const PoseGraph& graph, const PairwiseConsistencyResult& pcm,
                                                 const OptimizerOptions& options) {
  if (pcm.isolated_edge_ids.empty()) return {};
  const std::unordered_set<uint64_t> isolated(pcm.isolated_edge_ids.begin(), pcm.isolated_edge_ids.end());
  const std::unordered_set<uint64_t> removed(pcm.rejected_edge_ids.begin(), pcm.rejected_edge_ids.end());
  // The prediction costs a relaxation of the rest, with whatever false loop closures passed the
  // filter in it. It runs where the isolated loop closures at least double the work of each
  // factorisation GNC would do (the factor's work predicted from the graph, factor_density.h),
  // not where they hardly change it (the ratios per benchmark: docs/tuning.md).
  const auto work = [&](const std::function<bool(const Edge&)>& include) {
    return PredictFactorDensity(graph, include).Flops(1.0);  // the block size cancels in the ratio
  };
  const double work_with = work([&](const Edge& e) { return !removed.count(e.id); });
  const double work_without = work([&](const Edge& e) { return !removed.count(e.id) && !isolated.count(e.id); });
  if (work_with <= 2.0 * work_without) return {};
  PoseGraph rest = graph;
  rest.edges.clear();
  std::vector<size_t> in_problem;
  for (size_t k = 0; k < graph.edges.size(); ++k) {
    const Edge& e = graph.edges[k];
    if (isolated.count(e.id) || removed.count(e.id)) continue;  // the filter judges loop closures only
    in_problem.push_back(k);
    rest.edges.push_back(e);
  }
  OptimizerOptions plain = options;
  plain.robust = RobustMode::kNone;
  plain.initialization = Initialization::kChordal;
  if (auto solved = Optimize(&rest, plain); !solved.ok()) return {};
  PoseGraph at_rest = graph;
  for (size_t i = 0; i < graph.nodes.size(); ++i) at_rest.nodes[i].T_map_node = rest.nodes[i].T_map_node;
  // Between two components of the rest nothing predicts the loop closure (each has its own gauge).
  const Gauge gauge = ChooseGauge(rest, options.fixed_ids);
  const auto component = [&](uint64_t id) { return gauge.components.component_of_node[rest.node_index.at(id)]; };
  std::vector<size_t> tested;
  for (size_t k = 0; k < graph.edges.size(); ++k) {
    const Edge& e = graph.edges[k];
    if (isolated.count(e.id) && component(e.from_id) == component(e.to_id) &&
        EdgeChi2(at_rest, e) > FamilyChi2Bound(e.planar, isolated.size()))
      tested.push_back(k);
  }
  if (tested.empty()) return {};
  const auto d2 = PredictedEdgeChi2(at_rest, in_problem, gauge.constant_nodes, tested, options.num_threads);
  if (!d2.ok()) return {};
  std::vector<uint64_t> off;
  for (size_t t = 0; t < tested.size(); ++t) {
    const Edge& e = graph.edges[tested[t]];
    if ((*d2)[t] > FamilyChi2Bound(e.planar, isolated.size())) off.push_back(e.id);
  }
  return off;
}

// What the pairwise filter (pcm+gnc) keeps out of the problem, and the scale the rest is
// judged on.
struct FilterVerdict {
  std::unordered_set<uint64_t> pairwise_rejected;
  std::unordered_set<uint64_t> prediction_rejected;  // isolated ones the rest predicts far off
  double filter_scale = 1.0;                          // < 1: on the data's scale
};

// Pairwise-inconsistent loop closures never enter the problem.
FilterVerdict FilterLoopClosures(const PoseGraph* graph, const OptimizerOptions& options, OptimizeSummary* summary_out) {
  OptimizeSummary& summary = *summary_out;
  FilterVerdict verdict;
  std::unordered_set<uint64_t>& pairwise_rejected = verdict.pairwise_rejected;
  std::unordered_set<uint64_t>& prediction_rejected = verdict.prediction_rejected;
  // Where the loop closures' pairwise spread says their information understates their
  // precision by far (pairwise_consistency.h), everything after the filter judges on the data's
  // scale, not the stated one:
  //  - GNC's bound and what the filter removed, on the filter's bound squared as a variance
  //    factor (parking-garage: 3e-5 to 9e-5 with 10-50 % false loop closures). Scaling every
  //    robust edge's bound by s is relaxing the graph with all its information divided by s:
  //    on the stated bounds the weakly held map bends to the false loop closures the filter let
  //    through until they fit (parking-garage, 30 %: 11 of 1978 passed the filter, 527 were kept
  //    in the end, the map 148 m RMS off the clean optimum, chi2 gap 5220);
  //  - the final rounds' fit and first prediction, on the kept loop closures' own variance
  //    factor at each optimum (data_scale below).
  double& filter_scale = verdict.filter_scale;
  if (options.robust == RobustMode::kPcmGnc) {
    const PairwiseConsistencyOptions filter;
    const auto filter_start = std::chrono::steady_clock::now();
    const PairwiseConsistencyResult pcm = CheckPairwiseConsistency(*graph, filter);
    summary.filter_seconds = Seconds(filter_start);
    if (pcm.bound_from_data) filter_scale = std::pow(pcm.bound / filter.sigma_bound, 2);
    summary.loop_closure_scale = filter_scale;
    pairwise_rejected.insert(pcm.rejected_edge_ids.begin(), pcm.rejected_edge_ids.end());
    summary.rejected_edge_ids = pcm.rejected_edge_ids;
    summary.pairwise_rejected = pcm.rejected_edge_ids.size();
    // Isolated loop closures the checked ones predict far off stay out of GNC as well, judged
    // afterwards like any edge GNC rejected (on the stated scale, not the filter's).
    const auto prediction_start = std::chrono::steady_clock::now();
    const std::vector<uint64_t> off = IsolatedLoopsOffPrediction(*graph, pcm, options);
    summary.prediction_seconds = Seconds(prediction_start);
    prediction_rejected.insert(off.begin(), off.end());
    summary.rejected_edge_ids.insert(summary.rejected_edge_ids.end(), off.begin(), off.end());
    summary.prediction_rejected = off.size();
  }
  return verdict;
}

// The initial guess the options ask for.
absl::Status InitializePoses(PoseGraph* graph, const OptimizerOptions& options) {
  if (options.initialization == Initialization::kChordal && options.robust != RobustMode::kNone) {
    // Outlier-prone edges stay out of the linear (non-robust) initialisation.
    PoseGraph trusted = *graph;
    trusted.edges.erase(std::remove_if(trusted.edges.begin(), trusted.edges.end(), IsRobustKind),
                        trusted.edges.end());
    if (auto s = ChordalInitialize(&trusted, options.fixed_ids); !s.ok()) return s;
    for (size_t i = 0; i < graph->nodes.size(); ++i) {
      graph->nodes[i].T_map_node = trusted.nodes[i].T_map_node;
    }
  } else if (options.initialization == Initialization::kChordal) {
    if (auto s = ChordalInitialize(graph, options.fixed_ids); !s.ok()) return s;
  } else if (options.initialization == Initialization::kOdometry) {
    if (auto s = OdometryInitialize(graph, options.fixed_ids); !s.ok()) return s;
  }
  return absl::OkStatus();
}

// The graph as a Ceres problem: one block per node, one residual per edge the filter kept;
// robust edges behind a loss wrapper that GNC re-weights between solves.
struct Relaxation {
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ParameterBlock> blocks;
  std::vector<std::pair<size_t, ceres::LossFunctionWrapper*>> robust_losses;  // edge index
  ceres::Solver::Options solver_options;

  void WriteBack(PoseGraph* graph) const {
    for (size_t i = 0; i < graph->nodes.size(); ++i) {
      Node& node = graph->nodes[i];
      const auto& b = blocks[i];
      if (node.planar) {
        node.T_map_node = PoseFromPlanar(b[0], b[1], WrapAngle(b[2]));
      } else {
        node.T_map_node.translation = Eigen::Vector3d(b[0], b[1], b[2]);
        node.T_map_node.rotation = Eigen::Quaterniond(b[6], b[3], b[4], b[5]).normalized();
      }
    }
  }
};

std::unique_ptr<Relaxation> BuildRelaxation(const PoseGraph& graph, const OptimizerOptions& options,
                                            const FilterVerdict& filter, const Gauge& gauge) {
  auto relaxation = std::make_unique<Relaxation>();
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::TAKE_OWNERSHIP;
  relaxation->problem = std::make_unique<ceres::Problem>(problem_options);
  ceres::Problem& problem = *relaxation->problem;
  relaxation->blocks = AddNodeBlocks(graph, &problem);
  for (size_t k = 0; k < graph.edges.size(); ++k) {
    const Edge& e = graph.edges[k];
    if (filter.pairwise_rejected.count(e.id) || filter.prediction_rejected.count(e.id)) continue;
    ceres::LossFunction* loss = nullptr;
    if (options.robust != RobustMode::kNone && IsRobustKind(e)) {
      const double scale = std::sqrt(Chi2Threshold(e, options.robust_chi2_threshold));
      ceres::LossFunction* inner = options.robust == RobustMode::kHuber ? static_cast<ceres::LossFunction*>(new ceres::HuberLoss(scale))
                                   : options.robust == RobustMode::kCauchy ? static_cast<ceres::LossFunction*>(new ceres::CauchyLoss(scale))
                                   : static_cast<ceres::LossFunction*>(new ceres::ScaledLoss(nullptr, 1.0, ceres::TAKE_OWNERSHIP));
      auto* wrapper = new ceres::LossFunctionWrapper(inner, ceres::TAKE_OWNERSHIP);
      relaxation->robust_losses.emplace_back(k, wrapper);
      loss = wrapper;
    }
    AddEdgeResidual(graph, e, loss, &relaxation->blocks, &problem);
  }
  for (size_t i : gauge.constant_nodes) problem.SetParameterBlockConstant(relaxation->blocks[i].data());

  ceres::Solver::Options& solver_options = relaxation->solver_options;
  solver_options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  solver_options.sparse_linear_algebra_library_type = SparseLibraryFor(graph);
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.num_threads = options.num_threads;
  solver_options.function_tolerance = options.function_tolerance;
  solver_options.gradient_tolerance = options.gradient_tolerance;
  solver_options.parameter_tolerance = options.parameter_tolerance;
  solver_options.logging_type = ceres::SILENT;
  solver_options.initial_trust_region_radius = options.initial_trust_region_radius;
  return relaxation;
}

  // GNC with Geman-McClure: rho_mu(r2) = mu c2 r2 / (mu c2 + r2). Each step fixes the weights
  // w = (mu c2 / (mu c2 + r2))^2 at the current residuals, solves the weighted problem, and
  // lowers mu by 1.4 until mu = 1, where rho is Geman-McClure itself.
void RelaxWithGnc(PoseGraph* graph, Relaxation* relaxation, const OptimizerOptions& options, double filter_scale,
                  OptimizeSummary* summary_out, ceres::Solver::Summary* ceres_summary_out, int* iterations) {
  OptimizeSummary& summary = *summary_out;
  ceres::Solver::Summary& ceres_summary = *ceres_summary_out;
  int& total_iterations = *iterations;
  auto& robust_losses = relaxation->robust_losses;
  ceres::Problem& problem = *relaxation->problem;
  const ceres::Solver::Options& solver_options = relaxation->solver_options;
  const auto write_back = [&] { relaxation->WriteBack(graph); };
  std::vector<double> weights(robust_losses.size(), 1.0);
  // The kernel's bound, on the filter's scale (1 unless the pairwise filter narrowed).
  const auto kernel_bound = [&](const Edge& e) {
    return Chi2Threshold(e, options.robust_chi2_threshold) * filter_scale;
  };
  const auto gnc_start = std::chrono::steady_clock::now();
  double mu = 1.0;
  for (size_t r = 0; r < robust_losses.size(); ++r) {
    const Edge& e = graph->edges[robust_losses[r].first];
    mu = std::max(mu, 2.0 * EdgeChi2(*graph, e) / kernel_bound(e));
  }
  for (;;) {
    for (size_t r = 0; r < robust_losses.size(); ++r) {
      const Edge& e = graph->edges[robust_losses[r].first];
      const double c2 = kernel_bound(e);
      const double r2 = EdgeChi2(*graph, e);
      weights[r] = std::pow(mu * c2 / (mu * c2 + r2), 2);
      robust_losses[r].second->Reset(new ceres::ScaledLoss(nullptr, weights[r], ceres::TAKE_OWNERSHIP),
                                     ceres::TAKE_OWNERSHIP);
    }
    ceres::Solver::Options step_options = solver_options;
    if (mu > 1.0) step_options.function_tolerance = options.gnc_step_function_tolerance;
    ceres::Solve(step_options, &problem, &ceres_summary);
    total_iterations += static_cast<int>(ceres_summary.iterations.size()) - 1;
    write_back();
    ++summary.gnc_steps;
    if (mu <= 1.0 || summary.gnc_steps > 100) break;
    mu = std::max(1.0, mu / 1.4);
  }
  for (size_t r = 0; r < robust_losses.size(); ++r) {
    const Edge& e = graph->edges[robust_losses[r].first];
    const double c2 = kernel_bound(e);
    // An outlier lies beyond the chi2 bound (Geman-McClure weight below 1/4), the same rule
    // as for Huber and Cauchy; a weight-1/2 cut would also drop inliers in the distribution's
    // tail (chi2 above 0.41 of the bound), which the benchmarks' true loops reach.
    if (EdgeChi2(*graph, e) > c2) summary.rejected_edge_ids.push_back(e.id);
  }
  summary.gnc_seconds = Seconds(gnc_start);
}

// One solve; with Huber or Cauchy, the robust edges beyond their bound are the outliers.
void RelaxOnce(PoseGraph* graph, Relaxation* relaxation, const OptimizerOptions& options, OptimizeSummary* summary,
               ceres::Solver::Summary* ceres_summary, int* total_iterations) {
  ceres::Solve(relaxation->solver_options, relaxation->problem.get(), ceres_summary);
  *total_iterations = static_cast<int>(ceres_summary->iterations.size()) - 1;
  relaxation->WriteBack(graph);
  if (options.robust == RobustMode::kNone) return;
  for (const auto& [k, loss] : relaxation->robust_losses) {
    const Edge& e = graph->edges[k];
    if (EdgeChi2(*graph, e) > Chi2Threshold(e, options.robust_chi2_threshold)) summary->rejected_edge_ids.push_back(e.id);
  }
}

// What the rounds after GNC carry from one optimum to the next.
struct RoundState {
  std::unordered_set<uint64_t> outliers;
  std::unordered_set<uint64_t> snooped_out;  // dropped by data snooping: out but for a second chance
  std::unordered_set<uint64_t> tried;        // tested on prediction once
  std::unordered_set<uint64_t> loo_tested;   // left out once to measure the rise in chi2
  std::unordered_set<uint64_t> readmitted;   // taken back on a second chance (one each)
  bool final_check = false;                  // the last round changed nothing: second chances
};

// A round's verdicts at one optimum.
struct RoundJudgement {
  std::unordered_set<uint64_t> predicted;  // rejected loop closures the inliers predict within the bound
  double data_scale = 1.0;
  double fit_tail[2] = {0.0, 0.0};  // [planar]: the chi2 tail over every loop closure
};

// The bound's scale for edge `e`: what the pairwise filter removed is judged on its scale.
double ScaleFor(const FilterVerdict& filter, const Edge& e, double scale) {
  return filter.pairwise_rejected.count(e.id) ? std::min(scale, filter.filter_scale) : scale;
}

// The loop closures a round tests: those in the problem (kept ones testable for snooping) and
// the rejected ones to test on prediction.
struct EdgesUnderTest {
  std::vector<size_t> in_problem, kept_loops, tested;  // edge indices
};

EdgesUnderTest SelectEdges(const PoseGraph& graph, const RoundState& state) {
  EdgesUnderTest edges;
  for (size_t k = 0; k < graph.edges.size(); ++k) {
    const Edge& e = graph.edges[k];
    const bool testable = IsTestableLoop(e);
    if (!state.outliers.count(e.id)) {
      edges.in_problem.push_back(k);
      if (testable) edges.kept_loops.push_back(k);
    } else if (testable && (!state.tried.count(e.id) || (state.final_check && !state.readmitted.count(e.id)))) {
      edges.tested.push_back(k);
    }
  }
  // The poses' covariance costs two elimination-tree paths per tested edge: only the
  // kMaxPredicted rejected edges that fit best (by chi2) are tested, the plausible ones (a
  // false loop closure misses by metres, one in a drifted region by the drift).
  constexpr size_t kMaxPredicted = 512;
  if (edges.tested.size() > kMaxPredicted) {
    std::nth_element(edges.tested.begin(), edges.tested.begin() + kMaxPredicted, edges.tested.end(),
                     [&](size_t a, size_t b) { return EdgeChi2(graph, graph.edges[a]) < EdgeChi2(graph, graph.edges[b]); });
    edges.tested.resize(kMaxPredicted);
  }
  return edges;
}

// How far the information misstates the kept loop closures' spread, from their standardised
// errors w: the scale of the tests of w and of the exact rise w linearises. Edges no other
// checks (w = 0) take no part in it.
struct KeptSpread {
  KeptSpread(const PoseGraph& graph, const std::vector<size_t>& kept_loops, const std::vector<double>& w, bool with_tails)
      : scale(Positive(graph, kept_loops, w, &positive_of)), tails(with_tails) {
    variance_factor = scale.Factor();
    factor_without.resize(w.size());
    for (size_t t = 0; t < w.size(); ++t) factor_without[t] = scale.Without(positive_of[t]);
  }
  // The w tail at a family's level, by planar-ness (0 without tails).
  std::array<double, 2> Tail(size_t tests) const {
    return tails ? std::array<double, 2>{FamilyTailBound(scale, false, tests), FamilyTailBound(scale, true, tests)}
                 : std::array<double, 2>{0.0, 0.0};
  }

  std::vector<size_t> positive_of;
  SpreadScale scale;
  bool tails;
  double variance_factor = 1.0;
  std::vector<double> factor_without;  // [t]: the factor without kept loop t's own w

 private:
  static SpreadScale Positive(const PoseGraph& graph, const std::vector<size_t>& kept_loops, const std::vector<double>& w,
                              std::vector<size_t>* positive_of) {
    std::vector<std::pair<double, bool>> positive;
    positive_of->assign(w.size(), SIZE_MAX);
    for (size_t t = 0; t < w.size(); ++t) {
      if (w[t] <= 0.0) continue;
      (*positive_of)[t] = positive.size();
      positive.emplace_back(w[t], graph.edges[kept_loops[t]].planar);
    }
    return SpreadScale(positive);
  }
};

// Pope's tau test on what prediction took back: the standardised errors w over the variance
// factor against the family-wise bound. A factor fitted to all kept loops does not shrink as
// the largest are dropped.
void SnoopTakenBack(const PoseGraph& graph, const EdgesUnderTest& edges, const std::vector<double>& w,
                    const KeptSpread& spread, RoundState* state) {
  if (state->tried.empty() || w.empty()) return;
  const double bound_planar = FamilyChi2Bound(true, state->tried.size());
  const double bound_3d = FamilyChi2Bound(false, state->tried.size());
  const std::array<double, 2> snoop_tail = spread.Tail(state->tried.size());
  for (size_t t = 0; t < edges.kept_loops.size(); ++t) {
    const Edge& e = graph.edges[edges.kept_loops[t]];
    if (!state->tried.count(e.id)) continue;  // only what prediction took back is snooped
    if (w[t] / spread.factor_without[t] > (e.planar ? bound_planar : bound_3d) && w[t] > snoop_tail[e.planar]) {
      state->snooped_out.insert(e.id);
    }
  }
}

// Kept loop closures that stand out from the data's own spread are tested exactly: the rise in
// the optimal cost they cause, chi2 with them minus chi2 relaxed without them, is their
// likelihood-ratio statistic, over the same variance factor. It catches what the linearised
// tests cannot: a false loop closure that a weakly constrained region bends to fit. A graph
// with few loop closures whose optimum fails the global test loses its worst one
// (WorstLeftOutLoop).
void LeaveOutStandouts(const PoseGraph& graph, const PoseGraph& inliers, const Gauge& inlier_gauge,
                       const EdgesUnderTest& edges, const std::vector<double>& w, const KeptSpread& spread,
                       const OptimizerOptions& plain, RoundState* state) {
  bool left_out = false;
  const std::array<double, 2> rise_tail = spread.Tail(edges.kept_loops.size());
  for (const size_t t : LeaveOneOutCandidates(graph, edges.kept_loops, w, spread.factor_without, state->loo_tested)) {
    const Edge& e = graph.edges[edges.kept_loops[t]];
    state->loo_tested.insert(e.id);
    auto rise = LeaveOneOutChi2Rise(inliers, e.id, plain);
    const double factor = w.empty() ? 1.0 : spread.factor_without[t];
    if (rise.ok() && *rise / factor > FamilyChi2Bound(e.planar, edges.kept_loops.size()) && *rise > rise_tail[e.planar]) {
      state->snooped_out.insert(e.id);
      left_out = true;
    }
  }
  if (!left_out && edges.kept_loops.size() <= kMaxExhaustiveLeftOut) {
    if (auto worst = WorstLeftOutLoop(graph, inliers, inlier_gauge, edges.kept_loops, plain)) {
      state->snooped_out.insert(*worst);
    }
  }
}

// Rejected loop closures the inliers predict within the family-wise bound over the edges
// tested come back (and are data-snooped at the next optimum). A second chance, at the optimum
// the rounds settled on, is judged on the data's own spread where it is narrower than stated.
void AdmitPredicted(const PoseGraph& graph, const EdgesUnderTest& edges, const std::vector<double>& d2,
                    const FilterVerdict& filter, double data_scale, double second_scale, RoundState* state,
                    std::unordered_set<uint64_t>* predicted) {
  const double admit_planar = FamilyChi2Bound(true, edges.tested.size());
  const double admit_3d = FamilyChi2Bound(false, edges.tested.size());
  for (size_t t = 0; t < edges.tested.size(); ++t) {
    const Edge& e = graph.edges[edges.tested[t]];
    const bool second_chance = state->tried.count(e.id) > 0;
    const double scale = ScaleFor(filter, e, second_chance ? second_scale : data_scale);
    if (d2[t] / scale <= (e.planar ? admit_planar : admit_3d)) {
      predicted->insert(e.id);
      state->tried.insert(e.id);
      if (second_chance) {
        state->snooped_out.erase(e.id);
        state->readmitted.insert(e.id);
        state->loo_tested.erase(e.id);
      }
    }
  }
}

// Loop closures are judged against each optimum: in when they fit the bound, out when they
// exceed it (a false one that slipped through and still does not fit). The bounds' scale is
// the stated information's (1), or where the pairwise filter found the loop closures far more
// precise than stated, their own variance factor (below 1; docs/tuning.md, the rounds' bounds).
RoundJudgement JudgeAtOptimum(const PoseGraph* graph, const PoseGraph& inliers, const OptimizerOptions& options,
                              const OptimizerOptions& plain, const FilterVerdict& filter, RoundState* state) {
  RoundJudgement verdict;
  const EdgesUnderTest edges = SelectEdges(*graph, *state);
  const Gauge inlier_gauge = ChooseGauge(inliers, options.fixed_ids);
  // The kept loop closures' standardised errors and the rejected ones' prediction, both at
  // this optimum, from one factorisation.
  EdgeTests edge_tests = StandardisedAndPredictedEdgeChi2(*graph, edges.in_problem, inlier_gauge.constant_nodes,
                                                          edges.kept_loops, edges.tested, options.num_threads);
  const std::vector<double> w = edge_tests.standardised.ok() ? *edge_tests.standardised : std::vector<double>();
  // Where the filter narrowed, the kept loop closures' own tails widen two verdicts
  // (SpreadScale::TailValue at the family's level, never beyond the stated bound; neither
  // elsewhere nor below 1000 kept loop closures): a loop closure fits within their chi2's
  // tail over every loop closure, and the tests of w (snooping, the left-out rise) drop only
  // beyond their w's tail too; the prediction keeps its bounds (docs/tuning.md).
  const bool tails = filter.filter_scale < 1.0;
  const KeptSpread spread(*graph, edges.kept_loops, w, tails);
  if (tails) {
    verdict.data_scale = std::min(1.0, spread.scale.FactorWithTail());
    std::vector<std::pair<double, bool>> kept_chi2;
    for (const size_t k : edges.kept_loops) kept_chi2.emplace_back(EdgeChi2(*graph, graph->edges[k]), graph->edges[k].planar);
    const SpreadScale chi2_scale(kept_chi2);
    const size_t testable_loops = edges.kept_loops.size() + static_cast<size_t>(std::count_if(
        graph->edges.begin(), graph->edges.end(), [&](const Edge& e) { return state->outliers.count(e.id) && IsTestableLoop(e); }));
    for (const bool planar : {false, true}) verdict.fit_tail[planar] = FamilyTailBound(chi2_scale, planar, testable_loops);
  }
  SnoopTakenBack(*graph, edges, w, spread, state);
  LeaveOutStandouts(*graph, inliers, inlier_gauge, edges, w, spread, plain, state);
  if (edge_tests.predicted.ok()) {
    // A first chance on data_scale; on the data's scale a second one too (the tail-free
    // factor would be stricter than the first).
    const double second_scale = tails ? verdict.data_scale : std::min(1.0, spread.variance_factor);
    AdmitPredicted(*graph, edges, *edge_tests.predicted, filter, verdict.data_scale, second_scale, state, &verdict.predicted);
  }
  return verdict;
}

// Loop closures in when they fit this optimum's bounds, out when not; how many changed side.
size_t UpdateOutliers(const PoseGraph* graph, const OptimizerOptions& options, const FilterVerdict& filter,
                      const RoundJudgement& verdict, RoundState* state) {
  std::unordered_set<uint64_t>& outliers = state->outliers;
  const std::unordered_set<uint64_t>& snooped_out = state->snooped_out;
  const std::unordered_set<uint64_t>& predicted = verdict.predicted;
  const double data_scale = verdict.data_scale;
  const double (&fit_tail)[2] = verdict.fit_tail;
  const auto scale_for = [&](const Edge& e, double scale) { return ScaleFor(filter, e, scale); };
  size_t changed = 0;
  for (const Edge& e : graph->edges) {
    if (!IsRobustKind(e)) continue;
    const double chi2 = EdgeChi2(*graph, e);
    const bool fits = (chi2 <= OutlierChi2(e, options.outlier_chi2_threshold) * scale_for(e, data_scale) ||
                       chi2 <= fit_tail[e.planar] || predicted.count(e.id) > 0) &&
                      !snooped_out.count(e.id);
    if (fits == (outliers.count(e.id) > 0)) {
      if (fits) {
        outliers.erase(e.id);
      } else {
        outliers.insert(e.id);
      }
      ++changed;
    }
  }
  return changed;
}

// GNC decides which edges are outliers; its poses can still sit in a poorer basin than the
// inliers' optimum, so the inliers, chordally initialised with their loop closures, are relaxed
// to that optimum, in warm-started (live) solves too. At that optimum, rejected edges that fit
// within the bound (true loop closures GNC or the pairwise filter were unsure of) are taken
// back, kept ones that do not fit are dropped, and the graph is relaxed again, until nothing
// changes (at most sixteen rounds). Each rejected edge is also tested once against the inliers'
// prediction and taken back when they predict it within the family-wise bound given their own
// uncertainty (edge_prediction.h); what was taken back so is data-snooped at every later
// optimum and dropped when its standardised error exceeds the family-wise bound. Kept loop
// closures that stand out from the data's spread are left out one at a time and dropped when
// the rise in chi2 says so. When a round changes nothing, every rejected loop closure gets one
// second chance on prediction at that optimum. The cases behind each step: docs/tuning.md,
// "Solver: why each robust step is there".
void SettleOutliers(PoseGraph* graph, const OptimizerOptions& options, const FilterVerdict& filter,
                    OptimizeSummary* summary, ceres::Solver::Summary* ceres_summary, int* total_iterations) {
  RoundState state;
  state.outliers.insert(summary->rejected_edge_ids.begin(), summary->rejected_edge_ids.end());
  OptimizerOptions plain = options;
  plain.robust = RobustMode::kNone;
  plain.initialization = Initialization::kChordal;
  const auto rounds_start = std::chrono::steady_clock::now();
  for (int round = 0; round < 16; ++round) {
    ++summary->rounds;
    PoseGraph inliers = *graph;
    inliers.edges.erase(std::remove_if(inliers.edges.begin(), inliers.edges.end(),
                                       [&](const Edge& e) { return state.outliers.count(e.id) > 0; }),
                        inliers.edges.end());
    auto final_solve = Optimize(&inliers, plain);
    if (!final_solve.ok()) break;
    for (size_t i = 0; i < graph->nodes.size(); ++i) graph->nodes[i].T_map_node = inliers.nodes[i].T_map_node;
    *total_iterations += final_solve->iterations;
    summary->init_seconds += final_solve->init_seconds;
    ceres_summary->termination_type = final_solve->converged ? ceres::CONVERGENCE : ceres::NO_CONVERGENCE;
    plain.initialization = Initialization::kNone;  // later rounds start from this optimum
    const RoundJudgement verdict = JudgeAtOptimum(graph, inliers, options, plain, filter, &state);
    const size_t changed = UpdateOutliers(graph, options, filter, verdict, &state);
    if (changed == 0 && state.final_check) break;
    state.final_check = changed == 0;
    // A round at the same optimum with nothing to give a second chance to repeats this one.
    if (state.final_check && std::none_of(graph->edges.begin(), graph->edges.end(), [&](const Edge& e) {
          return state.outliers.count(e.id) && IsTestableLoop(e) && !state.readmitted.count(e.id);
        })) {
      break;
    }
  }
  summary->rejected_edge_ids.assign(state.outliers.begin(), state.outliers.end());
  summary->rounds_seconds = Seconds(rounds_start);
}

}  // namespace

// The stages: the pairwise filter (pcm+gnc), the initial guess, one solve or GNC, and after GNC
// the rounds that settle which loop closures are outliers (the merge gate runs first when two
// robots must agree before their maps are joined: OptimizeThroughMergeGate).
absl::StatusOr<OptimizeSummary> Optimize(PoseGraph* graph, const OptimizerOptions& options) {
  if (graph->nodes.empty()) return absl::FailedPreconditionError("the graph has no nodes");
  if (auto s = ValidateForSolve(*graph); !s.ok()) return s;
  if (options.merge_gate.min_links > 1) {
    bool handled = false;
    auto merged = OptimizeThroughMergeGate(graph, options, &handled);
    if (handled) return merged;
  }
  OptimizeSummary summary;
  summary.nodes = graph->nodes.size();
  summary.edges = graph->edges.size();
  const FilterVerdict filter = FilterLoopClosures(graph, options, &summary);
  const bool gnc = options.robust == RobustMode::kGnc || options.robust == RobustMode::kPcmGnc;

  const auto init_start = std::chrono::steady_clock::now();
  if (auto s = InitializePoses(graph, options); !s.ok()) return s;
  summary.init_seconds = Seconds(init_start);
  summary.initial_chi2 = Chi2(*graph);

  const auto solve_start = std::chrono::steady_clock::now();
  const Gauge gauge = ChooseGauge(*graph, options.fixed_ids);
  summary.components = gauge.components.count;
  const std::unique_ptr<Relaxation> relaxation = BuildRelaxation(*graph, options, filter, gauge);
  ceres::Solver::Summary ceres_summary;
  int total_iterations = 0;
  if (gnc && !relaxation->robust_losses.empty()) {
    RelaxWithGnc(graph, relaxation.get(), options, filter.filter_scale, &summary, &ceres_summary, &total_iterations);
    SettleOutliers(graph, options, filter, &summary, &ceres_summary, &total_iterations);
  } else {
    RelaxOnce(graph, relaxation.get(), options, &summary, &ceres_summary, &total_iterations);
  }
  summary.solve_seconds = Seconds(solve_start);
  summary.iterations = total_iterations;
  summary.final_chi2 = Chi2(*graph);
  const std::unordered_set<uint64_t> rejected(summary.rejected_edge_ids.begin(),
                                               summary.rejected_edge_ids.end());
  summary.inlier_chi2 = 0.0;
  for (const Edge& e : graph->edges)
    if (!rejected.count(e.id)) summary.inlier_chi2 += EdgeChi2(*graph, e);
  std::sort(summary.rejected_edge_ids.begin(), summary.rejected_edge_ids.end());
  summary.converged = ceres_summary.termination_type == ceres::CONVERGENCE;
  summary.termination = TerminationName(ceres_summary);
  if (options.keep_solver_report) summary.solver_report = ceres_summary.FullReport();
  return summary;
}

}  // namespace tether::solver
