#pragma once
// Procedural indoor scenarios: a world and, for each robot, a route through it that leaves
// and revisits places (so that loop closures exist). Seeded and deterministic.
//   office:    a corridor with rooms of varied size on both sides, doorways, tables, shelves
//              and pillars; routes walk the corridor, enter rooms and come back;
//   warehouse: a large hall with rows of tall shelves, a cross aisle and a pillar grid;
//              routes snake through the aisles and return along the perimeter;
//   corridor:  a long featureless corridor (the degenerate case for scan matching); routes go
//              to the far end and back.

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/sim/world.h"

namespace tether::sim {

// A person walking back and forth between two points (a 0.25 m x 1.8 m cylinder): clutter
// that is not part of the static world or its mesh.
struct MovingObject {
  Eigen::Vector2d from, to;
  double speed_m_per_s = 1.0;
  double phase_s = 0.0;
  Cylinder ShapeAt(double t) const;
};

struct Scenario {
  std::string preset;
  World world;
  double wall_height_m = 3.0;
  std::vector<std::vector<Eigen::Vector2d>> routes;  // one waypoint list per robot
  std::vector<MovingObject> moving;
};

// `moving_objects` people walk along the routes' straight stretches.
absl::StatusOr<Scenario> MakeScenario(const std::string& preset, uint64_t seed, int robots,
                                      int moving_objects = 0);

}  // namespace tether::sim
