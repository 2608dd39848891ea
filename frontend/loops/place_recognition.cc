#include "frontend/loops/place_recognition.h"

#include <algorithm>
#include <cmath>

namespace tether::loops {

ScanContext MakeScanContext(const std::vector<Eigen::Vector3d>& points_base, bool planar,
                            const PlaceRecognitionConfig& config) {
  ScanContext sc;
  sc.planar = planar;
  const int rings = std::max(1, config.rings), sectors = std::max(1, config.sectors);
  // Heights above the band's floor; 0 marks an empty bin.
  sc.bins = Eigen::MatrixXf::Zero(rings, sectors);
  for (const auto& p : points_base) {
    if (!planar && (p.z() < config.min_height_m || p.z() > config.max_height_m)) continue;
    const double r = p.head<2>().norm();
    if (r <= 1e-6 || r >= config.max_radius_m) continue;
    const int ring = std::min(rings - 1, static_cast<int>(r / config.max_radius_m * rings));
    double angle = std::atan2(p.y(), p.x());  // (-pi, pi]
    if (angle < 0) angle += 2 * M_PI;
    const int sector = std::min(sectors - 1, static_cast<int>(angle / (2 * M_PI) * sectors));
    const float value = planar ? 1.0f : static_cast<float>(p.z() - config.min_height_m + 1e-3);
    sc.bins(ring, sector) = std::max(sc.bins(ring, sector), value);
  }
  sc.ring_key.resize(rings);
  for (int r = 0; r < rings; ++r) {
    sc.ring_key[r] = static_cast<float>((sc.bins.row(r).array() > 0).count()) / sectors;
  }
  return sc;
}

ScanContextMatch CompareScanContexts(const ScanContext& a, const ScanContext& b) {
  ScanContextMatch best;
  const int sectors = static_cast<int>(a.bins.cols());
  if (a.bins.rows() != b.bins.rows() || b.bins.cols() != sectors) return best;
  for (int shift = 0; shift < sectors; ++shift) {
    // Column j of a against column (j + shift) of b: b's frame turned by shift sectors.
    double sum = 0.0;
    int counted = 0;
    for (int j = 0; j < sectors; ++j) {
      const auto ca = a.bins.col(j);
      const auto cb = b.bins.col((j + shift) % sectors);
      const double na = ca.norm(), nb = cb.norm();
      if (na == 0.0 || nb == 0.0) continue;
      sum += 1.0 - ca.dot(cb) / (na * nb);
      ++counted;
    }
    if (counted == 0) continue;
    const double distance = sum / counted;
    if (distance < best.distance) {
      best.distance = distance;
      // A point at angle t in a's frame sits at t + shift * step in b's: b's frame is turned
      // by -shift * step relative to a's, i.e. the yaw of b in a is -shift * step.
      best.yaw_rad = -2 * M_PI * shift / sectors;
    }
  }
  // Into (-pi, pi].
  best.yaw_rad = std::atan2(std::sin(best.yaw_rad), std::cos(best.yaw_rad));
  return best;
}

void PlaceIndex::Add(uint64_t node_id, const std::string& trajectory, ScanContext descriptor) {
  if (index_of_.count(node_id)) return;
  index_of_[node_id] = entries_.size();
  entries_.push_back({node_id, trajectory, std::move(descriptor)});
}

std::vector<PlaceMatch> PlaceIndex::Query(const ScanContext& descriptor, const std::string& trajectory,
                                          const std::unordered_set<uint64_t>& own_admitted) const {
  // Ranked by ring key in two pools, the other trajectories' keyframes and the query's own,
  // each keeping its best: a robot's own revisits must not crowd out the others.
  std::vector<std::pair<double, size_t>> others, own;
  for (size_t i = 0; i < entries_.size(); ++i) {
    if (entries_[i].descriptor.planar != descriptor.planar) continue;
    const bool same = entries_[i].trajectory == trajectory;
    if (same && own_admitted.count(entries_[i].node_id) == 0) continue;
    (same ? own : others).emplace_back((entries_[i].descriptor.ring_key - descriptor.ring_key).norm(), i);
  }
  const size_t budget = static_cast<size_t>(std::max(1, config_.ring_key_candidates));
  std::vector<PlaceMatch> out;
  for (std::vector<std::pair<double, size_t>>* pool : {&others, &own}) {
    const size_t keep = std::min(pool->size(), budget);
    std::partial_sort(pool->begin(), pool->begin() + static_cast<std::ptrdiff_t>(keep), pool->end());
    for (size_t k = 0; k < keep; ++k) {
      const Entry& e = entries_[(*pool)[k].second];
      // The candidate as a, the query as b: the yaw of the query's frame in the candidate's.
      const ScanContextMatch m = CompareScanContexts(e.descriptor, descriptor);
      if (m.distance <= config_.max_distance) out.push_back({e.node_id, e.trajectory, m.distance, m.yaw_rad});
    }
  }
  std::sort(out.begin(), out.end(), [](const PlaceMatch& a, const PlaceMatch& b) { return a.distance < b.distance; });
  return out;
}

}  // namespace tether::loops
