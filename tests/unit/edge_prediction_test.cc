#include "server/solver/edge_prediction.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <numeric>
#include <set>

#include <ceres/covariance.h>

#include "common/graph/synthetic_graph.h"
#include "server/solver/gauge.h"
#include "server/solver/optimizer.h"
#include "server/solver/problem_blocks.h"

namespace tether::solver {
namespace {

using graph::Edge;
using graph::EdgeKind;
using graph::Node;
using graph::PoseGraph;

// A planar square run of 4 x 10 one-metre steps, nodes at their true poses, noise-free
// odometry with information diag(100, 100, 1000) (10 cm, 1.8 deg per step).
PoseGraph SquareRun() {
  PoseGraph g;
  std::vector<Pose3> truth;
  Pose3 T = Pose3::Identity();
  for (int side = 0; side < 4; ++side) {
    for (int step = 0; step < 10; ++step) {
      truth.push_back(T);
      T = T * PoseFromPlanar(1.0, 0.0, step == 9 ? M_PI / 2 : 0.0);
    }
  }
  for (size_t i = 0; i < truth.size(); ++i) {
    Node n;
    n.id = i;
    n.planar = true;
    n.T_map_node = truth[i];
    g.AddNode(n);
  }
  for (size_t i = 0; i + 1 < truth.size(); ++i) {
    Edge e;
    e.id = 1000 + i;
    e.from_id = i;
    e.to_id = i + 1;
    e.planar = true;
    e.T_from_to = truth[i].Inverse() * truth[i + 1];
    e.information = Eigen::Vector3d(100, 100, 1000).asDiagonal();
    g.edges.push_back(e);
  }
  return g;
}

Edge Loop(const PoseGraph& g, uint64_t id, uint64_t from, uint64_t to, const Pose3& error) {
  Edge e;
  e.id = id;
  e.kind = EdgeKind::kLoop;
  e.from_id = from;
  e.to_id = to;
  e.planar = true;
  e.T_from_to = g.nodes[from].T_map_node.Inverse() * g.nodes[to].T_map_node * error;
  e.information = Eigen::Vector3d(100, 100, 1000).asDiagonal();
  return e;
}

std::vector<size_t> Odometry(const PoseGraph& g) {
  std::vector<size_t> k;
  for (size_t i = 0; i < g.edges.size(); ++i)
    if (g.edges[i].kind == EdgeKind::kOdometry) k.push_back(i);
  return k;
}

// Closing the square after 39 steps: 0.5 m of disagreement does not fit the loop's own
// 10 cm (chi2 25 > 16.3), but it is what 39 uncertain steps allow; 10 m is not.
TEST(EdgePrediction, TheGraphsUncertaintyDecidesWhetherALoopIsPredicted) {
  PoseGraph g = SquareRun();
  g.edges.push_back(Loop(g, 1, 39, 0, PoseFromPlanar(0.5, 0.0, 0.0)));
  g.edges.push_back(Loop(g, 2, 39, 0, PoseFromPlanar(10.0, 0.0, 0.0)));
  const Gauge gauge = ChooseGauge(g, {});
  auto d2 = PredictedEdgeChi2(g, Odometry(g), gauge.constant_nodes, {g.edges.size() - 2, g.edges.size() - 1}, 2);
  ASSERT_TRUE(d2.ok()) << d2.status();
  EXPECT_LT((*d2)[0], 16.27);
  EXPECT_GT((*d2)[1], 4 * 16.27);
  // Without the poses' uncertainty the test would be the edge's own chi2.
  EXPECT_LT((*d2)[0], 25.0 / 4);
}

// The square pinned down by short loop closures every other node (i -> i + 3, each
// jitter_m * (i % 4 - 1) off along x), with one false loop closure 1 m off from 11 to 15,
// relaxed; `loops` are the loop closures' positions (the false one last), `w` their
// standardised errors.
struct BentSquare {
  PoseGraph graph;
  std::vector<size_t> loops;
  std::vector<double> w;
};

void RelaxBentSquare(double jitter_m, BentSquare* out) {
  PoseGraph& g = out->graph;
  g = SquareRun();
  uint64_t id = 1;
  for (uint64_t i = 0; i + 3 < 40; i += 2) {
    g.edges.push_back(Loop(g, id++, i, i + 3, PoseFromPlanar(jitter_m * (static_cast<double>(i % 4) - 1.0), 0.0, 0.0)));
  }
  g.edges.push_back(Loop(g, 99, 11, 15, PoseFromPlanar(1.0, 0.0, 0.0)));
  OptimizerOptions options;
  options.initialization = Initialization::kNone;
  ASSERT_TRUE(Optimize(&g, options).ok());
  std::vector<size_t> all(g.edges.size());
  std::iota(all.begin(), all.end(), 0);
  for (size_t k = 0; k < g.edges.size(); ++k)
    if (g.edges[k].kind == EdgeKind::kLoop) out->loops.push_back(k);
  const Gauge gauge = ChooseGauge(g, {});
  auto w = StandardisedEdgeChi2(g, all, gauge.constant_nodes, out->loops, 2);
  ASSERT_TRUE(w.ok()) << w.status();
  out->w = *w;
  ASSERT_EQ(g.edges[out->loops.back()].id, 99u);
}

// A loop closure 1 m off among the short ones bends the graph (part of its error moves into
// its neighbours) but its standardised error is far beyond every true one's.
TEST(EdgePrediction, DataSnoopingSinglesOutTheLoopTheGraphBentFor) {
  BentSquare s;
  ASSERT_NO_FATAL_FAILURE(RelaxBentSquare(0.0, &s));
  // The false loop's error spills into its neighbours' (which is why snooping drops only the
  // largest per round), but it stays the largest and beyond the bound.
  for (size_t t = 0; t + 1 < s.loops.size(); ++t) EXPECT_LT(s.w[t], 0.5 * s.w.back()) << t;
  EXPECT_GT(s.w.back(), 16.27);
}

// Left out, each loop closure's rise in the optimal chi2 is its standardised error (the
// problem is nearly linear here), and the rise is never below the edge's own chi2: the others
// relax once it is gone. The false loop's rise is beyond the bound and more than twice any
// true one's (its neighbours share some of its error, as above).
TEST(LeaveOneOut, TheChi2RiseMatchesTheStandardisedErrorAndExposesTheFalseLoop) {
  BentSquare s;
  ASSERT_NO_FATAL_FAILURE(RelaxBentSquare(0.02, &s));
  OptimizerOptions options;
  std::vector<double> rises;
  for (size_t t = 0; t < s.loops.size(); ++t) {
    const Edge& e = s.graph.edges[s.loops[t]];
    auto rise = LeaveOneOutChi2Rise(s.graph, e.id, options);
    ASSERT_TRUE(rise.ok()) << rise.status();
    PoseGraph own = s.graph;
    own.edges = {e};
    EXPECT_GE(*rise, Chi2(own) - 1e-9) << "edge " << e.id;
    EXPECT_NEAR(*rise, s.w[t], 0.05 * s.w[t] + 1e-6) << "edge " << e.id;
    rises.push_back(*rise);
  }
  EXPECT_GT(rises.back(), 16.27);
  for (size_t t = 0; t + 1 < rises.size(); ++t) EXPECT_LT(rises[t], 0.5 * rises.back()) << t;
  EXPECT_FALSE(LeaveOneOutChi2Rise(s.graph, 12345, options).ok()) << "no such edge";
}

// The standardised errors come from the poses' covariance by selected inversion of the
// information matrix's factor, the predicted ones from sparse forward solves with it; each
// equals the same statistic from Ceres' covariance (one sparse solve per tangent column), on a
// 3D graph held by a prior and a planar one held by its gauge node. sign -1: standardised
// (S = I - J P J^T, the tested edges in the problem), +1: predicted (S = I + J P J^T).
std::vector<double> CeresEdgeChi2(const PoseGraph& g, const std::vector<size_t>& in_problem,
                                  const std::vector<size_t>& constant_nodes, const std::vector<size_t>& tested,
                                  double sign) {
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  std::vector<ParameterBlock> blocks = AddNodeBlocks(g, &problem);
  for (size_t k : in_problem) AddEdgeResidual(g, g.edges[k], nullptr, &blocks, &problem);
  for (size_t i : constant_nodes) problem.SetParameterBlockConstant(blocks[i].data());
  const auto ends = [&](const Edge& e) {
    double* b = blocks[g.node_index.at(e.to_id)].data();
    return std::make_pair(e.kind == EdgeKind::kPrior ? b : blocks[g.node_index.at(e.from_id)].data(), b);
  };
  std::set<std::pair<const double*, const double*>> wanted;
  for (size_t k : tested) {
    const auto [a, b] = ends(g.edges[k]);
    wanted.insert({{a, a}, {b, b}, {std::min(a, b), std::max(a, b)}});
  }
  ceres::Covariance covariance(ceres::Covariance::Options{});
  EXPECT_TRUE(covariance.Compute(std::vector<std::pair<const double*, const double*>>(wanted.begin(), wanted.end()), &problem));
  std::vector<double> w;
  for (size_t k : tested) {
    const Edge& e = g.edges[k];
    const int dims = e.planar ? 3 : 6, ambient = e.planar ? kSe2BlockSize : kSe3BlockSize;
    const bool prior = e.kind == EdgeKind::kPrior;
    const auto [a, b] = ends(e);
    std::unique_ptr<ceres::CostFunction> cost(NewEdgeCost(e));
    Eigen::VectorXd r(dims);
    std::vector<double> ja(dims * ambient), jb(dims * ambient);
    const double* parameters[2] = {a, b};
    double* jacobians[2] = {ja.data(), jb.data()};
    EXPECT_TRUE(cost->Evaluate(parameters, r.data(), jacobians));
    const int columns = prior ? dims : 2 * dims;
    Eigen::MatrixXd J(dims, columns), P(columns, columns);
    for (int row = 0; row < dims; ++row)
      for (int col = 0; col < dims; ++col) {
        J(row, col) = ja[row * ambient + col];
        if (!prior) J(row, dims + col) = jb[row * ambient + col];
      }
    std::vector<double> block(dims * dims);
    const auto fetch = [&](const double* x, const double* y, int row0, int col0) {
      covariance.GetCovarianceBlockInTangentSpace(x, y, block.data());
      for (int i = 0; i < dims; ++i)
        for (int j = 0; j < dims; ++j) P(row0 + i, col0 + j) = block[i * dims + j];
    };
    fetch(a, a, 0, 0);
    if (!prior) {
      fetch(b, b, dims, dims);
      fetch(a, b, 0, dims);
      P.bottomLeftCorner(dims, dims) = P.topRightCorner(dims, dims).transpose();
    }
    const Eigen::MatrixXd S = Eigen::MatrixXd::Identity(dims, dims) + sign * J * P * J.transpose();
    if (sign > 0) {
      w.push_back(r.dot(S.ldlt().solve(r)));
      continue;
    }
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(S);
    const Eigen::VectorXd along = eig.eigenvectors().transpose() * r;
    w.push_back((along.array().square() / eig.eigenvalues().array().max(1e-3)).sum());
  }
  return w;
}

TEST(EdgePrediction, StandardisedAndPredictedErrorsMatchCeresCovariance) {
  for (const auto shape : {graph::SyntheticGraphOptions::Shape::kSphere, graph::SyntheticGraphOptions::Shape::kManhattan}) {
    graph::SyntheticGraphOptions options;
    options.shape = shape;
    options.nodes = 300;
    PoseGraph g = graph::MakeSyntheticGraph(options).graph;
    const bool planar = g.nodes.front().planar;
    if (!planar) {  // a prior holds the 3D graph: no gauge node
      Edge prior;
      prior.id = 999999;
      prior.kind = EdgeKind::kPrior;
      prior.from_id = prior.to_id = g.nodes[7].id;
      prior.T_from_to = g.nodes[7].T_map_node;
      prior.information = 1e4 * Eigen::MatrixXd::Identity(6, 6);
      g.edges.push_back(prior);
    }
    OptimizerOptions solve;
    solve.initialization = Initialization::kChordal;
    ASSERT_TRUE(Optimize(&g, solve).ok());
    const Gauge gauge = ChooseGauge(g, {});
    EXPECT_EQ(gauge.constant_nodes.empty(), !planar);
    std::vector<size_t> all(g.edges.size());
    std::iota(all.begin(), all.end(), 0);
    auto w = StandardisedEdgeChi2(g, all, gauge.constant_nodes, all, 2);
    ASSERT_TRUE(w.ok()) << w.status();
    const std::vector<double> reference = CeresEdgeChi2(g, all, gauge.constant_nodes, all, -1.0);
    size_t loops = 0;
    for (size_t k = 0; k < g.edges.size(); ++k) {
      loops += g.edges[k].kind == EdgeKind::kLoop;
      EXPECT_NEAR((*w)[k], reference[k], 1e-6 * (1.0 + reference[k])) << "edge " << k << (planar ? " planar" : " 3D");
    }
    EXPECT_GT(loops, 20u);
    // An edge outside the problem has no standardised error (it is predicted instead).
    std::vector<size_t> without_last(all.begin(), all.end() - 1);
    EXPECT_FALSE(StandardisedEdgeChi2(g, without_last, gauge.constant_nodes, {all.back()}, 2).ok());
    // Every third loop closure left out and predicted from the rest: pairs the rest's factor
    // need not join.
    std::vector<size_t> rest, left_out;
    for (size_t k = 0; k < g.edges.size(); ++k) {
      (g.edges[k].kind == EdgeKind::kLoop && k % 3 == 0 ? left_out : rest).push_back(k);
    }
    ASSERT_GT(left_out.size(), 10u);
    auto d2 = PredictedEdgeChi2(g, rest, gauge.constant_nodes, left_out, 2);
    ASSERT_TRUE(d2.ok()) << d2.status();
    const std::vector<double> predicted = CeresEdgeChi2(g, rest, gauge.constant_nodes, left_out, +1.0);
    for (size_t t = 0; t < left_out.size(); ++t) {
      EXPECT_NEAR((*d2)[t], predicted[t], 1e-6 * (1.0 + predicted[t])) << "edge " << left_out[t] << (planar ? " planar" : " 3D");
    }
  }
}

}  // namespace
}  // namespace tether::solver
