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
// fraction of its neighbours is rejected; an isolated one is left to what follows (pcm+gnc
// predicts it from the rest, then GNC). Loop closures that come alone (one per revisit) have
// only false neighbours at high outlier rates and are lost with them: the filter suits runs of
// loop closures, as scan matching produces. Where the pairs' own cycle errors say the
// information understates the precision by far (spread_multiple), the bound narrows to that
// spread and the result says so (bound_from_data).

#include <cstdint>
#include <string>
#include <vector>

#include "common/graph/pose_graph.h"

namespace tether::solver {

// The defaults' studies: docs/tuning.md, "Pairwise consistency".
struct PairwiseConsistencyOptions {
  int window = 50;          // nodes along the odometry chain
  double sigma_bound = 1.0;
  // A loop closure consistent with fewer than this fraction of its neighbours is rejected.
  double min_consistent_fraction = 0.3;
  // The bound shrinks to this multiple of the pairs' median ratio (cycle error over its
  // propagated bound) where that is smaller: information that understates the data's precision
  // a thousandfold lets false loop closures pass any bound drawn from it. 0 keeps the stated
  // bound.
  double spread_multiple = 20.0;
};

struct PairwiseConsistencyResult {
  std::vector<uint64_t> rejected_edge_ids;
  size_t loops = 0;
  size_t pairs_checked = 0;
  size_t pairs_consistent = 0;
  // Loop closures without a neighbour to check against (sorted): the filter cannot judge them.
  std::vector<uint64_t> isolated_edge_ids;
  double median_ratio = 0.0;  // of the pairs checked: cycle error over its propagated bound
  double bound = 0.0;         // the ratio a consistent pair stays within
  // The bound came from the pairs' spread, not the stated information: that information
  // understates the loop closures' precision at least spread_multiple times.
  bool bound_from_data = false;
};

PairwiseConsistencyResult CheckPairwiseConsistency(const graph::PoseGraph& graph,
                                                   const PairwiseConsistencyOptions& options);

}  // namespace tether::solver
