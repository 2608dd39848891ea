#pragma once
// The pieces of a pose graph's Ceres problem that the optimiser and edge prediction share:
// one parameter block per node and one cost per edge (factors.h's).
//
// This header includes Ceres: include it only from solver sources.

#include <array>
#include <vector>

#include <ceres/ceres.h>

#include "common/graph/pose_graph.h"
#include "server/solver/factors.h"

namespace tether::solver {

// [tx, ty, tz, qx, qy, qz, qw] for 3D nodes, [x, y, yaw, unused...] for planar ones.
using ParameterBlock = std::array<double, kSe3BlockSize>;

// Every node's block, added to `problem` (3D ones on one NewSe3TangentManifold, which the
// problem must own: Problem::Options::manifold_ownership = TAKE_OWNERSHIP).
std::vector<ParameterBlock> AddNodeBlocks(const graph::PoseGraph& graph, ceres::Problem* problem);

// The edge's cost: EDGE_SE2 / EDGE_SE3:QUAT between two blocks, or a prior on one.
ceres::CostFunction* NewEdgeCost(const graph::Edge& edge);

// Adds the edge's residual on `blocks` (with `loss`, which may be null).
void AddEdgeResidual(const graph::PoseGraph& graph, const graph::Edge& edge, ceres::LossFunction* loss,
                     std::vector<ParameterBlock>* blocks, ceres::Problem* problem);

}  // namespace tether::solver
