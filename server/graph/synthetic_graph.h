#pragma once
// Seeded synthetic pose graphs with known ground truth, for tests, demos and benchmarks.

#include <cstdint>
#include <vector>

#include "server/graph/pose_graph.h"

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

}  // namespace tether::graph
