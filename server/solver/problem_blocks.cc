#include "server/solver/problem_blocks.h"

namespace tether::solver {

using graph::Edge;
using graph::EdgeKind;

std::vector<ParameterBlock> AddNodeBlocks(const graph::PoseGraph& graph, ceres::Problem* problem) {
  // Filled first, added after: the problem keeps pointers into the vector.
  std::vector<ParameterBlock> blocks(graph.nodes.size());
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    const Pose3& T = graph.nodes[i].T_map_node;
    if (graph.nodes[i].planar) {
      const Eigen::Vector3d xyt = PlanarFromPose(T);
      blocks[i] = {xyt[0], xyt[1], xyt[2], 0, 0, 0, 0};
    } else {
      blocks[i] = {T.translation.x(), T.translation.y(), T.translation.z(), T.rotation.x(),
                   T.rotation.y(),    T.rotation.z(),    T.rotation.w()};
    }
  }
  ceres::Manifold* se3_manifold = nullptr;
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    if (graph.nodes[i].planar) {
      problem->AddParameterBlock(blocks[i].data(), kSe2BlockSize);
    } else {
      if (!se3_manifold) se3_manifold = NewSe3TangentManifold();
      problem->AddParameterBlock(blocks[i].data(), kSe3BlockSize, se3_manifold);
    }
  }
  return blocks;
}

ceres::CostFunction* NewEdgeCost(const Edge& e) {
  if (e.kind == EdgeKind::kPrior) {
    return e.planar ? NewSe2PriorCost(PlanarFromPose(e.T_from_to), e.information)
                    : NewSe3PriorCost(e.T_from_to, e.information);
  }
  return e.planar ? NewSe2BetweenCost(PlanarFromPose(e.T_from_to), e.information)
                  : NewSe3BetweenCost(e.T_from_to, e.information);
}

void AddEdgeResidual(const graph::PoseGraph& graph, const Edge& e, ceres::LossFunction* loss,
                     std::vector<ParameterBlock>* blocks, ceres::Problem* problem) {
  double* to = (*blocks)[graph.node_index.at(e.to_id)].data();
  if (e.kind == EdgeKind::kPrior) {
    problem->AddResidualBlock(NewEdgeCost(e), loss, to);
  } else {
    problem->AddResidualBlock(NewEdgeCost(e), loss, (*blocks)[graph.node_index.at(e.from_id)].data(), to);
  }
}

}  // namespace tether::solver
