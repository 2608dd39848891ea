// Correctness of inter-robot closures on a simulated multi-robot run: every edge of a relaxed
// graph (g2o, from `tether export --backend --format g2o`) that joins two robots is compared
// with the true relative pose of its keyframes (node id = hash24(trajectory) << 40 | scan
// index, the scan's ground truth in the world frame). One JSON line: links, correct ones
// (within 0.3 m and 3 deg), and the median error. With every robot's run folder (--run), also
// the share of each link's query scan on the other scan's surfaces under the link
// (registration::SurfaceAgreement, as place recognition verifies it: the scans downsampled as
// the 3D odometry's keyframes, not deskewed), for the correct and the wrong links apart.
// Usage: inter_robot_links --graph G.g2o --truth NAME=groundtruth.tum [--truth NAME=...]
//                          [--run NAME=RUN_DIR ...]

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "bench/scan_points.h"
#include "common/graph/g2o_io.h"
#include "common/io/scan_source.h"
#include "common/io/trajectory_io.h"
#include "frontend/engine/frontend_engine.h"
#include "frontend/loops/loop_closer.h"
#include "frontend/loops/place_recognition.h"
#include "frontend/odometry/keyframe_odometry.h"
#include "frontend/registration/registration.h"

using namespace tether;

namespace {

CLI::Validator NameIs(const std::string& what) {
  return CLI::Validator(
      [what](std::string& value) {
        return value.find('=') == std::string::npos ? "takes NAME=" + what + ", not " + value : std::string();
      },
      "NAME=" + what);
}

std::pair<std::string, std::string> SplitNameIs(const std::string& value) {
  const size_t eq = value.find('=');
  return {value.substr(0, eq), value.substr(eq + 1)};
}

// Keyframe clouds of the robots' runs, read on first use.
class Clouds {
 public:
  Clouds() : config_(odometry::DefaultConfig3d()) {}
  absl::Status Open(const std::string& name, const std::string& run) {
    auto source = io::ScanSource::Open(run, {});
    if (!source.ok()) return source.status();
    sources_[frontend::NodeIdFor(name, 0) >> 40] = std::move(*source);
    return absl::OkStatus();
  }
  bool Has(uint64_t id) const { return sources_.count(id >> 40) > 0; }
  absl::StatusOr<const registration::PreparedCloud*> Of(uint64_t id) {
    auto it = clouds_.find(id);
    if (it != clouds_.end()) return it->second.get();
    const io::ScanSource& source = *sources_.at(id >> 40);
    auto points_base = bench::ScanPointsInBase(source, id & ((uint64_t{1} << 40) - 1));
    if (!points_base.ok()) return points_base.status();
    auto cloud = std::make_unique<registration::PreparedCloud>(
        registration::VoxelDownsample(*points_base, config_.voxel_m), config_.registration.covariance_neighbors, 2,
        source.planar(), source.T_base_sensor().translation);
    return (clouds_[id] = std::move(cloud)).get();
  }
  double max_distance_m() const { return config_.registration.max_correspondence_m; }

 private:
  odometry::KeyframeConfig config_;
  std::map<uint64_t, std::unique_ptr<io::ScanSource>> sources_;
  std::map<uint64_t, std::unique_ptr<registration::PreparedCloud>> clouds_;
};

nlohmann::json Spread(std::vector<double> values) {
  if (values.empty()) return nullptr;
  std::sort(values.begin(), values.end());
  const auto at = [&](double q) { return values[static_cast<size_t>(q * static_cast<double>(values.size() - 1))]; };
  return {{"min", values.front()}, {"p10", at(0.1)}, {"median", at(0.5)}, {"p90", at(0.9)}, {"max", values.back()}};
}

}  // namespace

