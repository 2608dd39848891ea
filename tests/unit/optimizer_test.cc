#include "server/solver/optimizer.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <random>

#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "common/graph/g2o_io.h"
#include "common/graph/information.h"
#include "common/graph/synthetic_graph.h"
#include "server/solver/pairwise_consistency.h"
#include "tests/test_util.h"

namespace tether::solver {
namespace {

using graph::SyntheticGraphOptions;

double MaxTranslationError(const graph::PoseGraph& estimate, const graph::PoseGraph& truth) {
  double worst = 0.0;
  for (size_t i = 0; i < estimate.nodes.size(); ++i) {
    worst = std::max(worst, (estimate.nodes[i].T_map_node.translation -
                             truth.nodes[i].T_map_node.translation)
                                .norm());
  }
  return worst;
}

struct ShapeCase {
  SyntheticGraphOptions::Shape shape;
  Initialization init;
  int dof_per_edge;
  int dof_per_node;
};

class OptimizeSynthetic : public ::testing::TestWithParam<ShapeCase> {};

TEST_P(OptimizeSynthetic, ReachesTheNoiseFloorAndBeatsOdometry) {
  SyntheticGraphOptions o;
  o.shape = GetParam().shape;
  o.nodes = 800;
  o.seed = 42;
  graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
  const double odometry_error = MaxTranslationError(s.graph, s.truth);
  const Pose3 gauge_before = s.graph.nodes[0].T_map_node;
  OptimizerOptions options;
  options.initialization = GetParam().init;
  auto summary = Optimize(&s.graph, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_TRUE(summary->converged) << summary->termination;
  EXPECT_EQ(summary->components, 1);
  EXPECT_LE(summary->final_chi2, summary->initial_chi2);
  EXPECT_NEAR(summary->final_chi2, Chi2(s.graph), 1e-9 * summary->final_chi2);
  // At the minimum, chi2 follows a chi-squared law with (residuals - free parameters) degrees
  // of freedom: mean k, standard deviation sqrt(2k). Allow 5 sigma.
  const double k = GetParam().dof_per_edge * static_cast<double>(s.graph.edges.size()) -
                   GetParam().dof_per_node * static_cast<double>(s.graph.nodes.size() - 1);
  EXPECT_NEAR(summary->final_chi2, k, 5.0 * std::sqrt(2.0 * k));
  EXPECT_LT(MaxTranslationError(s.graph, s.truth), odometry_error / 2);
  EXPECT_POSE_NEAR(s.graph.nodes[0].T_map_node, gauge_before, 0.0, 0.0);
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, OptimizeSynthetic,
    ::testing::Values(ShapeCase{SyntheticGraphOptions::Shape::kSphere, Initialization::kChordal, 6, 6},
                      ShapeCase{SyntheticGraphOptions::Shape::kSphere, Initialization::kOdometry, 6, 6},
                      ShapeCase{SyntheticGraphOptions::Shape::kManhattan, Initialization::kChordal, 3, 3},
                      ShapeCase{SyntheticGraphOptions::Shape::kManhattan, Initialization::kNone, 3, 3}));

// A graph whose measurements agree exactly (noise-free, as a simulator or a very precise
// sensor gives): the robust modes keep every loop closure, and reject the one false one added.
TEST(Optimize, RobustModesKeepEveryLoopClosureOfANoiseFreeGraph) {
  std::string text;
  const int side = 4, laps = 3, n = 4 * side * laps + 1;
  double x = 0, y = 0, th = 0;
  for (int k = 0; k < n; ++k) {
    text += absl::StrCat("VERTEX_SE2 ", k, " ", x * 1.02, " ", y * 1.02, " ", th + 0.002 * k, "\n");
    const double turn = (k + 1) % side == 0 ? M_PI / 2 : 0.0;
    x += std::cos(th);
    y += std::sin(th);
    th += turn;
  }
  const std::string info = " 500 0 0 500 0 2000\n";
  for (int k = 0; k + 1 < n; ++k) {
    text += absl::StrCat("EDGE_SE2 ", k, " ", k + 1, " 1 0 ", (k + 1) % side == 0 ? M_PI / 2 : 0.0, info);
  }
  for (int k = 4 * side; k < n; ++k) text += absl::StrCat("EDGE_SE2 ", k - 4 * side, " ", k, " 0 0 0", info);
  for (const bool with_false_one : {false, true}) {
    const std::string file = with_false_one ? text + absl::StrCat("EDGE_SE2 0 ", 2 * side, " 5 0 0", info) : text;
    for (const RobustMode robust : {RobustMode::kGnc, RobustMode::kPcmGnc}) {
      auto g2o = graph::ReadG2o(file, "square");
      ASSERT_TRUE(g2o.ok()) << g2o.status();
      OptimizerOptions options;
      options.robust = robust;
      options.initialization = Initialization::kChordal;
      auto summary = Optimize(&g2o->graph, options);
      ASSERT_TRUE(summary.ok()) << summary.status();
      EXPECT_EQ(summary->rejected_edge_ids.size(), with_false_one ? 1u : 0u)
          << "robust mode " << static_cast<int>(robust) << (with_false_one ? ", one false loop closure" : "");
      EXPECT_LT(summary->inlier_chi2, 1e-6);
    }
  }
}

TEST(Optimize, DisconnectedTrajectoriesEachKeepTheirGauge) {
  SyntheticGraphOptions o;
  o.shape = SyntheticGraphOptions::Shape::kManhattan;
  o.nodes = 200;
  graph::SyntheticGraph a = graph::MakeSyntheticGraph(o);
  o.seed = 2;
  graph::SyntheticGraph b = graph::MakeSyntheticGraph(o);
  graph::PoseGraph g = a.graph;
  for (graph::Node n : b.graph.nodes) {
    n.id += 10000;
    n.trajectory = "second";
    n.T_map_node = PoseFromPlanar(50, 0, 0) * n.T_map_node;
    g.AddNode(n);
  }
  for (graph::Edge e : b.graph.edges) {
    e.id += 10000;
    e.from_id += 10000;
    e.to_id += 10000;
    g.edges.push_back(e);
  }
  const Pose3 second_gauge = g.FindNode(10000)->T_map_node;
  OptimizerOptions options;
  options.initialization = Initialization::kChordal;
  auto summary = Optimize(&g, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_EQ(summary->components, 2);
  EXPECT_TRUE(summary->converged);
  EXPECT_POSE_NEAR(g.FindNode(10000)->T_map_node, second_gauge, 0.0, 0.0);
}

TEST(Optimize, RefusesEmptyGraphsAndDanglingEdges) {
  graph::PoseGraph empty;
  EXPECT_EQ(Optimize(&empty, {}).status().code(), absl::StatusCode::kFailedPrecondition);

  graph::PoseGraph g;
  graph::Node n;
  n.id = 1;
  g.AddNode(n);
  graph::Edge e;
  e.id = 1;
  e.from_id = 1;
  e.to_id = 2;
  e.information = Eigen::MatrixXd::Identity(6, 6);
  g.edges.push_back(e);
  auto result = Optimize(&g, {});
  EXPECT_EQ(result.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(std::string(result.status().message()).find("node 2"), std::string::npos);
}

// The synthetic Manhattan world the robust tests corrupt, with its clean optimum from a
// chordal start (nullopt when that solve fails).
struct ManhattanWorld {
  graph::SyntheticGraph synthetic;
  graph::PoseGraph clean;
};
std::optional<ManhattanWorld> SolvedManhattanWorld() {
  SyntheticGraphOptions o;
  o.shape = SyntheticGraphOptions::Shape::kManhattan;
  o.nodes = 1000;
  o.seed = 7;
  ManhattanWorld world{graph::MakeSyntheticGraph(o), {}};
  world.clean = world.synthetic.graph;
  OptimizerOptions options;
  options.initialization = Initialization::kChordal;
  auto solved = Optimize(&world.clean, options);
  EXPECT_TRUE(solved.ok()) << solved.status();
  if (!solved.ok()) return std::nullopt;
  return world;
}

TEST(RobustOptimize, GncRejectsThirtyPercentFalseLoopsAndMatchesTheCleanSolution) {
  const std::optional<ManhattanWorld> world = SolvedManhattanWorld();
  ASSERT_TRUE(world.has_value());
  const graph::SyntheticGraph& s = world->synthetic;
  const graph::PoseGraph& clean = world->clean;
  OptimizerOptions options;
  options.initialization = Initialization::kChordal;

  graph::PoseGraph corrupted = s.graph;
  const size_t false_loops = corrupted.edges.size() * 3 / 10;
  graph::AddFalseLoopClosures(&corrupted, false_loops, 11, 1'000'000);
  graph::PoseGraph plain = corrupted;
  ASSERT_TRUE(Optimize(&plain, options).ok());

  options.robust = RobustMode::kGnc;
  auto summary = Optimize(&corrupted, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  size_t false_rejected = 0;
  for (uint64_t id : summary->rejected_edge_ids) false_rejected += id >= 1'000'000 ? 1 : 0;
  EXPECT_EQ(false_rejected, false_loops) << "every false loop closure is rejected";
  EXPECT_LT(summary->rejected_edge_ids.size() - false_rejected, false_loops / 10)
      << "few true loop closures are lost";
  const double clean_error = MaxTranslationError(clean, s.truth);
  EXPECT_LT(MaxTranslationError(corrupted, s.truth), clean_error + 0.1);
  EXPECT_GT(MaxTranslationError(plain, s.truth), 5.0 * clean_error) << "without GNC the map breaks";
}

// The certified-optimum check on real benchmarks (bench/posegraph runs all of them).
class CertifiedOptimum : public ::testing::TestWithParam<std::pair<const char*, double>> {};

TEST_P(CertifiedOptimum, ChordalStartReachesSeSyncOptimum) {
  REQUIRE_SHARED_DATA(data);
  graph::G2oReadOptions read;
  read.information_policy = graph::InformationPolicy::kKeep;
  auto g2o = graph::ReadG2oFile(data + "/posegraph/" + GetParam().first + ".g2o", read);
  ASSERT_TRUE(g2o.ok()) << g2o.status();
  graph::SubstituteIsotropicInformation(&g2o->graph);
  OptimizerOptions options;
  options.initialization = Initialization::kChordal;
  auto summary = Optimize(&g2o->graph, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  const double reference = GetParam().second;  // F* from posegraph/REFERENCE.md
  // 3D: chi2 equals F exactly. 2D: to first order; both reach F* within the stated tolerance.
  const double tolerance = g2o->graph.planar() ? 1e-4 : 1e-5;
  EXPECT_LT(std::abs(summary->final_chi2 - reference) / reference, tolerance)
      << "final chi2 " << summary->final_chi2;
}

INSTANTIATE_TEST_SUITE_P(Benchmarks, CertifiedOptimum,
                         ::testing::Values(std::make_pair("intel", 52.3482),
                                           std::make_pair("CSAIL", 31.7037),
                                           std::make_pair("kitti_00", 125.694),
                                           std::make_pair("parking-garage", 1.26252),
                                           std::make_pair("sphere2500", 1687.006)));

}  // namespace
}  // namespace tether::solver

namespace tether::solver {
namespace {

// A shared benchmark by name, its information matrices repaired where not positive definite
// (as bench/loops reads them).
absl::StatusOr<graph::G2oGraph> ReadPoseGraphBenchmark(const std::string& data, const std::string& name) {
  graph::G2oReadOptions read;
  read.information_policy = graph::InformationPolicy::kRepair;
  return graph::ReadG2oFile(data + "/posegraph/" + name + ".g2o", read);
}

size_t LoopClosureCount(const graph::PoseGraph& graph) {
  return static_cast<size_t>(std::count_if(graph.edges.begin(), graph.edges.end(),
                                           [](const graph::Edge& e) { return e.kind == graph::EdgeKind::kLoop; }));
}

TEST(RobustOptimize, PairwiseConsistencyFilterOnIntelWithHalfTheLoopClosuresFalse) {
  REQUIRE_SHARED_DATA(data);
  auto g2o = ReadPoseGraphBenchmark(data, "intel");
  ASSERT_TRUE(g2o.ok()) << g2o.status();
  const size_t true_loops = LoopClosureCount(g2o->graph);
  graph::PoseGraph corrupted = g2o->graph;
  const uint64_t first_false = corrupted.edges.size();
  const auto false_ids =
      graph::AddFalseLoopClosures(&corrupted, corrupted.edges.size() / 2, 1, first_false);
  // The filter alone: it must remove nearly every false loop closure and keep nearly every
  // true one (measured: 1225 of 1256 and 774 of 785).
  const PairwiseConsistencyResult pcm = CheckPairwiseConsistency(corrupted, {});
  size_t false_removed = 0;
  for (uint64_t id : pcm.rejected_edge_ids) false_removed += id >= first_false ? 1 : 0;
  EXPECT_GT(false_removed, false_ids.size() * 95 / 100);
  EXPECT_LT(pcm.rejected_edge_ids.size() - false_removed, true_loops * 3 / 100);
}

// A Manhattan walk (2000 poses, a loop closure at half the revisits by default) whose
// measurements carry 2 mm and 0.5 mrad of noise but whose information states 1 m and 0.2 rad,
// 500 and 400 times more. With `loop_log_sigma` > 0 each loop closure's error is that noise
// times a log-normal factor exp(loop_log_sigma z), z ~ N(0, 1): heavy-tailed true loop closures.
graph::PoseGraph ManhattanWithFarTooWeakInformation(int nodes = 2000, double loop_probability = 0.5,
                                                    double loop_log_sigma = 0.0) {
  SyntheticGraphOptions o;
  o.shape = SyntheticGraphOptions::Shape::kManhattan;
  o.nodes = nodes;
  o.seed = 5;
  o.loop_probability = loop_probability;
  o.translation_sigma_m = 0.002;
  o.rotation_sigma_rad = 0.0005;
  graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
  if (loop_log_sigma > 0.0) {
    std::mt19937_64 rng(7);
    std::normal_distribution<double> normal(0.0, 1.0);
    for (size_t k = 0; k < s.graph.edges.size(); ++k) {
      graph::Edge& e = s.graph.edges[k];
      if (e.kind != graph::EdgeKind::kLoop) continue;
      const Eigen::Vector3d exact = PlanarFromPose(s.truth.edges[k].T_from_to);
      Eigen::Vector3d error = PlanarFromPose(e.T_from_to) - exact;
      error[2] = std::remainder(error[2], 2.0 * M_PI);
      const Eigen::Vector3d measured = exact + std::exp(loop_log_sigma * normal(rng)) * error;
      e.T_from_to = PoseFromPlanar(measured[0], measured[1], measured[2]);
    }
  }
  Eigen::MatrixXd stated = Eigen::MatrixXd::Zero(3, 3);
  stated.diagonal() << 1.0, 1.0, 1.0 / (0.2 * 0.2);
  for (graph::Edge& e : s.graph.edges) e.information = stated;
  return s.graph;
}

// Information that understates the loop closures' precision a thousandfold (parking-garage's
// ~20000-fold) lets a false loop closure pass any bound drawn from it: the filter narrows its
// bound to the pairs' own spread.
TEST(RobustOptimize, PairwiseConsistencyJudgesOnTheLoopClosuresOwnSpreadWhereTheInformationIsFarTooWeak) {
  graph::PoseGraph graph = ManhattanWithFarTooWeakInformation();
  const size_t true_loops = LoopClosureCount(graph);
  const uint64_t first_false = graph.edges.size();
  const auto false_ids = graph::AddFalseLoopClosures(&graph, true_loops, 3, first_false);
  const auto removed = [&](const PairwiseConsistencyResult& r, bool false_ones) {
    return static_cast<size_t>(std::count_if(r.rejected_edge_ids.begin(), r.rejected_edge_ids.end(),
                                             [&](uint64_t id) { return (id >= first_false) == false_ones; }));
  };
  PairwiseConsistencyOptions stated_bound;
  stated_bound.spread_multiple = 0.0;
  const PairwiseConsistencyResult on_stated = CheckPairwiseConsistency(graph, stated_bound);
  const PairwiseConsistencyResult on_spread = CheckPairwiseConsistency(graph, {});
  EXPECT_FALSE(on_stated.bound_from_data);
  EXPECT_TRUE(on_spread.bound_from_data) << "median ratio " << on_spread.median_ratio;
  // Measured: the stated bound removes 139 of the 386 false ones, the data's 352 (and 9 of 387
  // true ones, whose neighbours are mostly false: the final rounds take such ones back).
  EXPECT_LT(removed(on_stated, true), false_ids.size() / 2) << "the stated bounds let most false ones pass";
  EXPECT_GT(removed(on_spread, true), false_ids.size() * 9 / 10);
  EXPECT_LT(removed(on_spread, false), true_loops / 20);
}

// A live map's solve starts from the poses it has (here the drifting odometry chain), not a
// chordal initialisation. GNC's own verdict, the 95 % bound at its weighted solution, drops
// about one true loop closure in twenty whose noise is as stated; the final rounds judge at the
// inliers' optimum on the 99.9 % bound and take them back.
TEST(RobustOptimize, AWarmStartedSolveKeepsTheTrueLoopClosuresAndRejectsTheFalse) {
  const std::optional<ManhattanWorld> world = SolvedManhattanWorld();
  ASSERT_TRUE(world.has_value());
  const graph::SyntheticGraph& s = world->synthetic;
  const graph::PoseGraph& clean = world->clean;
  const size_t true_loops = LoopClosureCount(s.graph);

  graph::PoseGraph corrupted = s.graph;
  const size_t false_loops = true_loops / 10;
  graph::AddFalseLoopClosures(&corrupted, false_loops, 11, 1'000'000);
  OptimizerOptions options;
  options.initialization = Initialization::kNone;
  options.robust = RobustMode::kPcmGnc;
  auto summary = Optimize(&corrupted, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  size_t false_rejected = 0;
  for (uint64_t id : summary->rejected_edge_ids) false_rejected += id >= 1'000'000 ? 1 : 0;
  EXPECT_EQ(false_rejected, false_loops);
  // Chi-squared's 99.9 % tail: one in a thousand; allow one in a hundred.
  EXPECT_LE(summary->rejected_edge_ids.size() - false_rejected, true_loops / 100);
  EXPECT_LT(MaxTranslationError(corrupted, s.truth), MaxTranslationError(clean, s.truth) + 0.01);
}

// `graph` relaxed clean and with `false_count` seeded false loop closures added (pcm+gnc, both
// from a chordal start): what the robust solve rejected, and the relative gap between the chi2
// of the graph's own edges at its solution and the clean optimum.
struct FalseLoopOutcome {
  size_t false_added = 0;
  size_t false_rejected = 0;
  size_t true_rejected = 0;
  double gap = 0.0;
};
FalseLoopOutcome RelaxWithFalseLoops(const graph::PoseGraph& graph, size_t false_count) {
  FalseLoopOutcome out;
  OptimizerOptions options;
  options.initialization = Initialization::kChordal;
  graph::PoseGraph clean = graph;
  auto clean_summary = Optimize(&clean, options);
  EXPECT_TRUE(clean_summary.ok()) << clean_summary.status();
  if (!clean_summary.ok()) return out;
  graph::PoseGraph corrupted = graph;
  const uint64_t first_false = corrupted.edges.size();
  out.false_added = graph::AddFalseLoopClosures(&corrupted, false_count, 1, first_false).size();
  options.robust = RobustMode::kPcmGnc;
  auto summary = Optimize(&corrupted, options);
  EXPECT_TRUE(summary.ok()) << summary.status();
  if (!summary.ok()) return out;
  for (uint64_t id : summary->rejected_edge_ids) (id >= first_false ? out.false_rejected : out.true_rejected) += 1;
  graph::PoseGraph own = corrupted;
  own.edges.resize(first_false);
  out.gap = (Chi2(own) - clean_summary->final_chi2) / clean_summary->final_chi2;
  return out;
}

// Such a graph relaxed with pcm+gnc, 30 % of its loop closures false: GNC's bound on the stated
// information let the map bend to the false ones the filter let through (29 of 165 kept, the
// chi2 gap 9e4); on the filter's scale every one is rejected and the graph ends at the clean
// optimum.
TEST(RobustOptimize, FarTooWeakInformationStillRejectsEveryFalseLoopClosure) {
  const graph::PoseGraph graph = ManhattanWithFarTooWeakInformation();
  const size_t true_loops = LoopClosureCount(graph);
  const FalseLoopOutcome outcome = RelaxWithFalseLoops(graph, true_loops * 3 / 7);
  EXPECT_EQ(outcome.false_rejected, outcome.false_added);
  EXPECT_LE(outcome.true_rejected, true_loops / 100);
  EXPECT_LT(outcome.gap, 1e-3);
}

// Such a walk with a loop closure at every revisit (1056) whose loop closures' errors are
// heavy-tailed (a log-normal factor, sigma 1: at the clean optimum the largest chi2 is 263 times
// the median, parking-garage's 213; 10 without the factor), 30 % false ones added. Judged on
// factors read at the kept loop closures' percentiles, three true ones in the tail were
// rejected (chi2 gap 0.27); with the fit and the tests of w allowing the kept ones' own
// power-law tail, all are kept.
TEST(RobustOptimize, HeavyTailedTrueLoopClosuresAreKeptWhereTheInformationIsFarTooWeak) {
  const graph::PoseGraph graph = ManhattanWithFarTooWeakInformation(2500, 1.0, 1.0);
  const size_t true_loops = LoopClosureCount(graph);
  ASSERT_GE(true_loops, 1000u);  // the tail is read from 1000 kept loop closures
  const FalseLoopOutcome outcome = RelaxWithFalseLoops(graph, true_loops * 3 / 7);
  EXPECT_EQ(outcome.false_rejected, outcome.false_added);
  EXPECT_EQ(outcome.true_rejected, 0u);
  EXPECT_LT(outcome.gap, 1e-3);
}

// Random false loop closures often have no other loop closure near both their ends: the pairwise
// filter has nothing to check them against, and left in they fill the factor GNC relaxes
// (cubicle: 40 GFLOP per iteration at 10 % false, 0.7 clean). The rest of the graph (the
// odometry and the runs of mutually consistent loop closures) predicts each far off its
// measurement, so they stay out of GNC, while the true isolated ones fit that prediction. A
// 2500-pose walk with a loop closure at every revisit (1056) and 452 false ones: 67 false and
// 1 true one isolated, enough fill for the prediction to run (it does where the isolated ones
// at least double the work of GNC's factorisations).
TEST(RobustOptimize, IsolatedFalseLoopClosuresArePredictedOffBeforeGnc) {
  SyntheticGraphOptions o;
  o.shape = SyntheticGraphOptions::Shape::kManhattan;
  o.nodes = 2500;
  o.seed = 5;
  o.loop_probability = 1.0;
  graph::PoseGraph graph = graph::MakeSyntheticGraph(o).graph;
  const size_t true_loops = LoopClosureCount(graph);
  const uint64_t first_false = graph.edges.size();
  graph::AddFalseLoopClosures(&graph, true_loops * 3 / 7, 1, first_false);
  const PairwiseConsistencyResult pcm = CheckPairwiseConsistency(graph, {});
  const auto isolated_false = static_cast<size_t>(std::count_if(
      pcm.isolated_edge_ids.begin(), pcm.isolated_edge_ids.end(), [&](uint64_t id) { return id >= first_false; }));
  const size_t isolated_true = pcm.isolated_edge_ids.size() - isolated_false;
  ASSERT_GT(isolated_false, 10u) << "too few isolated false loop closures to exercise the prediction";
  OptimizerOptions options;
  options.initialization = Initialization::kChordal;
  options.robust = RobustMode::kPcmGnc;
  auto summary = Optimize(&graph, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_GE(summary->prediction_rejected, isolated_false);
  EXPECT_LE(summary->prediction_rejected, isolated_false + isolated_true / 100);
  size_t false_rejected = 0;
  for (uint64_t id : summary->rejected_edge_ids) false_rejected += id >= first_false;
  EXPECT_EQ(false_rejected, true_loops * 3 / 7);
  EXPECT_EQ(summary->rejected_edge_ids.size(), false_rejected) << "no true loop closure is lost";
}

// intel with a tenth of its edge count in false loop closures (251): one of them fits where it
// is once the weak odometry has bent to it (chi2 1.0, the map metres off). Left out, the optimal
// chi2 falls by 226: the likelihood-ratio test drops it, and the relaxed graph ends at the
// clean optimum.
TEST(RobustOptimize, IntelWithTenPercentFalseLoopsEndsAtTheCleanOptimum) {
  REQUIRE_SHARED_DATA(data);
  auto g2o = ReadPoseGraphBenchmark(data, "intel");
  ASSERT_TRUE(g2o.ok()) << g2o.status();
  const FalseLoopOutcome outcome = RelaxWithFalseLoops(g2o->graph, g2o->graph.edges.size() / 10);
  EXPECT_EQ(outcome.false_rejected, outcome.false_added);
  EXPECT_LT(outcome.gap, 1e-3);
}

// MIT's 20 loop closures for 808 poses, with 9 false ones added (an outlier ratio of 30 % among
// its loop closures): the long odometry chains bend to the false ones at little cost to their
// own chi2, and three true ones are rejected; the optimum fails the global chi-squared test, and
// leaving each kept loop closure out in turn finds the false ones.
TEST(RobustOptimize, MitWithThirtyPercentOfItsLoopClosuresFalseEndsAtTheCleanOptimum) {
  REQUIRE_SHARED_DATA(data);
  auto g2o = graph::ReadG2oFile(data + "/posegraph/MIT.g2o", {});
  ASSERT_TRUE(g2o.ok()) << g2o.status();
  ASSERT_EQ(LoopClosureCount(g2o->graph), 20u);
  const FalseLoopOutcome outcome = RelaxWithFalseLoops(g2o->graph, 9);
  EXPECT_EQ(outcome.false_rejected, outcome.false_added);
  EXPECT_EQ(outcome.true_rejected, 0u);
  EXPECT_LT(outcome.gap, 1e-3);
}

// As many false loop closures as true ones (the outlier ratio of 50 % the robust pose-graph
// literature reports), each file's own loop closures judged as in bench/loops:
//  - intel (785): GNC and the pairwise filter keep one false loop closure that intel's weak
//    odometry bends to fit (own chi2 0.14, the map 2.5 m off). Its standardised error w (14.0,
//    the exact rise 14.0) stands out from the others' spread (the largest true one 1.4) though
//    intel's information understates that spread ~20-fold: the rise is judged on the others'
//    variance factor.
//  - MIT (20): the first rounds keep false ones and drop a cluster of true ones that contend
//    with them; once the false ones are left out, the true ones get their second chance at the
//    settled optimum.
//  - smallGrid3D (173): two false ones survive the first rounds, and the 99th percentile of all
//    kept loop closures' w is the smaller of them; each judged on the others' spread, both go,
//    and the true ones they had pushed out come back.
class HalfTheLoopClosuresFalse : public ::testing::TestWithParam<const char*> {};

TEST_P(HalfTheLoopClosuresFalse, EndsAtTheCleanOptimum) {
  REQUIRE_SHARED_DATA(data);
  auto g2o = ReadPoseGraphBenchmark(data, GetParam());
  ASSERT_TRUE(g2o.ok()) << g2o.status();
  const FalseLoopOutcome outcome = RelaxWithFalseLoops(g2o->graph, LoopClosureCount(g2o->graph));
  EXPECT_EQ(outcome.false_rejected, outcome.false_added);
  EXPECT_EQ(outcome.true_rejected, 0u);
  EXPECT_LT(outcome.gap, 1e-3);
}

INSTANTIATE_TEST_SUITE_P(RobustOptimize, HalfTheLoopClosuresFalse, ::testing::Values("intel", "MIT", "smallGrid3D"));

}  // namespace
}  // namespace tether::solver
