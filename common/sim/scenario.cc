#include "common/sim/scenario.h"

#include <algorithm>
#include <random>

#include "absl/strings/str_cat.h"

namespace tether::sim {
namespace {

constexpr double kWall = 0.2;  // wall thickness, m

// A wall segment along x or y from a to b (axis-aligned), optionally with door gaps given as
// intervals along the wall.
void AddWall(std::vector<Box>* boxes, Eigen::Vector2d a, Eigen::Vector2d b, double height,
             std::vector<std::pair<double, double>> gaps = {}) {
  const bool along_x = std::abs(b.y() - a.y()) < 1e-9;
  double lo = along_x ? std::min(a.x(), b.x()) : std::min(a.y(), b.y());
  const double hi = along_x ? std::max(a.x(), b.x()) : std::max(a.y(), b.y());
  std::sort(gaps.begin(), gaps.end());
  gaps.emplace_back(hi, hi);
  for (const auto& [g0, g1] : gaps) {
    if (g0 > lo) {
      Box w;
      if (along_x) {
        w.min = {lo, a.y() - kWall / 2, 0.0};
        w.max = {g0, a.y() + kWall / 2, height};
      } else {
        w.min = {a.x() - kWall / 2, lo, 0.0};
        w.max = {a.x() + kWall / 2, g0, height};
      }
      boxes->push_back(w);
    }
    lo = std::max(lo, g1);
  }
}

Box MakeBox(double x0, double y0, double x1, double y1, double z0, double z1) {
  return Box{{std::min(x0, x1), std::min(y0, y1), z0}, {std::max(x0, x1), std::max(y0, y1), z1}};
}

struct Room {
  double x0, x1;       // extent along the corridor
  double y0, y1;       // extent across
  double door_x;       // centre of its door on the corridor wall
  double door_y;       // y of that wall
  bool north;
};

Scenario Office(uint64_t seed, int robots) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double h = 3.0;
  const double length = 30.0 + 10.0 * u(rng);
  const double corridor = 2.0;
  const double depth_n = 4.0 + 2.5 * u(rng), depth_s = 4.0 + 2.5 * u(rng);
  std::vector<Box> boxes;
  std::vector<Cylinder> cylinders;
  std::vector<Room> rooms;
  for (bool north : {true, false}) {
    double x = 0.0;
    while (x < length - 2.5) {
      double width = 3.0 + 5.0 * u(rng);
      if (length - (x + width) < 3.0) width = length - x;
      Room r;
      r.x0 = x;
      r.x1 = x + width;
      r.north = north;
      r.door_y = north ? corridor : 0.0;
      r.y0 = north ? corridor : -depth_s;
      r.y1 = north ? corridor + depth_n : 0.0;
      r.door_x = r.x0 + 0.8 + (width - 1.6) * u(rng);
      rooms.push_back(r);
      x += width;
    }
  }
  // Outer walls, corridor walls with one 1 m door per room, partitions between rooms.
  AddWall(&boxes, {0, -depth_s}, {length, -depth_s}, h);
  AddWall(&boxes, {0, corridor + depth_n}, {length, corridor + depth_n}, h);
  AddWall(&boxes, {0, -depth_s}, {0, corridor + depth_n}, h);
  AddWall(&boxes, {length, -depth_s}, {length, corridor + depth_n}, h);
  for (bool north : {true, false}) {
    std::vector<std::pair<double, double>> doors;
    for (const Room& r : rooms)
      if (r.north == north) doors.emplace_back(r.door_x - 0.5, r.door_x + 0.5);
    AddWall(&boxes, {0, north ? corridor : 0.0}, {length, north ? corridor : 0.0}, h, doors);
  }
  for (const Room& r : rooms) {
    if (r.x1 < length - 1e-6) AddWall(&boxes, {r.x1, r.y0}, {r.x1, r.y1}, h);
    // Furniture against the far wall, clear of the room centre and the door.
    const double far_y = r.north ? r.y1 - kWall / 2 : r.y0 + kWall / 2;
    const double sign = r.north ? -1.0 : 1.0;
    const double kind = u(rng);
    if (kind < 0.45) {  // shelf: 0.4 m deep, 1.8 m tall
      const double w = std::min(2.0, r.x1 - r.x0 - 1.0);
      const double cx = 0.5 * (r.x0 + r.x1) + (u(rng) - 0.5) * (r.x1 - r.x0 - w - 0.6);
      boxes.push_back(MakeBox(cx - w / 2, far_y, cx + w / 2, far_y + sign * 0.4, 0.0, 1.8));
    } else if (kind < 0.9) {  // table: 1.2 x 0.8 x 0.75 m, a slab on legs (a box to the sensor)
      const double cx = r.x0 + 0.9 + (r.x1 - r.x0 - 1.8) * u(rng);
      boxes.push_back(MakeBox(cx - 0.6, far_y + sign * 0.3, cx + 0.6, far_y + sign * 1.1, 0.0, 0.75));
    } else {  // pillar
      const double cx = r.x0 + 0.7 + (r.x1 - r.x0 - 1.4) * u(rng);
      cylinders.push_back({{cx, far_y + sign * 0.6}, 0.25, 0.0, h});
    }
  }
  Scenario s;
  s.preset = "office";
  s.wall_height_m = h;
  s.world = World(std::move(boxes), std::move(cylinders), 0.0, h);
  const double yc = corridor / 2;
  // Robot k starts in the corridor at a different place, walks to one end and to the other,
  // stepping into every k-th room, then returns to its start: every place is seen twice.
  std::vector<const Room*> by_x;
  for (const Room& r : rooms) by_x.push_back(&r);
  std::sort(by_x.begin(), by_x.end(), [](const Room* a, const Room* b) { return a->door_x < b->door_x; });
  for (int k = 0; k < robots; ++k) {
    std::vector<Eigen::Vector2d> route;
    const double start_x = 1.5 + (length - 3.0) * (k + 0.5) / robots;
    route.emplace_back(start_x, yc);
    const auto visit = [&](const Room& r) {
      const Eigen::Vector2d door(r.door_x, r.door_y);
      const Eigen::Vector2d inside(r.door_x, 0.5 * (r.y0 + r.y1));
      route.emplace_back(r.door_x, yc);
      route.push_back(door);
      route.push_back(inside);
      route.push_back(door);
      route.emplace_back(r.door_x, yc);
    };
    size_t i = 0;
    for (const Room* r : by_x) {  // outward to the far end
      if (r->door_x > start_x && (i++ + k) % 2 == 0) visit(*r);
    }
    route.emplace_back(length - 1.0, yc);
    for (auto it = by_x.rbegin(); it != by_x.rend(); ++it) {  // all the way back
      if ((i++ + k) % 3 == 0) visit(**it);
    }
    route.emplace_back(1.0, yc);
    route.emplace_back(start_x, yc);
    s.routes.push_back(route);
  }
  return s;
}

Scenario Warehouse(uint64_t seed, int robots) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double h = 8.0, lx = 40.0, ly = 30.0;
  std::vector<Box> boxes;
  std::vector<Cylinder> cylinders;
  AddWall(&boxes, {0, 0}, {lx, 0}, h);
  AddWall(&boxes, {0, ly}, {lx, ly}, h);
  AddWall(&boxes, {0, 0}, {0, ly}, h);
  AddWall(&boxes, {lx, 0}, {lx, ly}, h);
  std::vector<double> rows;
  for (double y = 6.0; y < ly - 4.0; y += 5.0) rows.push_back(y);
  for (double y : rows) {
    // Two shelf runs per row with a cross aisle in the middle; lengths vary a little.
    const double a = 5.0 + 2.0 * u(rng), b = 18.0, c = 22.0, d = lx - 5.0 - 2.0 * u(rng);
    boxes.push_back(MakeBox(a, y - 0.5, b, y + 0.5, 0.0, 2.5 + 2.0 * u(rng)));
    boxes.push_back(MakeBox(c, y - 0.5, d, y + 0.5, 0.0, 2.5 + 2.0 * u(rng)));
  }
  // Pillars in two lines 1 m from the long walls, clear of the perimeter route.
  for (double x = 10.0; x < lx; x += 10.0)
    for (double y : {1.0, ly - 1.0}) cylinders.push_back({{x, y}, 0.3, 0.0, h});
  Scenario s;
  s.preset = "warehouse";
  s.wall_height_m = h;
  s.world = World(std::move(boxes), std::move(cylinders), 0.0, h);
  for (int k = 0; k < robots; ++k) {
    std::vector<Eigen::Vector2d> route;
    const bool mirrored = k % 2 == 1;
    const auto X = [&](double x) { return mirrored ? lx - x : x; };
    const double lane = 2.0 + 0.5 * (k % 3);  // robots keep to slightly different lanes
    route.emplace_back(X(2.0), lane);
    // Snake through the aisles between rows, then back along the perimeter.
    std::vector<double> aisles = {3.5 + 0.5 * (k % 3)};
    for (size_t i = 0; i + 1 < rows.size(); ++i) aisles.push_back(0.5 * (rows[i] + rows[i + 1]));
    aisles.push_back(ly - 2.0);
    bool east = true;
    for (double y : aisles) {
      route.emplace_back(X(east ? 2.0 : lx - 2.0), y);
      route.emplace_back(X(east ? lx - 2.0 : 2.0), y);
      east = !east;
    }
    route.emplace_back(X(2.0), ly - 2.0);
    route.emplace_back(X(2.0), lane);
    route.emplace_back(X(20.0), lane);
    route.emplace_back(X(20.0), ly - 2.0);  // up the cross aisle: a loop through the middle
    route.emplace_back(X(2.0), ly - 2.0);
    route.emplace_back(X(2.0), lane);
    s.routes.push_back(route);
  }
  return s;
}

