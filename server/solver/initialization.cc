#include "server/solver/initialization.h"

#include <algorithm>
#include <cmath>
#include <deque>

#include <Eigen/LU>
#include <Eigen/OrderingMethods>
#include <Eigen/SVD>
#include <Eigen/SparseCholesky>

#include "absl/strings/str_cat.h"
#include "server/solver/gauge.h"

namespace tether::solver {
namespace {

using graph::Edge;
using graph::EdgeKind;
using graph::PoseGraph;

// Blocks are at most 3x3: fixed-capacity storage keeps the per-edge algebra off the heap.
using Block = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 3, 3>;

// One term w ||X_j - M X_i - C||_F^2 of a linear synchronisation problem. Index -1 names the map
// frame, whose value is known.
struct SyncTerm {
  int i;
  int j;
  Block M;  // d x d
  Block C;  // d x c
  double w;
};

// Where each free node comes in the elimination order of both synchronisation stages (-1 for a
// known node). Their normal matrices share one pattern, the free nodes' graph with d x d blocks
// (d = 2 or 3 for rotations, 1 for translations), so one minimum-degree ordering of that graph
// serves both: ordering the scalar matrices separately cost more than factoring them (manhattan:
// 6.7 of 15.7 ms).
std::vector<int> EliminationPositions(const std::vector<bool>& known, const std::vector<SyncTerm>& terms) {
  const int n = static_cast<int>(known.size());
  std::vector<int> free_index(n, -1);
  int num_free = 0;
  for (int i = 0; i < n; ++i)
    if (!known[i]) free_index[i] = num_free++;
  std::vector<Eigen::Triplet<double>> pattern;
  pattern.reserve(terms.size() + num_free);
  for (int i = 0; i < num_free; ++i) pattern.emplace_back(i, i, 1.0);
  for (const SyncTerm& t : terms) {
    const int fi = t.i < 0 ? -1 : free_index[t.i];
    const int fj = t.j < 0 ? -1 : free_index[t.j];
    if (fi >= 0 && fj >= 0 && fi != fj) pattern.emplace_back(std::max(fi, fj), std::min(fi, fj), 1.0);
  }
  Eigen::SparseMatrix<double> graph_pattern(num_free, num_free);
  graph_pattern.setFromTriplets(pattern.begin(), pattern.end());
  Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> order;
  // AMD of the symmetric pattern; order.indices()[k] is the free node eliminated k-th.
  Eigen::AMDOrdering<int>()(graph_pattern.selfadjointView<Eigen::Lower>(), order);
  std::vector<int> position_of_free(num_free);
  for (int k = 0; k < num_free; ++k) position_of_free[order.indices()[k]] = k;
  std::vector<int> position(n, -1);
  for (int i = 0; i < n; ++i)
    if (free_index[i] >= 0) position[i] = position_of_free[free_index[i]];
  return position;
}

// Minimises sum_k w_k ||X_j - M_k X_i - C_k||_F^2 over the unknown X (each d x c). Nodes with
// position -1 and the map frame (value map_value) stay fixed; the others are numbered by their
// elimination position. Normal equations (lower triangle only), sparse LDL^T in that order.
absl::Status SolveLinearSync(int d, int c, const std::vector<int>& position, const Block& map_value,
                             const std::vector<SyncTerm>& terms, std::vector<Block>* X) {
  const int n = static_cast<int>(position.size());
  const int num_free = static_cast<int>(std::count_if(position.begin(), position.end(), [](int p) { return p >= 0; }));
  if (num_free == 0) return absl::OkStatus();

  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(terms.size() * 3 * d * d);
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(num_free * d, c);
  // Block (row_var, col_var) of the symmetric matrix, stored where it falls in the lower triangle.
  const auto add_off_diagonal = [&](int row_var, int col_var, const Block& block) {
    const bool lower = row_var > col_var;
    for (int r = 0; r < d; ++r)
      for (int k = 0; k < d; ++k)
        if (block(r, k) != 0.0) {
          lower ? triplets.emplace_back(row_var * d + r, col_var * d + k, block(r, k))
                : triplets.emplace_back(col_var * d + k, row_var * d + r, block(r, k));
        }
  };
  const auto add_diagonal = [&](int var, const Block& block) {
    for (int r = 0; r < d; ++r)
      for (int k = 0; k <= r; ++k)
        if (block(r, k) != 0.0) triplets.emplace_back(var * d + r, var * d + k, block(r, k));
  };
  const auto value_of = [&](int node) -> const Block& {
    if (node < 0) return map_value;
    return (*X)[node];
  };
  const Block I = Block::Identity(d, d);
  for (const SyncTerm& t : terms) {
    const int fi = t.i < 0 ? -1 : position[t.i];
    const int fj = t.j < 0 ? -1 : position[t.j];
    if (fi < 0 && fj < 0) continue;
    if (fi >= 0 && fj >= 0) {
      add_diagonal(fi, t.w * t.M.transpose() * t.M);
      add_diagonal(fj, t.w * I);
      add_off_diagonal(fj, fi, -t.w * t.M);
      G.middleRows(fi * d, d) -= t.w * t.M.transpose() * t.C;
      G.middleRows(fj * d, d) += t.w * t.C;
    } else if (fi >= 0) {  // X_j known: minimise ||M X_i - (X_j - C)||^2
      add_diagonal(fi, t.w * t.M.transpose() * t.M);
      G.middleRows(fi * d, d) += t.w * t.M.transpose() * (value_of(t.j) - t.C);
    } else {  // X_i known: minimise ||X_j - (M X_i + C)||^2
      add_diagonal(fj, t.w * I);
      G.middleRows(fj * d, d) += t.w * (t.M * value_of(t.i) + t.C);
    }
  }
  Eigen::SparseMatrix<double> H(num_free * d, num_free * d);
  H.setFromTriplets(triplets.begin(), triplets.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Lower, Eigen::NaturalOrdering<int>> ldlt(H);
  if (ldlt.info() != Eigen::Success) {
    return absl::FailedPreconditionError("chordal initialisation: the linear system is singular");
  }
  const Eigen::MatrixXd solution = ldlt.solve(G);
  if (ldlt.info() != Eigen::Success || !solution.allFinite()) {
    return absl::FailedPreconditionError("chordal initialisation: solve failed");
  }
  for (int i = 0; i < n; ++i)
    if (position[i] >= 0) (*X)[i] = solution.middleRows(position[i] * d, d);
  return absl::OkStatus();
}

double PositiveOr(double value, double fallback) {
  return std::isfinite(value) && value > 0.0 ? value : fallback;
}

// Isotropic weights of an edge (see information.h): tau for translation, kappa for rotation.
void IsotropicWeights(const Edge& e, double* tau, double* kappa) {
  if (e.planar) {
    *tau = 2.0 / e.information.topLeftCorner<2, 2>().inverse().trace();
    *kappa = e.information(2, 2);
  } else {
    *tau = 3.0 / e.information.topLeftCorner<3, 3>().inverse().trace();
    *kappa = 3.0 / (2.0 * e.information.bottomRightCorner<3, 3>().inverse().trace());
  }
  *tau = PositiveOr(*tau, 1.0);
  *kappa = PositiveOr(*kappa, 1.0);
}

Eigen::Matrix3d ProjectToSO3(const Eigen::Matrix3d& M) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

// Runs both chordal stages on the nodes of one dimension (planar or not).
absl::Status ChordalForDimension(PoseGraph* graph, const Gauge& gauge, bool planar) {
  const int n = static_cast<int>(graph->nodes.size());
  std::vector<bool> known(n, true);
  bool any = false;
  for (int i = 0; i < n; ++i) {
    if (graph->nodes[i].planar == planar && !gauge.is_constant[i]) {
      known[i] = false;
      any = true;
    }
  }
  if (!any) return absl::OkStatus();
  const int dr = planar ? 2 : 3;  // rotation unknown per node: (cos, sin) or R^T
  const int cr = planar ? 1 : 3;
  const int ct = planar ? 2 : 3;

  std::vector<Block> rot(n), trans(n);
  for (int i = 0; i < n; ++i) {
    const Pose3& T = graph->nodes[i].T_map_node;
    if (planar) {
      const double yaw = PlanarFromPose(T)[2];
      rot[i] = Eigen::Vector2d(std::cos(yaw), std::sin(yaw));
      trans[i] = T.translation.head<2>().transpose();
    } else {
      rot[i] = T.rotation.toRotationMatrix().transpose();
      trans[i] = T.translation.transpose();
    }
  }

  // Stage 1: rotations. Planar: z_j = M(z_ij) z_i in complex form; 3D: R_j^T = R_ij^T R_i^T.
  std::vector<SyncTerm> terms;
  std::vector<double> taus;
  terms.reserve(graph->edges.size());
  for (const Edge& e : graph->edges) {
    if (e.planar != planar) continue;
    double tau, kappa;
    IsotropicWeights(e, &tau, &kappa);
    SyncTerm t;
    t.i = e.kind == EdgeKind::kPrior ? -1 : static_cast<int>(graph->node_index.at(e.from_id));
    t.j = static_cast<int>(graph->node_index.at(e.to_id));
    if (planar) {
      const double yaw = PlanarFromPose(e.T_from_to)[2];
      Eigen::Matrix2d M;
      M << std::cos(yaw), -std::sin(yaw), std::sin(yaw), std::cos(yaw);
      t.M = M;
    } else {
      t.M = e.T_from_to.rotation.toRotationMatrix().transpose();
    }
    t.C = Block::Zero(dr, cr);
    t.w = kappa;
    terms.push_back(std::move(t));
    taus.push_back(tau);
  }
  const Block map_rotation = planar ? Block(Eigen::Vector2d(1.0, 0.0)) : Block::Identity(3, 3);
  const std::vector<int> position = EliminationPositions(known, terms);
  if (auto s = SolveLinearSync(dr, cr, position, map_rotation, terms, &rot); !s.ok()) return s;

  std::vector<Eigen::Matrix3d> R(n);
  for (int i = 0; i < n; ++i) {
    if (planar) {
      const double yaw = std::atan2(rot[i](1, 0), rot[i](0, 0));
      R[i] = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    } else {
      R[i] = known[i] ? Eigen::Matrix3d(rot[i].transpose())
                      : ProjectToSO3(Eigen::Matrix3d(rot[i].transpose()));
    }
  }

  // Stage 2: translations, t_j - t_i = R_i t_ij with the rotations of stage 1.
  size_t k = 0;
  for (const Edge& e : graph->edges) {
    if (e.planar != planar) continue;
    SyncTerm& t = terms[k];
    const Eigen::Matrix3d R_i = t.i < 0 ? Eigen::Matrix3d::Identity() : R[t.i];
    const Eigen::Vector3d rotated = R_i * e.T_from_to.translation;
    t.M = Block::Identity(1, 1);
    t.C = rotated.head(ct).transpose();
    t.w = taus[k];
    ++k;
  }
  if (auto s = SolveLinearSync(1, ct, position, Block::Zero(1, ct), terms, &trans);
      !s.ok()) {
    return s;
  }

  for (int i = 0; i < n; ++i) {
    if (known[i]) continue;
    graph::Node& node = graph->nodes[i];
    if (planar) {
      node.T_map_node = PoseFromPlanar(trans[i](0, 0), trans[i](0, 1),
                                       std::atan2(R[i](1, 0), R[i](0, 0)));
    } else {
      node.T_map_node.rotation = Eigen::Quaterniond(R[i]).normalized();
      node.T_map_node.translation = trans[i].row(0).transpose();
    }
  }
  return absl::OkStatus();
}

Pose3 KeepPlanar(const Pose3& pose, bool planar) {
  if (!planar) return pose;
  const Eigen::Vector3d xyt = PlanarFromPose(pose);
  return PoseFromPlanar(xyt[0], xyt[1], xyt[2]);
}

}  // namespace

absl::Status ChordalInitialize(PoseGraph* graph, const std::vector<uint64_t>& fixed_ids) {
  const Gauge gauge = ChooseGauge(*graph, fixed_ids);
  if (auto s = ChordalForDimension(graph, gauge, /*planar=*/true); !s.ok()) return s;
  return ChordalForDimension(graph, gauge, /*planar=*/false);
}

absl::Status OdometryInitialize(PoseGraph* graph, const std::vector<uint64_t>& fixed_ids) {
  const Gauge gauge = ChooseGauge(*graph, fixed_ids);
  const size_t n = graph->nodes.size();
  std::vector<std::vector<size_t>> incident(n);
  for (size_t k = 0; k < graph->edges.size(); ++k) {
    const Edge& e = graph->edges[k];
    incident[graph->node_index.at(e.from_id)].push_back(k);
    if (e.to_id != e.from_id) incident[graph->node_index.at(e.to_id)].push_back(k);
  }
  std::vector<bool> placed(n, false);
  std::deque<size_t> frontier;
  for (size_t i : gauge.constant_nodes) {
    placed[i] = true;
    frontier.push_back(i);
  }
  for (const Edge& e : graph->edges) {  // a prior places its node directly
    if (e.kind != EdgeKind::kPrior) continue;
    const size_t i = graph->node_index.at(e.to_id);
    if (placed[i]) continue;
    graph->nodes[i].T_map_node = KeepPlanar(e.T_from_to, graph->nodes[i].planar);
    placed[i] = true;
    frontier.push_back(i);
  }
  // Pass 0 walks odometry edges only; pass 1 reaches what is left through any edge.
  for (int pass = 0; pass < 2; ++pass) {
    if (pass == 1) {
      frontier.clear();
      for (size_t i = 0; i < n; ++i)
        if (placed[i]) frontier.push_back(i);
    }
    while (!frontier.empty()) {
      const size_t a = frontier.front();
      frontier.pop_front();
      for (size_t k : incident[a]) {
        const Edge& e = graph->edges[k];
        if (e.kind == EdgeKind::kPrior) continue;
        if (pass == 0 && e.kind != EdgeKind::kOdometry) continue;
        const bool forward = graph->node_index.at(e.from_id) == a;
        const size_t b = graph->node_index.at(forward ? e.to_id : e.from_id);
        if (placed[b]) continue;
        const Pose3 T = forward ? graph->nodes[a].T_map_node * e.T_from_to
                                : graph->nodes[a].T_map_node * e.T_from_to.Inverse();
        graph->nodes[b].T_map_node = KeepPlanar(T, graph->nodes[b].planar);
        placed[b] = true;
        frontier.push_back(b);
      }
    }
  }
  return absl::OkStatus();
}

}  // namespace tether::solver
