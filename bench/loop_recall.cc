// Precision and recall of loop closing on a simulated run, from what `tether replay` wrote:
// the relaxed keyframe graph (--graph-out), its report (--report: the loop edges the backend
// rejected) and the run's ground truth. Node ids carry the scan index in their low 40 bits.
//  - a true revisit: a keyframe with an earlier keyframe within --radius metres in truth and
//    at least --separation metres of true path before it;
//  - recall: true revisits that got at least one correct loop closure (kept by the backend,
//    within 0.2 m and 2 deg of the true relative pose) to a keyframe within the radius;
//  - recall_any_partner: the same with the correct loop closure's partner anywhere at least
//    --separation metres of true path back (a revisit closed to a keyframe 3 m off in the
//    same room is closed too; E lets the loop closer pair keyframes up to 5 m apart);
//  - precision: correct ones among the loop closures the backend kept ("wrong_kept" lists the
//    others: scan indices, errors and the closure's stated sigmas);
//  - precision_as_stated: kept loop closures whose error lies within what they state: within
//    the bar along every direction their stated sigma there is below it, and within 3 sigma
//    along the rest. A degenerate registration leaves the guess along its unobserved direction
//    with the search radius as sigma; the whole-pose bar counts that guess's drift against it
//    (recall counts closures within the whole-pose bar only);
//  - missed_revisits: the scan indices of the true revisits without a correct closure to any
//    partner.
// With --run (the robot folder `tether simulate` wrote: meta.json, scans/), a true revisit
// must also be one the sensor could verify: the two keyframes' scans, placed by their true
// relative pose, share --min-overlap of the query scan (points within --overlap-distance of
// the earlier scan's; by default the loop closer's verification bar for the run's sensor, 0.6
// planar and 0.65 in 3D, and 0.5 m, the keyframe registration's correspondence distance). The
// raw scans' overlap runs above the registered one over 5 cm voxels, so the count errs towards
// more revisits. Passing the other way along a corridor with a 270-degree laser leaves about
// half of the view in common, which no registration checks to that bar.
// "true_revisits_by_position" keeps the count without the check.
// One JSON line.
//
// Usage: loop_recall --graph G.g2o --report replay.json --truth groundtruth.tum
//                    [--radius 1.5] [--separation 10]
//                    [--run ROBOT_DIR [--min-overlap BAR] [--overlap-distance 0.5]]

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <unordered_map>
#include <vector>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "bench/scan_points.h"
#include "common/graph/g2o_io.h"
#include "common/io/scan_source.h"
#include "common/io/trajectory_io.h"
#include "frontend/loops/loop_closer.h"
#include "frontend/registration/point_index.h"

using namespace tether;

namespace {

// The scans of a simulated robot folder in the base frame, each with a nearest-neighbour
// index, read on demand.
class RunScans {
 public:
  struct Scan {
    std::vector<Eigen::Vector3d> points;
    std::unique_ptr<registration::PointIndex> index;
  };
  explicit RunScans(std::unique_ptr<io::ScanSource> source) : source_(std::move(source)) {}
  const Scan* Get(uint64_t k) {
    auto it = cache_.find(k);
    if (it != cache_.end()) return &it->second;
    if (k >= source_->size()) return nullptr;
    auto points = bench::ScanPointsInBase(*source_, k);
    if (!points.ok()) return nullptr;
    Scan out;
    out.points = std::move(*points);
    out.index = std::make_unique<registration::PointIndex>(out.points);
    return &cache_.emplace(k, std::move(out)).first->second;
  }