Scenario Corridor(uint64_t seed, int robots) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double h = 3.0, length = 50.0 + 20.0 * u(rng), width = 2.4;
  std::vector<Box> boxes;
  AddWall(&boxes, {0, 0}, {length, 0}, h);
  AddWall(&boxes, {0, width}, {length, width}, h);
  AddWall(&boxes, {0, 0}, {0, width}, h);
  AddWall(&boxes, {length, 0}, {length, width}, h);
  Scenario s;
  s.preset = "corridor";
  s.wall_height_m = h;
  s.world = World(std::move(boxes), {}, 0.0, h);
  for (int k = 0; k < robots; ++k) {
    const double y = width / 2 + 0.3 * (k % 2 ? 1 : -1) * (k > 0);
    s.routes.push_back({{1.0 + 2.0 * k, y}, {length - 1.0, y}, {1.0, y}, {1.0 + 2.0 * k, y}});
  }
  return s;
}

}  // namespace

Cylinder MovingObject::ShapeAt(double t) const {
  const double length = (to - from).norm();
  double s = length > 0 ? std::fmod((t + phase_s) * speed_m_per_s, 2 * length) : 0.0;
  if (s > length) s = 2 * length - s;  // walk back
  const Eigen::Vector2d p = length > 0 ? from + (to - from) * (s / length) : from;
  return Cylinder{p, 0.25, 0.0, 1.8};
}

