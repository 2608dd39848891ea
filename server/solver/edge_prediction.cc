#include "server/solver/edge_prediction.h"

#include <algorithm>
#include <array>
#include <memory>
#include <set>
#include <thread>
#include <tuple>
#include <utility>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/OrderingMethods>
#include <Eigen/SparseCholesky>

#include "server/solver/problem_blocks.h"

namespace tether::solver {

using graph::Edge;
using graph::EdgeKind;
using graph::PoseGraph;

namespace {

// An edge's whitened error and its tangent Jacobians (dims x dims each; the prior's on `to`).
struct EdgeLinearisation {
  Eigen::VectorXd r;
  Eigen::MatrixXd J_from, J_to;
};

absl::StatusOr<EdgeLinearisation> Linearise(const PoseGraph& graph, const Edge& e,
                                            const std::vector<ParameterBlock>& blocks) {
  const int dims = e.planar ? 3 : 6;
  const int ambient = e.planar ? kSe2BlockSize : kSe3BlockSize;
  const bool prior = e.kind == EdgeKind::kPrior;
  std::unique_ptr<ceres::CostFunction> cost(NewEdgeCost(e));
  EdgeLinearisation out{Eigen::VectorXd(dims), Eigen::MatrixXd::Zero(dims, dims), Eigen::MatrixXd(dims, dims)};
  // Row-major ambient Jacobians; the tangent Jacobian is their first `dims` columns (the SE(3)
  // costs give it there, see factors.h; planar blocks have no manifold).
  std::vector<double> jacobian_from(dims * ambient), jacobian_to(dims * ambient);
  const double* to = blocks[graph.node_index.at(e.to_id)].data();
  const double* parameters[2] = {prior ? to : blocks[graph.node_index.at(e.from_id)].data(), to};
  double* jacobians[2] = {prior ? jacobian_to.data() : jacobian_from.data(), jacobian_to.data()};
  if (!cost->Evaluate(parameters, out.r.data(), jacobians)) {
    return absl::InternalError("an edge's error could not be evaluated");
  }
  for (int row = 0; row < dims; ++row) {
    for (int col = 0; col < dims; ++col) {
      if (!prior) out.J_from(row, col) = jacobian_from[row * ambient + col];
      out.J_to(row, col) = jacobian_to[row * ambient + col];
    }
  }
  return out;
}

// The poses' covariance in the tangent space, P = H^-1 for H = sum_k J_k^T J_k over the
// problem's whitened edges (the gauge's nodes held: zero rows and columns), from H's sparse
// LDL^T factor (Eigen's SimplicialLDLT, AMD ordering), in two ways:
//  - on the pattern of the factor only, by selected inversion (Takahashi, Fagan and Chen
//    1973): with Z = H^-1 (after the fill-reducing permutation), Z = D^-1 L^-1 + (I - L^T) Z
//    gives, column by column from the last,
//      Z_ij = -sum_{k in L_*j} L_kj Z_ik (i in L_*j),   Z_jj = 1 / D_j - sum_{k in L_*j} L_kj Z_kj,
//    and every Z entry those sums read lies on the factor's pattern again. The blocks of the
//    node pairs the problem's edges join are on it, and the whole costs about one
//    factorisation, where one sparse solve per tangent column (Ceres' covariance) costs
//    hundreds (cubicle's 6493 loop closures touch all 5750 nodes: 34500 columns, each two
//    solves with its factor);
//  - for any two nodes (an edge outside the problem joins nodes its factor need not), by
//    sparse forward solves: Z_uv = y_u^T D^-1 y_v with L y_u = e_u, and y_u is non-zero only on
//    the path from u to the root of the factor's elimination tree (Gilbert and Peierls 1988),
//    so the two nodes' joint block costs the work of those paths' columns rather than of
//    whole solves.
class FactoredCovariance {
 public:
  absl::Status Factor(const PoseGraph& graph, const std::vector<size_t>& in_problem,
                       const std::vector<size_t>& constant_nodes, const std::vector<ParameterBlock>& blocks) {
    offset_.assign(graph.nodes.size(), -1);
    std::vector<bool> constant(graph.nodes.size(), false);
    for (size_t i : constant_nodes) constant[i] = true;
    int n = 0;
    for (size_t i = 0; i < graph.nodes.size(); ++i) {
      if (constant[i]) continue;
      offset_[i] = n;
      n += graph.nodes[i].planar ? 3 : 6;
    }
    std::vector<Eigen::Triplet<double>> entries;
    const auto add = [&](size_t a, size_t b, const Eigen::MatrixXd& block) {
      if (offset_[a] < 0 || offset_[b] < 0) return;
      // Every entry of the block, zeros too: the pattern must hold the pair whatever the values.
      for (int row = 0; row < block.rows(); ++row)
        for (int col = 0; col < block.cols(); ++col)
          if (offset_[a] + row >= offset_[b] + col) entries.emplace_back(offset_[a] + row, offset_[b] + col, block(row, col));
    };
    for (size_t k : in_problem) {
      const Edge& e = graph.edges[k];
      auto lin = Linearise(graph, e, blocks);
      if (!lin.ok()) return lin.status();
      const size_t to = graph.node_index.at(e.to_id);
      add(to, to, lin->J_to.transpose() * lin->J_to);
      if (e.kind == EdgeKind::kPrior) continue;
      const size_t from = graph.node_index.at(e.from_id);
      add(from, from, lin->J_from.transpose() * lin->J_from);
      add(from, to, lin->J_from.transpose() * lin->J_to);
      add(to, from, lin->J_to.transpose() * lin->J_from);
    }
    Eigen::SparseMatrix<double> H(n, n);
    H.setFromTriplets(entries.begin(), entries.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Lower, Eigen::AMDOrdering<int>> ldlt(H);
    if (ldlt.info() != Eigen::Success || (ldlt.vectorD().array() <= 0.0).any()) {
      return absl::FailedPreconditionError("the poses' covariance could not be computed (rank-deficient graph)");
    }
    permuted_ = ldlt.permutationP().indices();
    const Eigen::SparseMatrix<double>& L = ldlt.matrixL().nestedExpression();
    outer_.assign(L.outerIndexPtr(), L.outerIndexPtr() + n + 1);
    rows_.assign(L.innerIndexPtr(), L.innerIndexPtr() + outer_[n]);
    values_.assign(L.valuePtr(), L.valuePtr() + outer_[n]);
    const Eigen::VectorXd d = ldlt.vectorD();  // a copy: vectorD() returns by value
    d_.assign(d.data(), d.data() + n);
    return absl::OkStatus();
  }

  // Z on the factor's pattern (the Takahashi recursion above), for Block().
  void SelectInverse() {
    const int n = static_cast<int>(d_.size());
    z_.assign(rows_.size(), 0.0);
    z_diagonal_.assign(n, 0.0);
    std::vector<double> sum;
    for (int j = n - 1; j >= 0; --j) {
      const int begin = outer_[j], end = outer_[j + 1];  // rows below the diagonal, ascending
      sum.assign(end - begin, 0.0);                        // sum_k L_kj Z_ik for each row i
      for (int b = begin; b < end; ++b) {
        const int c = rows_[b];
        sum[b - begin] += values_[b] * z_diagonal_[c];
        // Z_ic for the rows i > c of column j: all in column c (the factor's pattern is closed).
        int at = outer_[c];
        for (int a = b + 1; a < end; ++a) {
          while (rows_[at] < rows_[a]) ++at;
          sum[a - begin] += values_[b] * z_[at];  // Z_{i c} L_{c j}, i = rows_[a]
          sum[b - begin] += values_[a] * z_[at];  // Z_{c i} L_{i j}
        }
      }
      double diagonal = 1.0 / d_[j];
      for (int a = begin; a < end; ++a) {
        z_[a] = -sum[a - begin];
        diagonal += values_[a] * sum[a - begin];
      }
      z_diagonal_[j] = diagonal;
    }
  }

  // PairCovariance's work space, one per thread: zero and -1 between calls.
  struct PathScratch {
    std::vector<double> work;
    std::vector<int> slot;
  };

  // The joint covariance of nodes a and b (a's tangent coordinates first; rows and columns of a
  // held node zero; a == b gives a's block twice), by the sparse forward solves above.
  Eigen::MatrixXd PairCovariance(const PoseGraph& graph, size_t a, size_t b, PathScratch* scratch) const {
    const int dims_a = graph.nodes[a].planar ? 3 : 6, dims_b = graph.nodes[b].planar ? 3 : 6;
    Eigen::MatrixXd P = Eigen::MatrixXd::Zero(dims_a + dims_b, dims_a + dims_b);
    std::vector<int> columns;  // of P, and the factor position of each
    std::vector<int> positions;
    for (const auto& [node, first, dims] : {std::make_tuple(a, 0, dims_a), std::make_tuple(b, dims_a, dims_b)}) {
      if (offset_[node] < 0) continue;
      for (int k = 0; k < dims; ++k) {
        columns.push_back(first + k);
        positions.push_back(permuted_[offset_[node] + k]);
      }
    }
    if (columns.empty()) return P;
    const size_t n = d_.size();
    if (scratch->work.size() != n) {
      scratch->work.assign(n, 0.0);
      scratch->slot.assign(n, -1);
    }
    std::vector<double>& work = scratch->work;
    std::vector<int>& slot = scratch->slot;
    // y for each column, on the union of their paths: Y (union x columns).
    std::vector<int> path_union;
    std::vector<std::vector<std::pair<int, double>>> ys(columns.size());
    for (size_t c = 0; c < columns.size(); ++c) {
      std::vector<int> path;
      work[positions[c]] = 1.0;
      for (int j = positions[c]; j >= 0;) {
        path.push_back(j);
        const double yj = work[j];
        for (int at = outer_[j]; at < outer_[j + 1]; ++at) work[rows_[at]] -= values_[at] * yj;
        // Column j's rows are ancestors of j; the first is its parent.
        j = outer_[j] < outer_[j + 1] ? rows_[outer_[j]] : -1;
      }
      for (int j : path) {
        ys[c].emplace_back(j, work[j]);
        work[j] = 0.0;
        if (slot[j] < 0) {
          slot[j] = static_cast<int>(path_union.size());
          path_union.push_back(j);
        }
      }
    }
    Eigen::MatrixXd Y = Eigen::MatrixXd::Zero(path_union.size(), columns.size());
    for (size_t c = 0; c < columns.size(); ++c)
      for (const auto& [j, y] : ys[c]) Y(slot[j], c) = y;
    Eigen::VectorXd d_inverse(path_union.size());
    for (size_t r = 0; r < path_union.size(); ++r) {
      d_inverse[r] = 1.0 / d_[path_union[r]];
      slot[path_union[r]] = -1;
    }
    const Eigen::MatrixXd Z = Y.transpose() * d_inverse.asDiagonal() * Y;
    for (size_t r = 0; r < columns.size(); ++r)
      for (size_t c = 0; c < columns.size(); ++c) P(columns[r], columns[c]) = Z(r, c);
    return P;
  }

  // The dims(a) x dims(b) block between nodes a and b (zero where either is held), for a == b
  // or a pair some edge of the problem joins.
  Eigen::MatrixXd Block(const PoseGraph& graph, size_t a, size_t b) const {
    const int rows = graph.nodes[a].planar ? 3 : 6, cols = graph.nodes[b].planar ? 3 : 6;
    Eigen::MatrixXd block = Eigen::MatrixXd::Zero(rows, cols);
    if (offset_[a] < 0 || offset_[b] < 0) return block;
    for (int row = 0; row < rows; ++row)
      for (int col = 0; col < cols; ++col) block(row, col) = At(permuted_[offset_[a] + row], permuted_[offset_[b] + col]);
    return block;
  }

 private:
  double At(int u, int v) const {
    if (u == v) return z_diagonal_[u];
    const int row = std::max(u, v), col = std::min(u, v);
    const auto first = rows_.begin() + outer_[col], last = rows_.begin() + outer_[col + 1];
    const auto it = std::lower_bound(first, last, row);
    return it != last && *it == row ? z_[it - rows_.begin()] : 0.0;
  }

  std::vector<int> offset_;  // node -> first tangent coordinate; -1 when held
  Eigen::VectorXi permuted_;  // tangent coordinate -> its position in the factor
  std::vector<int> outer_, rows_;  // L's strictly lower part, column-compressed
  std::vector<double> values_, d_;
  std::vector<double> z_, z_diagonal_;  // SelectInverse()
};

// sign +1: prediction, S = I + J P J^T (`covariance` factored); -1: residual covariance,
// S = I - J P J^T (selected inversion done too, the tested edges in the problem).
absl::StatusOr<std::vector<double>> EdgeMahalanobis(const PoseGraph& graph, const std::vector<ParameterBlock>& blocks,
                                                    const FactoredCovariance& covariance,
                                                    const std::vector<size_t>& tested, int num_threads, double sign) {
  const bool selected = sign < 0;
  // Each tested edge on its own, the edges dealt round the threads.
  std::vector<double> d2(tested.size(), 0.0);
  const size_t workers = std::clamp<size_t>(static_cast<size_t>(std::max(1, num_threads)), 1,
                                            std::max<size_t>(1, tested.size() / 16));
  std::vector<absl::Status> failures(workers);
  const auto judge = [&](size_t worker) {
    FactoredCovariance::PathScratch scratch;
    for (size_t t = worker; t < tested.size(); t += workers) {
      const Edge& e = graph.edges[tested[t]];
      const int dims = e.planar ? 3 : 6;
      const size_t from = graph.node_index.at(e.from_id), to = graph.node_index.at(e.to_id);
      auto lin = Linearise(graph, e, blocks);
      if (!lin.ok()) {
        failures[worker] = lin.status();
        return;
      }
      Eigen::MatrixXd J(dims, 2 * dims);
      J << lin->J_from, lin->J_to;
      Eigen::MatrixXd P(2 * dims, 2 * dims);
      if (selected) {
        P.topLeftCorner(dims, dims) = covariance.Block(graph, from, from);
        P.bottomRightCorner(dims, dims) = covariance.Block(graph, to, to);
        P.topRightCorner(dims, dims) = covariance.Block(graph, from, to);
        P.bottomLeftCorner(dims, dims) = P.topRightCorner(dims, dims).transpose();
      } else {
        P = covariance.PairCovariance(graph, from, to, &scratch);
      }
      const Eigen::VectorXd& r = lin->r;
      const Eigen::MatrixXd S = Eigen::MatrixXd::Identity(dims, dims) + sign * J * P * J.transpose();
      if (sign < 0) {
        // Redundancy numbers (the eigenvalues of S, in [0, 1]) near 0: the edge is hardly
        // checked by the rest there, and its error along them is amplified at most 1000 times
        // (a bridge, which nothing checks, has no error left to amplify).
        Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(S);
        const Eigen::VectorXd along = eig.eigenvectors().transpose() * r;
        d2[t] = (along.array().square() / eig.eigenvalues().array().max(1e-3)).sum();
      } else {
        d2[t] = r.dot(S.ldlt().solve(r));
      }
    }
  };
  std::vector<std::thread> pool;
  for (size_t worker = 1; worker < workers; ++worker) pool.emplace_back(judge, worker);
  judge(0);
  for (std::thread& thread : pool) thread.join();
  for (const absl::Status& failure : failures) {
    if (!failure.ok()) return failure;
  }
  return d2;
}

absl::Status CheckInProblem(const std::vector<size_t>& in_problem, const std::vector<size_t>& tested) {
  const std::set<size_t> problem_edges(in_problem.begin(), in_problem.end());
  for (size_t k : tested) {
    if (!problem_edges.count(k)) return absl::InvalidArgumentError("a standardised edge must be in the problem");
  }
  return absl::OkStatus();
}

}  // namespace

EdgeTests StandardisedAndPredictedEdgeChi2(const PoseGraph& graph, const std::vector<size_t>& in_problem,
                                           const std::vector<size_t>& constant_nodes,
                                           const std::vector<size_t>& standardised,
                                           const std::vector<size_t>& predicted, int num_threads) {
  EdgeTests out{std::vector<double>(), std::vector<double>()};
  if (standardised.empty() && predicted.empty()) return out;
  if (auto s = CheckInProblem(in_problem, standardised); !s.ok()) out.standardised = s;
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  const std::vector<ParameterBlock> blocks = AddNodeBlocks(graph, &problem);
  // One factor for both: the standardised edges' pairs on its pattern (selected inversion), the
  // predicted ones' by forward solves.
  FactoredCovariance covariance;
  if (auto s = covariance.Factor(graph, in_problem, constant_nodes, blocks); !s.ok()) {
    if (out.standardised.ok()) out.standardised = s;
    out.predicted = s;
    return out;
  }
  if (out.standardised.ok() && !standardised.empty()) {
    covariance.SelectInverse();
    out.standardised = EdgeMahalanobis(graph, blocks, covariance, standardised, num_threads, -1.0);
  }
  if (!predicted.empty()) out.predicted = EdgeMahalanobis(graph, blocks, covariance, predicted, num_threads, +1.0);
  return out;
}

absl::StatusOr<std::vector<double>> PredictedEdgeChi2(const PoseGraph& graph, const std::vector<size_t>& in_problem,
                                                      const std::vector<size_t>& constant_nodes,
                                                      const std::vector<size_t>& tested, int num_threads) {
  return StandardisedAndPredictedEdgeChi2(graph, in_problem, constant_nodes, {}, tested, num_threads).predicted;
}

absl::StatusOr<std::vector<double>> StandardisedEdgeChi2(const PoseGraph& graph, const std::vector<size_t>& in_problem,
                                                         const std::vector<size_t>& constant_nodes,
                                                         const std::vector<size_t>& tested, int num_threads) {
  return StandardisedAndPredictedEdgeChi2(graph, in_problem, constant_nodes, tested, {}, num_threads).standardised;
}

}  // namespace tether::solver