 private:
  std::unique_ptr<io::ScanSource> source_;
  std::unordered_map<uint64_t, Scan> cache_;
};

// Fraction of `query`'s points that lie, placed by T_earlier_query, within `distance` of one
// of `earlier`'s.
double TrueOverlap(const RunScans::Scan& query, const RunScans::Scan& earlier, const Pose3& T_earlier_query,
                   double distance) {
  if (query.points.empty() || earlier.points.empty()) return 0.0;
  size_t seen = 0;
  for (const Eigen::Vector3d& q : query.points) {
    size_t nearest = 0;
    double squared = 0.0;
    if (earlier.index->Nearest(T_earlier_query * q, &nearest, &squared) && squared <= distance * distance) ++seen;
  }
  return static_cast<double>(seen) / static_cast<double>(query.points.size());
}

// Stated sigmas (principal axes of the covariance) and the error's verdict against them for
// one block of a closure's error (translation in metres, or rotation in radians).
struct BlockVerdict {
  Eigen::Vector3d sigma = Eigen::Vector3d::Zero();
  bool within = true;
};

// Within the bar along the principal axes whose sigma is at most the bar (the norm of the
// error's part there), and within 3 sigma along each of the others.
BlockVerdict JudgeBlock(const Eigen::Vector3d& error, const Eigen::Matrix3d& covariance, double bar) {
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(covariance);
  BlockVerdict v;
  double tight_squared = 0.0;
  for (int k = 0; k < 3; ++k) {
    v.sigma[k] = std::sqrt(std::max(0.0, eig.eigenvalues()[k]));
    const double along = eig.eigenvectors().col(k).dot(error);
    if (v.sigma[k] <= bar) {
      tight_squared += along * along;
    } else if (std::abs(along) > 3 * v.sigma[k]) {
      v.within = false;
    }
  }
  if (tight_squared > bar * bar) v.within = false;
  return v;
}

// A closure's stated covariance of the right perturbation [t; theta] of T_from_to. Stored
// 3D information is g2o's, of [t; q_vec] with q_vec = theta / 2; a planar one is (x, y, yaw)
// (the rest of the pose it does not state: zero).
Matrix6d StatedCovariance(const graph::Edge& e) {
  if (e.planar) {
    const Eigen::Matrix3d planar = e.information.inverse();
    const int index[3] = {0, 1, 5};
    Matrix6d covariance = Matrix6d::Zero();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) covariance(index[r], index[c]) = planar(r, c);
    }
    return covariance;
  }
  // [t; theta] = D^-1 [t; q_vec] with D = diag(1, 1, 1, 1/2, 1/2, 1/2): Sigma = D^-1 Sigma_g2o D^-1.
  Vector6d theta_from_g2o;
  theta_from_g2o << 1, 1, 1, 2, 2, 2;
  const Matrix6d g2o_covariance = Matrix6d(e.information).inverse();
  return theta_from_g2o.asDiagonal() * g2o_covariance * theta_from_g2o.asDiagonal();
}

}  // namespace