absl::StatusOr<Scenario> MakeScenario(const std::string& preset, uint64_t seed, int robots,
                                      int moving_objects) {
  if (robots < 1 || robots > 16) return absl::InvalidArgumentError("robots must be 1 to 16");
  if (moving_objects < 0 || moving_objects > 100) {
    return absl::InvalidArgumentError("moving objects must be 0 to 100");
  }
  Scenario s;
  if (preset == "office") s = Office(seed, robots);
  else if (preset == "warehouse") s = Warehouse(seed, robots);
  else if (preset == "corridor") s = Corridor(seed, robots);
  else {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown preset '", preset, "' (office, warehouse, corridor)"));
  }
  // People walk the longest straight stretches of the routes, offset sideways by 0.6 m so
  // that they pass the robots rather than block them.
  std::mt19937_64 rng(seed ^ 0xC0FFEEull);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> stretches;
  for (const auto& route : s.routes)
    for (size_t i = 0; i + 1 < route.size(); ++i)
      if ((route[i + 1] - route[i]).norm() > 4.0) stretches.emplace_back(route[i], route[i + 1]);
  for (int k = 0; k < moving_objects && !stretches.empty(); ++k) {
    const auto& [a, b] = stretches[static_cast<size_t>(u(rng) * stretches.size()) % stretches.size()];
    const Eigen::Vector2d dir = (b - a).normalized();
    const Eigen::Vector2d side(-dir.y(), dir.x());
    const Eigen::Vector2d offset = (u(rng) < 0.5 ? 0.6 : -0.6) * side;
    s.moving.push_back({a + offset, b + offset, 0.8 + 0.6 * u(rng), 100.0 * u(rng)});
  }
  return s;
}

}  // namespace tether::sim
