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
//  - precision: correct ones among the loop closures the backend kept.
// One JSON line.
//
// Usage: loop_recall --graph G.g2o --report replay.json --truth groundtruth.tum
//                    [--radius 1.5] [--separation 10]

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <string>

#include <nlohmann/json.hpp>

#include "common/io/trajectory_io.h"
#include "frontend/loops/loop_closer.h"
#include "server/graph/g2o_io.h"

using namespace tether;

int main(int argc, char** argv) {
  std::string graph_path, report_path, truth_path;
  double radius_m = 1.5, separation_m = 10.0;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string arg = argv[i], value = argv[i + 1];
    if (arg == "--graph") graph_path = value;
    else if (arg == "--report") report_path = value;
    else if (arg == "--truth") truth_path = value;
    else if (arg == "--radius") radius_m = std::stod(value);
    else if (arg == "--separation") separation_m = std::stod(value);
    else {
      std::fprintf(stderr, "loop_recall: unknown argument %s\n", arg.c_str());
      return 2;
    }
  }
  if (graph_path.empty() || report_path.empty() || truth_path.empty()) {
    std::fprintf(stderr, "loop_recall: --graph, --report and --truth are required\n");
    return 2;
  }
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
  std::set<uint64_t> revisits;  // scan indices of keyframes with a true revisit
  for (auto it = node_of_scan.begin(); it != node_of_scan.end(); ++it) {
    for (auto jt = node_of_scan.begin(); jt != it; ++jt) {
      if (path[it->first] - path[jt->first] < separation_m) continue;
      if ((pose(it->first).translation - pose(jt->first).translation).norm() <= radius_m) {
        revisits.insert(it->first);
        break;
      }
    }
  }
  size_t loops = 0, kept = 0, correct = 0;
  std::set<uint64_t> recalled, recalled_any_partner;
  for (const graph::Edge& e : g2o->graph.edges) {
    if (e.kind != graph::EdgeKind::kLoop) continue;
    ++loops;
    if (rejected.count(loops::LoopEdgeId(e.from_id, e.to_id))) continue;
    ++kept;
    const uint64_t from = e.from_id & kScanBits, to = e.to_id & kScanBits;
    const Pose3 error = e.T_from_to.Inverse() * (pose(from).Inverse() * pose(to));
    const bool ok = error.translation.norm() <= 0.2 &&
                    error.rotation.angularDistance(Eigen::Quaterniond::Identity()) <= 2 * M_PI / 180;
    correct += ok ? 1 : 0;
    const bool near = (pose(from).translation - pose(to).translation).norm() <= radius_m;
    if (ok && near) recalled.insert(std::max(from, to));
    if (ok && std::abs(path[to] - path[from]) >= separation_m) recalled_any_partner.insert(std::max(from, to));
  }
  size_t recalled_revisits = 0;
  for (uint64_t r : recalled) recalled_revisits += revisits.count(r);
  size_t recalled_any = 0;
  for (uint64_t r : recalled_any_partner) recalled_any += revisits.count(r);
  nlohmann::json line = {{"bench", "loop_recall"},
                         {"keyframes", node_of_scan.size()},
                         {"true_revisits", revisits.size()},
                         {"recalled_revisits", recalled_revisits},
                         {"recall", revisits.empty() ? 1.0 : double(recalled_revisits) / revisits.size()},
                         {"recall_any_partner", revisits.empty() ? 1.0 : double(recalled_any) / revisits.size()},
                         {"loop_edges", loops},
                         {"kept", kept},
                         {"correct_kept", correct},
                         {"precision", kept ? double(correct) / kept : 1.0},
                         {"radius_m", radius_m},
                         {"separation_m", separation_m}};
  std::printf("%s\n", line.dump().c_str());
  return 0;
}
