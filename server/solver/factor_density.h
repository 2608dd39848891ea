#pragma once
// How dense the Cholesky factor of a pose graph's normal equations will be, predicted from the
// graph alone (before any numbers): it decides which sparse Cholesky pays. Supernodal CHOLMOD
// (dense BLAS kernels on column blocks) wins when the factor has large dense column blocks
// (sphere2500: 3.8 ms per solve against CXSparse's 12); a simplicial factorisation (CXSparse)
// wins on the chain-like graphs most trajectories are, where supernodes stay small and the
// BLAS calls cost more than they do (parking-garage, city10000, the 2D datasets).

#include <cstddef>
#include <functional>
#include <utility>
#include <vector>

#include "common/graph/pose_graph.h"

namespace tether::solver {

struct FactorDensity {
  size_t factor_blocks = 0;  // block entries of L (diagonal included) under an AMD ordering
  // Floating-point work per entry of L at the block level: sum_j c_j^2 / sum_j c_j over the
  // block-column counts c_j. Times the block size it is CHOLMOD's flops / nnz(L), which
  // CHOLMOD itself compares with 40 to choose a supernodal factorisation.
  double work_per_entry = 0.0;
  // Flops of one numeric factorisation with `block` x `block` blocks (3 planar, 6 in 3D):
  // entries of L times the work per entry.
  double Flops(double block) const { return static_cast<double>(factor_blocks) * block * block * work_per_entry * block; }
};

// `node_count` blocks; `pairs` the (i, j) blocks coupled by an edge (either order, repeats
// allowed). AMD ordering, elimination tree and column counts (Liu 1990), O(nnz(L)).
FactorDensity PredictFactorDensity(size_t node_count, const std::vector<std::pair<int, int>>& pairs);

// The same for the problem of `graph`'s edges that `include` accepts (priors couple no pair).
FactorDensity PredictFactorDensity(const graph::PoseGraph& graph,
                                   const std::function<bool(const graph::Edge&)>& include);

}  // namespace tether::solver
