#include "common/sim/world.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>

#include "absl/strings/str_cat.h"

namespace tether::sim {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kEps = 1e-9;

// Slab test; returns the entry distance (or exit when the origin is inside), kInf on a miss.
double RayBox(const Box& b, const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
  double t0 = 0.0, t1 = kInf;
  for (int k = 0; k < 3; ++k) {
    if (std::abs(d[k]) < kEps) {
      if (o[k] < b.min[k] || o[k] > b.max[k]) return kInf;
      continue;
    }
    double a = (b.min[k] - o[k]) / d[k], c = (b.max[k] - o[k]) / d[k];
    if (a > c) std::swap(a, c);
    t0 = std::max(t0, a);
    t1 = std::min(t1, c);
    if (t0 > t1) return kInf;
  }
  return t0 > kEps ? t0 : t1;
}

// Side surface of a vertical cylinder: |o_xy + t d_xy - c|^2 = r^2, first root with z inside.
double RayCylinder(const Cylinder& c, const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
  const Eigen::Vector2d p = o.head<2>() - c.center;
  const Eigen::Vector2d v = d.head<2>();
  const double a = v.squaredNorm();
  if (a < kEps) return kInf;
  const double b = 2.0 * p.dot(v), cc = p.squaredNorm() - c.radius * c.radius;
  const double disc = b * b - 4 * a * cc;
  if (disc < 0) return kInf;
  const double sq = std::sqrt(disc);
  for (double t : {(-b - sq) / (2 * a), (-b + sq) / (2 * a)}) {
    if (t <= kEps) continue;
    const double z = o.z() + t * d.z();
    if (z >= c.z_min && z <= c.z_max) return t;
  }
  return kInf;
}

}  // namespace

double RayCylinderDistance(const Cylinder& c, const Eigen::Vector3d& origin,
                           const Eigen::Vector3d& dir) {
  return RayCylinder(c, origin, dir);
}

World::World(std::vector<Box> boxes, std::vector<Cylinder> cylinders, double floor_z,
             double ceiling_z)
    : boxes_(std::move(boxes)),
      cylinders_(std::move(cylinders)),
      floor_z_(floor_z),
      ceiling_z_(ceiling_z) {
  BuildGrid();
}

void World::BuildGrid() {
  min_xy_ = Eigen::Vector2d::Constant(kInf);
  max_xy_ = -min_xy_;
  for (const Box& b : boxes_) {
    min_xy_ = min_xy_.cwiseMin(b.min.head<2>());
    max_xy_ = max_xy_.cwiseMax(b.max.head<2>());
  }
  for (const Cylinder& c : cylinders_) {
    min_xy_ = min_xy_.cwiseMin(c.center - Eigen::Vector2d::Constant(c.radius));
    max_xy_ = max_xy_.cwiseMax(c.center + Eigen::Vector2d::Constant(c.radius));
  }
  if (!min_xy_.allFinite()) min_xy_ = max_xy_ = Eigen::Vector2d::Zero();
  nx_ = std::max(1, static_cast<int>(std::ceil((max_xy_.x() - min_xy_.x()) / cell_)));
  ny_ = std::max(1, static_cast<int>(std::ceil((max_xy_.y() - min_xy_.y()) / cell_)));
  cells_.assign(static_cast<size_t>(nx_) * ny_, {});
  const auto add = [&](int id, Eigen::Vector2d lo, Eigen::Vector2d hi) {
    const int x0 = std::clamp(static_cast<int>((lo.x() - min_xy_.x()) / cell_), 0, nx_ - 1);
    const int x1 = std::clamp(static_cast<int>((hi.x() - min_xy_.x()) / cell_), 0, nx_ - 1);
    const int y0 = std::clamp(static_cast<int>((lo.y() - min_xy_.y()) / cell_), 0, ny_ - 1);
    const int y1 = std::clamp(static_cast<int>((hi.y() - min_xy_.y()) / cell_), 0, ny_ - 1);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) cells_[static_cast<size_t>(y) * nx_ + x].push_back(id);
  };
  for (size_t i = 0; i < boxes_.size(); ++i)
    add(static_cast<int>(i), boxes_[i].min.head<2>(), boxes_[i].max.head<2>());
  for (size_t i = 0; i < cylinders_.size(); ++i) {
    const Eigen::Vector2d r = Eigen::Vector2d::Constant(cylinders_[i].radius);
    add(static_cast<int>(boxes_.size() + i), cylinders_[i].center - r, cylinders_[i].center + r);
  }
}

