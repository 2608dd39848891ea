#include "server/solver/edge_prediction.h"

#include <algorithm>
#include <array>
#include <memory>
#include <set>
#include <utility>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <ceres/covariance.h>

#include "server/solver/problem_blocks.h"

namespace tether::solver {

using graph::Edge;
using graph::EdgeKind;
using graph::PoseGraph;

namespace {

// sign +1: prediction, S = I + J P J^T; -1: residual covariance, S = I - J P J^T.
absl::StatusOr<std::vector<double>> EdgeMahalanobis(const PoseGraph& graph, const std::vector<size_t>& in_problem,
                                                    const std::vector<size_t>& constant_nodes,
                                                    const std::vector<size_t>& tested, int num_threads, double sign) {
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  std::vector<ParameterBlock> blocks = AddNodeBlocks(graph, &problem);
  for (size_t k : in_problem) AddEdgeResidual(graph, graph.edges[k], nullptr, &blocks, &problem);
  for (size_t i : constant_nodes) problem.SetParameterBlockConstant(blocks[i].data());

  // The covariance blocks the tested edges need: each end's own, and the pair's.
  std::set<std::pair<const double*, const double*>> wanted;
  for (size_t k : tested) {
    const Edge& e = graph.edges[k];
    const double* a = blocks[graph.node_index.at(e.from_id)].data();
    const double* b = blocks[graph.node_index.at(e.to_id)].data();
    wanted.emplace(a, a);
    wanted.emplace(b, b);
    if (a != b) wanted.emplace(std::min(a, b), std::max(a, b));
  }
  ceres::Covariance::Options covariance_options;
  covariance_options.num_threads = std::max(1, num_threads);
  covariance_options.apply_loss_function = false;
  ceres::Covariance covariance(covariance_options);
  const std::vector<std::pair<const double*, const double*>> pairs(wanted.begin(), wanted.end());
  if (!covariance.Compute(pairs, &problem)) {
    return absl::FailedPreconditionError("the poses' covariance could not be computed (rank-deficient graph)");
  }

  std::vector<double> d2(tested.size(), 0.0);
  for (size_t t = 0; t < tested.size(); ++t) {
    const Edge& e = graph.edges[tested[t]];
    const bool planar = e.planar;
    const int dims = planar ? 3 : 6;
    const int ambient = planar ? kSe2BlockSize : kSe3BlockSize;
    double* a = blocks[graph.node_index.at(e.from_id)].data();
    double* b = blocks[graph.node_index.at(e.to_id)].data();
    std::unique_ptr<ceres::CostFunction> cost(NewEdgeCost(e));
    Eigen::VectorXd r(dims);
    // Row-major ambient Jacobians; the tangent Jacobian is their first `dims` columns (the SE(3)
    // costs give it there, see factors.h; planar blocks have no manifold).
    std::vector<double> jacobian_a(dims * ambient), jacobian_b(dims * ambient);
    const double* parameters[2] = {a, b};
    double* jacobians[2] = {jacobian_a.data(), jacobian_b.data()};
    if (!cost->Evaluate(parameters, r.data(), jacobians)) {
      return absl::InternalError("an edge's error could not be evaluated");
    }
    Eigen::MatrixXd J(dims, 2 * dims);
    for (int row = 0; row < dims; ++row) {
      for (int col = 0; col < dims; ++col) {
        J(row, col) = jacobian_a[row * ambient + col];
        J(row, dims + col) = jacobian_b[row * ambient + col];
      }
    }
    Eigen::MatrixXd P(2 * dims, 2 * dims);
    std::vector<double> block(dims * dims);
    const auto fetch = [&](const double* x, const double* y, int row0, int col0) {
      covariance.GetCovarianceBlockInTangentSpace(x, y, block.data());  // row-major
      for (int i = 0; i < dims; ++i)
        for (int j = 0; j < dims; ++j) P(row0 + i, col0 + j) = block[i * dims + j];
    };
    fetch(a, a, 0, 0);
    fetch(b, b, dims, dims);
    fetch(a, b, 0, dims);
    P.bottomLeftCorner(dims, dims) = P.topRightCorner(dims, dims).transpose();
    const Eigen::MatrixXd S = Eigen::MatrixXd::Identity(dims, dims) + sign * J * P * J.transpose();
    if (sign < 0) {
      // Redundancy numbers (the eigenvalues of S, in [0, 1]) near 0: the edge is hardly
      // checked by the rest there, and its error along them is amplified at most 1000 times
      // (a bridge, which nothing checks, has no error left to amplify).
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(S);
      const Eigen::VectorXd along = eig.eigenvectors().transpose() * r;
      d2[t] = (along.array().square() / eig.eigenvalues().array().max(1e-3)).sum();
      continue;
    }
    d2[t] = r.dot(S.ldlt().solve(r));
  }
  return d2;
}

}  // namespace

absl::StatusOr<std::vector<double>> PredictedEdgeChi2(const PoseGraph& graph, const std::vector<size_t>& in_problem,
                                                      const std::vector<size_t>& constant_nodes,
                                                      const std::vector<size_t>& tested, int num_threads) {
  return EdgeMahalanobis(graph, in_problem, constant_nodes, tested, num_threads, +1.0);
}

absl::StatusOr<std::vector<double>> StandardisedEdgeChi2(const PoseGraph& graph, const std::vector<size_t>& in_problem,
                                                         const std::vector<size_t>& constant_nodes,
                                                         const std::vector<size_t>& tested, int num_threads) {
  return EdgeMahalanobis(graph, in_problem, constant_nodes, tested, num_threads, -1.0);
}

}  // namespace tether::solver
