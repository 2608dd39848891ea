#include "common/graph/synthetic_graph.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>

namespace tether::graph {
namespace {

// Exponential map of a rotation vector.
Eigen::Quaterniond ExpRotation(const Eigen::Vector3d& w) {
  const double angle = w.norm();
  if (angle < 1e-12) return Eigen::Quaterniond::Identity();
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle, w / angle));
}

class Noise {
 public:
  Noise(uint64_t seed, double sigma_t, double sigma_r)
      : rng_(seed), sigma_t_(sigma_t), sigma_r_(sigma_r) {}

  Pose3 Perturb3(const Pose3& T) {
    Eigen::Vector3d dt, dr;
    for (int i = 0; i < 3; ++i) dt[i] = sigma_t_ * normal_(rng_);
    for (int i = 0; i < 3; ++i) dr[i] = sigma_r_ * normal_(rng_);
    return Pose3{(T.rotation * ExpRotation(dr)).normalized(), T.translation + dt};
  }
  Pose3 Perturb2(const Pose3& T) {
    const Eigen::Vector3d xyt = PlanarFromPose(T);
    return PoseFromPlanar(xyt[0] + sigma_t_ * normal_(rng_), xyt[1] + sigma_t_ * normal_(rng_),
                          xyt[2] + sigma_r_ * normal_(rng_));
  }
  std::mt19937_64& rng() { return rng_; }

 private:
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  double sigma_t_, sigma_r_;
};

Eigen::MatrixXd Information3(double sigma_t, double sigma_r) {
  Eigen::MatrixXd info = Eigen::MatrixXd::Zero(6, 6);
  // g2o's rotation error is vec(q) ~ theta / 2, so its variance is sigma_r^2 / 4.
  info.diagonal() << Eigen::Vector3d::Constant(1.0 / (sigma_t * sigma_t)),
      Eigen::Vector3d::Constant(4.0 / (sigma_r * sigma_r));
  return info;
}

Eigen::MatrixXd Information2(double sigma_t, double sigma_r) {
  Eigen::MatrixXd info = Eigen::MatrixXd::Zero(3, 3);
  info.diagonal() << 1.0 / (sigma_t * sigma_t), 1.0 / (sigma_t * sigma_t),
      1.0 / (sigma_r * sigma_r);
  return info;
}

void AddEdge(SyntheticGraph* out, Noise* noise, uint64_t from, uint64_t to, bool planar,
             const Eigen::MatrixXd& information) {
  const Pose3& a = out->truth.nodes[from].T_map_node;
  const Pose3& b = out->truth.nodes[to].T_map_node;
  Edge e;
  e.id = out->graph.edges.size();
  e.from_id = from;
  e.to_id = to;
  e.kind = to == from + 1 ? EdgeKind::kOdometry : EdgeKind::kLoop;
  e.planar = planar;
  e.information = information;
  e.T_from_to = a.Inverse() * b;
  out->truth.edges.push_back(e);
  e.T_from_to = planar ? noise->Perturb2(e.T_from_to) : noise->Perturb3(e.T_from_to);
  out->graph.edges.push_back(std::move(e));
}

// Initial guess: compose the noisy odometry chain from the first node.
void ComposeOdometry(SyntheticGraph* out) {
  out->graph.nodes[0].T_map_node = out->truth.nodes[0].T_map_node;
  for (const Edge& e : out->graph.edges) {
    if (e.kind != EdgeKind::kOdometry) continue;
    Pose3 T = out->graph.nodes[e.from_id].T_map_node * e.T_from_to;
    if (e.planar) {
      const Eigen::Vector3d xyt = PlanarFromPose(T);
      T = PoseFromPlanar(xyt[0], xyt[1], xyt[2]);
    }
    out->graph.nodes[e.to_id].T_map_node = T;
  }
}

void AddNodes(SyntheticGraph* out, const std::vector<Pose3>& truth, bool planar) {
  for (size_t i = 0; i < truth.size(); ++i) {
    Node n;
    n.id = i;
    n.trajectory = "synthetic";
    n.stamp_ns = static_cast<int64_t>(i) * 100'000'000;  // 10 Hz
    n.planar = planar;
    n.T_map_node = truth[i];
    out->truth.AddNode(n);
    out->graph.AddNode(n);
  }
}