int main(int argc, char** argv) {
  std::string graph_path;
  std::map<uint64_t, std::pair<std::string, io::Trajectory>> robots;  // by node-id high bits
  std::vector<std::string> truth_flags;
  CLI::App app{"Inter-robot links of a relaxed multi-robot graph against the robots' ground truth"};
  app.add_option("--graph", graph_path, "relaxed graph (g2o)")->required();
  app.add_option("--truth", truth_flags, "NAME=groundtruth.tum, once per robot")->required()->take_all()->check(NameIs("FILE"));
  std::vector<std::string> run_flags;
  app.add_option("--run", run_flags, "NAME=RUN_DIR, once per robot: measure each link's surface agreement")
      ->take_all()
      ->check(NameIs("RUN_DIR"));
  tether::ParseCommandLineOrExit(app, argc, argv);
  for (const std::string& value : truth_flags) {
    const auto [name, file] = SplitNameIs(value);
    auto truth = io::LoadTrajectory(file);
    if (!truth.ok()) {
      std::fprintf(stderr, "inter_robot_links: %s\n", truth.status().ToString().c_str());
      return 1;
    }
    robots[frontend::NodeIdFor(name, 0) >> 40] = {name, std::move(*truth)};
  }
  Clouds clouds;
  for (const std::string& value : run_flags) {
    const auto [name, run] = SplitNameIs(value);
    if (absl::Status opened = clouds.Open(name, run); !opened.ok()) {
      std::fprintf(stderr, "inter_robot_links: %s: %s\n", run.c_str(), opened.ToString().c_str());
      return 1;
    }
  }
  auto g2o = graph::ReadG2oFile(graph_path);
  if (!g2o.ok()) {
    std::fprintf(stderr, "inter_robot_links: %s\n", g2o.status().ToString().c_str());
    return 1;
  }
  constexpr uint64_t kScanBits = (uint64_t{1} << 40) - 1;
  const auto truth_of = [&](uint64_t id, Pose3* T) {
    auto it = robots.find(id >> 40);
    if (it == robots.end() || (id & kScanBits) >= it->second.second.size()) return false;
    *T = it->second.second[id & kScanBits].T_world_body;
    return true;
  };
  std::vector<double> errors, agreement_correct, agreement_wrong;
  size_t correct = 0;
  for (const graph::Edge& e : g2o->graph.edges) {
    if ((e.from_id >> 40) == (e.to_id >> 40)) continue;
    Pose3 a, b;
    if (!truth_of(e.from_id, &a) || !truth_of(e.to_id, &b)) continue;
    const Pose3 error = (a.Inverse() * b).Inverse() * e.T_from_to;
    const double t = error.translation.norm();
    const double r = error.rotation.angularDistance(Eigen::Quaterniond::Identity()) * 180.0 / M_PI;
    errors.push_back(t);
    const bool is_correct = t <= 0.3 && r <= 3.0;
    correct += is_correct ? 1 : 0;
    if (!clouds.Has(e.from_id) || !clouds.Has(e.to_id)) continue;
    // The edge runs from the candidate (the registration's target) to the query (its source).
    auto target = clouds.Of(e.from_id);
    auto source = target.ok() ? clouds.Of(e.to_id) : target;
    if (!source.ok()) {
      std::fprintf(stderr, "inter_robot_links: %s\n", source.status().ToString().c_str());
      return 1;
    }
    (is_correct ? agreement_correct : agreement_wrong)
        .push_back(registration::SurfaceAgreement(**source, **target, e.T_from_to, loops::LoopClosureConfig{}.surface_tolerance_m,
                                                  clouds.max_distance_m()));
  }
  std::sort(errors.begin(), errors.end());
  nlohmann::json line = {{"bench", "inter_robot_links"},
                         {"links", errors.size()},
                         {"correct", correct},
                         {"median_error_m", errors.empty() ? 0.0 : errors[errors.size() / 2]}};
  if (!run_flags.empty()) {
    const double bar = loops::PlaceRecognitionConfig{}.min_surface_agreement;
    line["surface_agreement_bar"] = bar;
    line["surface_agreement_correct"] = Spread(agreement_correct);
    line["surface_agreement_wrong"] = Spread(agreement_wrong);
    line["correct_below_bar"] = std::count_if(agreement_correct.begin(), agreement_correct.end(), [&](double v) { return v < bar; });
    line["wrong_at_or_above_bar"] = std::count_if(agreement_wrong.begin(), agreement_wrong.end(), [&](double v) { return v >= bar; });
  }
  std::printf("%s\n", line.dump().c_str());
  return 0;
}
