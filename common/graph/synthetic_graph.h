#pragma once
// Seeded synthetic pose graphs with known ground truth, for tests, demos and benchmarks.

#include <cstdint>
#include <string>
#include <vector>

#include "common/graph/pose_graph.h"

namespace tether::graph {

struct SyntheticGraphOptions {
  enum class Shape {
    kSphere,     // 3D: a spiral on a sphere, odometry along it, loops to the ring below
    kManhattan,  // 2D: a random walk on a unit grid, loops to earlier visits of a cell
  };
  Shape shape = Shape::kSphere;
  int nodes = 500;
  uint64_t seed = 1;
  double translation_sigma_m = 0.05;
  double rotation_sigma_rad = 0.01;
  double loop_probability = 0.5;  // Manhattan: chance of closing a loop at a revisited cell
};

struct SyntheticGraph {
  PoseGraph graph;     // node poses: the odometry chain (drifting initial guess)
  PoseGraph truth;     // same ids, ground-truth poses, measurements without noise
};

// Measurements are truth perturbed by Gaussian noise of the given sigmas; each edge's
// information is the matching inverse covariance in g2o's error coordinates.
SyntheticGraph MakeSyntheticGraph(const SyntheticGraphOptions& options);

// Adds `count` false loop closures between random pairs of nodes at least two apart, with
// random measurements (translation up to 5 m per axis, any heading; 3D: any rotation) and the
// information of a random existing edge of the same dimension, so that they are as certain as
// the real ones: gross outliers. Their ids are first_id, first_id + 1, ...; returned in order.
std::vector<uint64_t> AddFalseLoopClosures(PoseGraph* graph, size_t count, uint64_t seed,
                                           uint64_t first_id);

// Two robots from one graph, as a multi-robot test or benchmark needs them: the nodes are split
// at the median id, the odometry edges across the split are dropped, the second half becomes
// trajectory `second` (the first `first`) with its initial poses moved by T_offset (a frame
// unknown to the solver), and every loop edge across the split becomes an inter-robot edge.
// Returns those inter-robot edges' ids.
std::vector<uint64_t> SplitIntoTwoRobots(PoseGraph* graph, const Pose3& T_offset,
                                         const std::string& first, const std::string& second);

}  // namespace tether::graph