double World::HitPrimitive(int id, const Eigen::Vector3d& o, const Eigen::Vector3d& d) const {
  return id < static_cast<int>(boxes_.size()) ? RayBox(boxes_[id], o, d)
                                               : RayCylinder(cylinders_[id - boxes_.size()], o, d);
}

double World::Raycast(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double max_range) const {
  double best = max_range + 1.0;
  // Floor and ceiling planes.
  if (d.z() < -kEps) best = std::min(best, (floor_z_ - o.z()) / d.z());
  if (d.z() > kEps) best = std::min(best, (ceiling_z_ - o.z()) / d.z());
  // 2D DDA over the grid cells the ray's floor-plan projection crosses.
  const Eigen::Vector2d v = d.head<2>();
  const double speed = v.norm();  // xy distance per unit of t
  if (speed < kEps) return best;
  Eigen::Vector2d p = o.head<2>();
  // Enter the grid if the origin lies outside it.
  double t_enter = 0.0;
  for (int k = 0; k < 2; ++k) {
    const double lo = min_xy_[k], hi = min_xy_[k] + (k == 0 ? nx_ : ny_) * cell_;
    if (p[k] < lo || p[k] > hi) {
      if (std::abs(v[k]) < kEps) return best;
      const double t = ((p[k] < lo ? lo : hi) - p[k]) / v[k];
      if (t < 0) return best;
      t_enter = std::max(t_enter, t);
    }
  }
  p += (t_enter + 1e-9) * v;
  int cx = static_cast<int>(std::floor((p.x() - min_xy_.x()) / cell_));
  int cy = static_cast<int>(std::floor((p.y() - min_xy_.y()) / cell_));
  if (cx < 0 || cy < 0 || cx >= nx_ || cy >= ny_) return best;
  const int step_x = v.x() > 0 ? 1 : -1, step_y = v.y() > 0 ? 1 : -1;
  const auto boundary = [&](int c, int step, int k) {
    return min_xy_[k] + (c + (step > 0 ? 1 : 0)) * cell_;
  };
  double t_max_x = std::abs(v.x()) < kEps ? kInf : (boundary(cx, step_x, 0) - o.x()) / v.x();
  double t_max_y = std::abs(v.y()) < kEps ? kInf : (boundary(cy, step_y, 1) - o.y()) / v.y();
  const double t_delta_x = std::abs(v.x()) < kEps ? kInf : cell_ / std::abs(v.x());
  const double t_delta_y = std::abs(v.y()) < kEps ? kInf : cell_ / std::abs(v.y());
  for (;;) {
    for (int id : cells_[static_cast<size_t>(cy) * nx_ + cx]) best = std::min(best, HitPrimitive(id, o, d));
    const double t_next = std::min(t_max_x, t_max_y);
    if (best <= t_next || t_next > max_range) break;  // nothing nearer lies further on
    if (t_max_x < t_max_y) {
      cx += step_x;
      t_max_x += t_delta_x;
    } else {
      cy += step_y;
      t_max_y += t_delta_y;
    }
    if (cx < 0 || cy < 0 || cx >= nx_ || cy >= ny_) break;
  }
  return best;
}

double World::RaycastBruteForce(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                                double max_range) const {
  double best = max_range + 1.0;
  if (d.z() < -kEps) best = std::min(best, (floor_z_ - o.z()) / d.z());
  if (d.z() > kEps) best = std::min(best, (ceiling_z_ - o.z()) / d.z());
  const int n = static_cast<int>(boxes_.size() + cylinders_.size());
  for (int id = 0; id < n; ++id) best = std::min(best, HitPrimitive(id, o, d));
  return best;
}

bool World::IsFree(const Eigen::Vector2d& xy, double radius) const {
  for (const Box& b : boxes_) {
    const Eigen::Vector2d nearest = xy.cwiseMax(b.min.head<2>()).cwiseMin(b.max.head<2>());
    if ((nearest - xy).norm() < radius && b.min.z() < 1.5) return false;
  }
  for (const Cylinder& c : cylinders_) {
    if ((c.center - xy).norm() < c.radius + radius) return false;
  }
  return true;
}

