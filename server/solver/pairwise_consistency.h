#pragma once
// Pairwise consistency of loop closures (PCM-style, Mangelson et al. 2018), as a filter ahead of
// GNC. Two loop closures a = (i -> j) and b = (k -> l) whose ends lie near each other along the
// odometry chain (|i - k| and |j - l| within `window` nodes) close a cycle
//     Z_a * odo(j -> l) * Z_b^-1 * odo(k -> i)  ~  identity
// with short odometry segments, so a little drift. The cycle's translation and rotation errors
// are compared with 3 sigma bounds propagated from the mean odometry and loop uncertainties
// (translation variance grows with the segments' length and with their rotation variance times
// the squared lever arm). True loop closures come in runs of mutually consistent ones; a false
// one is consistent with few of its neighbours. A loop closure consistent with less than a
// fraction of its neighbours is rejected; an isolated one is left to GNC. Loop closures that
// come alone (one per revisit) have only false neighbours at high outlier rates and are lost
// with them: the filter suits runs of loop closures, as scan matching produces.

#include <cstdint>
#include <string>
#include <vector>

#include "server/graph/pose_graph.h"

namespace tether::solver {

// Defaults from a study on intel, manhattan and city10000 with 50 % added false loop closures
// (window 25/50, bound 1/3 sigma, fraction 0.3/0.5): the propagated bounds are loose (the mean
// variances ignore how much of the chain's uncertainty cancels around a short cycle), so one
// sigma of them separates best; at window 50, fraction 0.3 the filter removed 98 % / 99 % / 83 %
// of the false ones and 1.4 % / 14 % / 0.8 % of the true ones.
struct PairwiseConsistencyOptions {
  int window = 50;          // nodes along the odometry chain
  double sigma_bound = 1.0;
  // A loop closure consistent with fewer than this fraction of its neighbours is rejected.
  double min_consistent_fraction = 0.3;
};

struct PairwiseConsistencyResult {
  std::vector<uint64_t> rejected_edge_ids;
  size_t loops = 0;
  size_t pairs_checked = 0;
  size_t pairs_consistent = 0;
  size_t isolated = 0;  // loops without a neighbour to check against
};

PairwiseConsistencyResult CheckPairwiseConsistency(const graph::PoseGraph& graph,
                                                   const PairwiseConsistencyOptions& options);

}  // namespace tether::solver