SyntheticGraph Sphere(const SyntheticGraphOptions& o) {
  SyntheticGraph out;
  Noise noise(o.seed, o.translation_sigma_m, o.rotation_sigma_rad);
  const int per_ring = std::max(8, static_cast<int>(std::sqrt(o.nodes * 2.0)));
  const double radius = per_ring / (2.0 * M_PI);  // ~1 m between neighbours on the equator
  const int rings = (o.nodes + per_ring - 1) / per_ring;
  std::vector<Pose3> truth;
  for (int i = 0; i < o.nodes; ++i) {
    const int ring = i / per_ring;
    const double azimuth = 2.0 * M_PI * (i % per_ring) / per_ring;
    const double polar = M_PI * (ring + 1) / (rings + 1);  // avoid the poles
    // Heading along the ring: x axis tangent, z axis outward normal.
    const Eigen::Matrix3d R = (Eigen::AngleAxisd(azimuth, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(polar, Eigen::Vector3d::UnitY()))
                                  .toRotationMatrix();
    const Eigen::Vector3d p = radius * R.col(2);
    truth.push_back(Pose3{Eigen::Quaterniond(R).normalized(), p});
  }
  AddNodes(&out, truth, /*planar=*/false);
  const Eigen::MatrixXd info = Information3(o.translation_sigma_m, o.rotation_sigma_rad);
  for (int i = 1; i < o.nodes; ++i) AddEdge(&out, &noise, i - 1, i, false, info);
  for (int i = per_ring; i < o.nodes; ++i) AddEdge(&out, &noise, i - per_ring, i, false, info);
  ComposeOdometry(&out);
  return out;
}

SyntheticGraph Manhattan(const SyntheticGraphOptions& o) {
  SyntheticGraph out;
  Noise noise(o.seed, o.translation_sigma_m, o.rotation_sigma_rad);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const int half_extent = std::max(3, static_cast<int>(std::sqrt(o.nodes) / 2));
  std::vector<Pose3> truth;
  int x = 0, y = 0, heading = 0;  // heading in quarter turns
  for (int i = 0; i < o.nodes; ++i) {
    truth.push_back(PoseFromPlanar(x, y, heading * M_PI / 2.0));
    // Turn left or right now and then, and always before leaving the block.
    const double u = uniform(noise.rng());
    if (u < 0.15) heading = (heading + 1) % 4;
    else if (u < 0.30) heading = (heading + 3) % 4;
    for (int attempt = 0; attempt < 4; ++attempt) {
      const int nx = x + (heading == 0) - (heading == 2);
      const int ny = y + (heading == 1) - (heading == 3);
      if (std::abs(nx) <= half_extent && std::abs(ny) <= half_extent) break;
      heading = (heading + 1) % 4;
    }
    x += (heading == 0) - (heading == 2);
    y += (heading == 1) - (heading == 3);
  }
  AddNodes(&out, truth, /*planar=*/true);
  const Eigen::MatrixXd info = Information2(o.translation_sigma_m, o.rotation_sigma_rad);
  for (int i = 1; i < o.nodes; ++i) AddEdge(&out, &noise, i - 1, i, true, info);
  std::map<std::pair<int, int>, std::vector<int>> visits;
  for (int i = 0; i < o.nodes; ++i) {
    const Eigen::Vector3d& p = truth[i].translation;
    auto& earlier = visits[{static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y()))}];
    if (!earlier.empty() && earlier.back() < i - 2 && uniform(noise.rng()) < o.loop_probability) {
      AddEdge(&out, &noise, earlier.back(), i, true, info);
    }
    earlier.push_back(i);
  }
  ComposeOdometry(&out);
  return out;
}

}  // namespace

SyntheticGraph MakeSyntheticGraph(const SyntheticGraphOptions& options) {
  return options.shape == SyntheticGraphOptions::Shape::kSphere ? Sphere(options)
                                                                : Manhattan(options);
}

std::vector<uint64_t> AddFalseLoopClosures(PoseGraph* graph, size_t count, uint64_t seed,
                                           uint64_t first_id) {
  std::vector<uint64_t> ids;
  if (graph->nodes.size() < 3 || graph->edges.empty()) return ids;
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<size_t> node(0, graph->nodes.size() - 1);
  std::uniform_int_distribution<size_t> edge(0, graph->edges.size() - 1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const size_t real_edges = graph->edges.size();
  while (ids.size() < count) {
    const size_t a = node(rng), b = node(rng);
    if (a + 2 > b && b + 2 > a) continue;
    const Node& from = graph->nodes[a];
    const Node& to = graph->nodes[b];
    const bool planar = from.planar && to.planar;
    const Edge& like = graph->edges[edge(rng) % real_edges];
    if (like.planar != planar || like.kind == EdgeKind::kPrior) continue;
    Edge e;
    e.id = first_id + ids.size();
    e.from_id = from.id;
    e.to_id = to.id;
    e.kind = EdgeKind::kLoop;
    e.planar = planar;
    if (planar) {
      e.T_from_to = PoseFromPlanar(5 * u(rng), 5 * u(rng), M_PI * u(rng));
    } else {
      const Eigen::Quaterniond q =
          Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized();
      e.T_from_to = Pose3{q, Eigen::Vector3d(5 * u(rng), 5 * u(rng), 5 * u(rng))};
    }
    e.information = like.information;
    ids.push_back(e.id);
    graph->edges.push_back(std::move(e));
  }
  return ids;
}

std::vector<uint64_t> SplitIntoTwoRobots(PoseGraph* graph, const Pose3& T_offset,
                                         const std::string& first, const std::string& second) {
  std::vector<uint64_t> ids;
  for (const Node& n : graph->nodes) ids.push_back(n.id);
  std::sort(ids.begin(), ids.end());
  if (ids.empty()) return {};
  const uint64_t split = ids[ids.size() / 2];  // the second robot's first node
  for (Node& n : graph->nodes) {
    const bool later = n.id >= split;
    n.trajectory = later ? second : first;
    if (later) n.T_map_node = T_offset * n.T_map_node;
  }
  std::vector<uint64_t> inter;
  std::vector<Edge> kept;
  for (Edge& e : graph->edges) {
    const bool crosses = (e.from_id >= split) != (e.to_id >= split);
    if (crosses && e.kind == EdgeKind::kOdometry) continue;
    if (crosses && e.kind == EdgeKind::kLoop) {
      e.kind = EdgeKind::kInterRobot;
      inter.push_back(e.id);
    }
    kept.push_back(std::move(e));
  }
  graph->edges = std::move(kept);
  return inter;
}

}  // namespace tether::graph