io::TriangleMesh World::Mesh() const {
  io::TriangleMesh mesh;
  const auto quad = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c,
                        const Eigen::Vector3d& d) {
    const int base = static_cast<int>(mesh.vertices.size());
    for (const auto* p : {&a, &b, &c, &d}) mesh.vertices.push_back(p->cast<float>());
    mesh.faces.push_back({base, base + 1, base + 2});
    mesh.faces.push_back({base, base + 2, base + 3});
  };
  for (const Box& b : boxes_) {
    const Eigen::Vector3d& l = b.min;
    const Eigen::Vector3d& h = b.max;
    quad({l.x(), l.y(), l.z()}, {h.x(), l.y(), l.z()}, {h.x(), h.y(), l.z()}, {l.x(), h.y(), l.z()});
    quad({l.x(), l.y(), h.z()}, {l.x(), h.y(), h.z()}, {h.x(), h.y(), h.z()}, {h.x(), l.y(), h.z()});
    quad({l.x(), l.y(), l.z()}, {l.x(), l.y(), h.z()}, {h.x(), l.y(), h.z()}, {h.x(), l.y(), l.z()});
    quad({l.x(), h.y(), l.z()}, {h.x(), h.y(), l.z()}, {h.x(), h.y(), h.z()}, {l.x(), h.y(), h.z()});
    quad({l.x(), l.y(), l.z()}, {l.x(), h.y(), l.z()}, {l.x(), h.y(), h.z()}, {l.x(), l.y(), h.z()});
    quad({h.x(), l.y(), l.z()}, {h.x(), l.y(), h.z()}, {h.x(), h.y(), h.z()}, {h.x(), h.y(), l.z()});
  }
  constexpr int kSides = 24;
  for (const Cylinder& c : cylinders_) {
    for (int k = 0; k < kSides; ++k) {
      const double a0 = 2 * M_PI * k / kSides, a1 = 2 * M_PI * (k + 1) / kSides;
      const Eigen::Vector2d p0 = c.center + c.radius * Eigen::Vector2d(std::cos(a0), std::sin(a0));
      const Eigen::Vector2d p1 = c.center + c.radius * Eigen::Vector2d(std::cos(a1), std::sin(a1));
      quad({p0.x(), p0.y(), c.z_min}, {p1.x(), p1.y(), c.z_min}, {p1.x(), p1.y(), c.z_max},
           {p0.x(), p0.y(), c.z_max});
    }
  }
  const Eigen::Vector2d lo = min_xy_, hi = max_xy_;
  quad({lo.x(), lo.y(), floor_z_}, {hi.x(), lo.y(), floor_z_}, {hi.x(), hi.y(), floor_z_},
       {lo.x(), hi.y(), floor_z_});
  quad({lo.x(), lo.y(), ceiling_z_}, {lo.x(), hi.y(), ceiling_z_}, {hi.x(), hi.y(), ceiling_z_},
       {hi.x(), lo.y(), ceiling_z_});
  return mesh;
}

absl::Status World::WriteMeshPly(const std::string& path) const {
  return io::WriteMeshPly(path, Mesh(), "tether simulated world, metres");
}

bool World::Occupied(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, double z_lo,
                     double z_hi) const {
  for (const Box& b : boxes_) {
    if (b.min.x() < hi.x() && b.max.x() > lo.x() && b.min.y() < hi.y() && b.max.y() > lo.y() &&
        b.min.z() < z_hi && b.max.z() > z_lo) {
      return true;
    }
  }
  for (const Cylinder& c : cylinders_) {
    if (c.z_min >= z_hi || c.z_max <= z_lo) continue;
    const Eigen::Vector2d nearest = c.center.cwiseMax(lo).cwiseMin(hi);
    if ((nearest - c.center).norm() < c.radius) return true;
  }
  return false;
}

double World::SurfaceDistance(const Eigen::Vector3d& p) const {
  // Floor and ceiling are planes over the floor plan; outside it, the distance to its edge.
  const Eigen::Vector2d xy = p.head<2>();
  const double outside_xy =
      (xy - xy.cwiseMax(min_xy_).cwiseMin(max_xy_)).norm();
  double best = std::hypot(outside_xy, p.z() - floor_z_);
  best = std::min(best, std::hypot(outside_xy, p.z() - ceiling_z_));
  for (const Box& b : boxes_) {
    const Eigen::Vector3d centre = 0.5 * (b.min + b.max), half = 0.5 * (b.max - b.min);
    const Eigen::Vector3d q = (p - centre).cwiseAbs() - half;
    // Outside: Euclidean distance to the box; inside: distance to the nearest face.
    const double d = q.maxCoeff() > 0 ? q.cwiseMax(0.0).norm() : -q.maxCoeff();
    best = std::min(best, d);
  }
  for (const Cylinder& c : cylinders_) {
    const double radial = std::abs((xy - c.center).norm() - c.radius);
    const double vertical = std::max({c.z_min - p.z(), p.z() - c.z_max, 0.0});
    best = std::min(best, std::hypot(radial, vertical));  // the side surface (no caps)
  }
  return best;
}

}  // namespace tether::sim