int main(int argc, char** argv) {
  std::string graph_path, report_path, truth_path, run_dir;
  double radius_m = 1.5, separation_m = 10.0, overlap_distance_m = 0.5;
  std::optional<double> min_overlap;  // default: the loop closer's bar for the run's sensor
  double min_overlap_flag = 0.0;
  CLI::App app{"Loop-closure precision and recall of a replayed simulated run against its ground truth"};
  app.add_option("--graph", graph_path, "relaxed keyframe graph (tether replay --graph-out)")->required();
  app.add_option("--report", report_path, "the replay's report (tether replay --report)")->required();
  app.add_option("--truth", truth_path, "the run's groundtruth.tum")->required();
  app.add_option("--radius", radius_m, "a revisit's partner within this distance in truth (m)")
      ->check(CLI::PositiveNumber);
  app.add_option("--separation", separation_m, "and this much true path back (m)")->check(CLI::NonNegativeNumber);
  app.add_option("--run", run_dir, "the robot folder: count only revisits the sensor could verify");
  CLI::Option* min_overlap_option =
      app.add_option("--min-overlap", min_overlap_flag, "verifiable: this share of the query scan (default: the loop closer's bar)")
          ->check(CLI::Range(0.0, 1.0));
  app.add_option("--overlap-distance", overlap_distance_m, "within this distance of the earlier scan (m)")
      ->check(CLI::PositiveNumber);
  tether::ParseCommandLineOrExit(app, argc, argv);
  if (min_overlap_option->count() > 0) min_overlap = min_overlap_flag;
  graph::G2oReadOptions keep;
  keep.information_policy = graph::InformationPolicy::kKeep;
  auto g2o = graph::ReadG2oFile(graph_path, keep);
  auto truth = io::LoadTrajectory(truth_path);
  std::ifstream report_file(report_path);
  if (!g2o.ok() || !truth.ok() || !report_file) {
    std::fprintf(stderr, "loop_recall: cannot read the inputs\n");
    return 1;
  }
  const nlohmann::json report = nlohmann::json::parse(report_file);
  std::set<uint64_t> rejected;
  for (const auto& id : report.value("rejected_edge_ids", nlohmann::json::array())) {
    rejected.insert(id.get<uint64_t>());
  }
  constexpr uint64_t kScanBits = (uint64_t{1} << 40) - 1;
  // Keyframes in scan order, with their true pose and true path length.
  std::map<uint64_t, uint64_t> node_of_scan;
  for (const graph::Node& n : g2o->graph.nodes) node_of_scan[n.id & kScanBits] = n.id;
  std::vector<double> path(truth->size(), 0.0);
  for (size_t k = 1; k < truth->size(); ++k) {
    path[k] = path[k - 1] + ((*truth)[k].T_world_body.translation -
                             (*truth)[k - 1].T_world_body.translation).norm();
  }
  const auto pose = [&](uint64_t scan) { return (*truth)[scan].T_world_body; };
  std::optional<RunScans> scans;
  if (!run_dir.empty()) {
    io::ScanSourceOptions source_options;
    source_options.use_wheel_odometry = false;
    auto opened = io::ScanSource::Open(run_dir, source_options);
    if (!opened.ok()) {
      std::fprintf(stderr, "loop_recall: %s\n", std::string(opened.status().message()).c_str());
      return 1;
    }
    const loops::LoopClosureConfig defaults;
    if (!min_overlap) {
      min_overlap = (*opened)->planar() ? defaults.min_verified_overlap : defaults.min_verified_overlap_3d;
    }
    scans.emplace(std::move(*opened));
  }
  std::set<uint64_t> revisits;  // scan indices of keyframes with a true revisit
  size_t revisits_by_position = 0;
  for (auto it = node_of_scan.begin(); it != node_of_scan.end(); ++it) {
    bool by_position = false, verifiable = false;
    for (auto jt = node_of_scan.begin(); jt != it && !verifiable; ++jt) {
      if (path[it->first] - path[jt->first] < separation_m) continue;
      if ((pose(it->first).translation - pose(jt->first).translation).norm() > radius_m) continue;
      by_position = true;
      if (!scans) {
        verifiable = true;
        break;
      }
      const RunScans::Scan* query = scans->Get(it->first);
      const RunScans::Scan* earlier = scans->Get(jt->first);
      if (!query || !earlier) {
        std::fprintf(stderr, "loop_recall: cannot read the scans of keyframes %llu and %llu in %s\n",
                     static_cast<unsigned long long>(it->first), static_cast<unsigned long long>(jt->first),
                     run_dir.c_str());
        return 1;
      }
      const Pose3 T_earlier_query = pose(jt->first).Inverse() * pose(it->first);
      verifiable = TrueOverlap(*query, *earlier, T_earlier_query, overlap_distance_m) >= *min_overlap;
    }
    revisits_by_position += by_position ? 1 : 0;
    if (verifiable) revisits.insert(it->first);
  }
  constexpr double kBarM = 0.2, kBarRad = 2 * M_PI / 180;
  size_t loops = 0, kept = 0, correct = 0, correct_as_stated = 0;
  std::set<uint64_t> recalled, recalled_any_partner;
  nlohmann::json wrong_kept = nlohmann::json::array();  // the kept loop closures beyond the bar
  for (const graph::Edge& e : g2o->graph.edges) {
    if (e.kind != graph::EdgeKind::kLoop) continue;
    ++loops;
    if (rejected.count(loops::LoopEdgeId(e.from_id, e.to_id))) continue;
    ++kept;
    const uint64_t from = e.from_id & kScanBits, to = e.to_id & kScanBits;
    const Pose3 error = e.T_from_to.Inverse() * (pose(from).Inverse() * pose(to));
    const double rotation_error = error.rotation.angularDistance(Eigen::Quaterniond::Identity());
    const bool ok = error.translation.norm() <= kBarM && rotation_error <= kBarRad;
    const Matrix6d covariance = StatedCovariance(e);
    const Eigen::AngleAxisd rotation_axis_angle(error.rotation);
    const BlockVerdict translation =
        JudgeBlock(error.translation, covariance.topLeftCorner<3, 3>(), kBarM);
    const BlockVerdict rotation =
        JudgeBlock(rotation_axis_angle.angle() * rotation_axis_angle.axis(), covariance.bottomRightCorner<3, 3>(), kBarRad);
    const bool as_stated = ok || (translation.within && rotation.within);
    correct += ok ? 1 : 0;
    correct_as_stated += as_stated ? 1 : 0;
    if (!ok) {
      wrong_kept.push_back({{"from_scan", from},
                            {"to_scan", to},
                            {"translation_error_m", error.translation.norm()},
                            {"rotation_error_deg", rotation_error * 180 / M_PI},
                            {"stated_sigma_m", {translation.sigma[0], translation.sigma[1], translation.sigma[2]}},
                            {"stated_sigma_deg",
                             {rotation.sigma[0] * 180 / M_PI, rotation.sigma[1] * 180 / M_PI,
                              rotation.sigma[2] * 180 / M_PI}},
                            {"within_what_it_states", as_stated}});
    }
    const bool near = (pose(from).translation - pose(to).translation).norm() <= radius_m;
    if (ok && near) recalled.insert(std::max(from, to));
    if (ok && std::abs(path[to] - path[from]) >= separation_m) recalled_any_partner.insert(std::max(from, to));
  }
  size_t recalled_revisits = 0;
  for (uint64_t r : recalled) recalled_revisits += revisits.count(r);
  size_t recalled_any = 0;
  for (uint64_t r : recalled_any_partner) recalled_any += revisits.count(r);
  std::vector<uint64_t> missed;  // scan indices of the revisits no correct closure reached
  for (uint64_t r : revisits) {
    if (!recalled_any_partner.count(r)) missed.push_back(r);
  }
  nlohmann::json line = {{"bench", "loop_recall"},
                         {"keyframes", node_of_scan.size()},
                         {"true_revisits", revisits.size()},
                         {"true_revisits_by_position", revisits_by_position},
                         {"verifiable_by_scans", scans.has_value()},
                         {"min_overlap", min_overlap.value_or(0.0)},
                         {"recalled_revisits", recalled_revisits},
                         {"recall", revisits.empty() ? 1.0 : double(recalled_revisits) / revisits.size()},
                         {"recall_any_partner", revisits.empty() ? 1.0 : double(recalled_any) / revisits.size()},
                         {"loop_edges", loops},
                         {"kept", kept},
                         {"correct_kept", correct},
                         {"wrong_kept", wrong_kept},
                         {"precision", kept ? double(correct) / kept : 1.0},
                         {"correct_as_stated", correct_as_stated},
                         {"precision_as_stated", kept ? double(correct_as_stated) / kept : 1.0},
                         {"radius_m", radius_m},
                         {"separation_m", separation_m},
                         {"missed_revisits", missed}};
  std::printf("%s\n", line.dump().c_str());
  return 0;
}
