// `tether eval`: accuracy of an estimated trajectory against ground truth and/or relations.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>
#include <sstream>

#include <nlohmann/json.hpp>

#include "absl/strings/str_format.h"

#include "cli/commands.h"
#include "common/eval/plot_png.h"
#include "common/eval/trajectory_metrics.h"
#include "common/graph/g2o_io.h"

namespace tether::cli {
namespace {

struct EvalArgs {
  std::string estimate, estimate_format = "auto", estimate_times;
  std::string truth, truth_format = "auto", truth_times;
  std::string relations;
  bool planar = false;
  bool with_scale = false;
  double tolerance_s = 0.02;
  double relations_tolerance_s = 0.1;
  double relations_max_interval_s = 0.0;  // 0: every relation
  std::vector<double> segments_m = {100, 200, 300, 400, 500, 600, 700, 800};
  std::string plot, json;
  std::string loops;  // g2o graph whose loop edges the plot draws
};

io::TrajectoryFormat ParseFormat(const std::string& f) {
  return f == "tum" ? io::TrajectoryFormat::kTum
         : f == "kitti" ? io::TrajectoryFormat::kKitti
         : f == "carmen" ? io::TrajectoryFormat::kCarmen
                         : io::TrajectoryFormat::kAuto;
}

nlohmann::json ToJson(const eval::Statistics& s) {
  return {{"rmse", s.rmse}, {"mean", s.mean}, {"median", s.median},
          {"std", s.std_dev}, {"max", s.max}, {"count", s.count}};
}

void PrintRow(const char* name, const eval::Statistics& s, const char* unit) {
  std::printf("  %-26s rmse %10.4f  mean %10.4f  median %10.4f  std %10.4f  max %10.4f %s\n",
              name, s.rmse, s.mean, s.median, s.std_dev, s.max, unit);
}

std::vector<Eigen::Vector2d> TopView(const io::Trajectory& t, const Pose3& T = Pose3::Identity(),
                                     double scale = 1.0) {
  std::vector<Eigen::Vector2d> points;
  for (const auto& p : t) {
    const Eigen::Vector3d q = scale * (T.rotation * p.T_world_body.translation) + T.translation;
    points.emplace_back(q.x(), q.y());
  }
  return points;
}

// Where the estimate sits in the truth's frame (for drawing the graph's edges with it).
struct Alignment {
  Pose3 T_truth_estimate;
  double scale = 1.0;
};

// ATE and KITTI RPE against --truth: printed, into the report, the plot's two layers.
absl::StatusOr<Alignment> EvaluateAgainstTruth(const EvalArgs& args, const io::Trajectory& estimate,
                                               nlohmann::json* report_out, std::vector<eval::PlotLayer>* layers) {
  nlohmann::json& report = *report_out;
  auto truth =
      io::LoadTrajectory(args.truth, ParseFormat(args.truth_format), args.truth_times);
  if (!truth.ok()) return truth.status();
  if (const size_t repeated = eval::KeepFirstPoseAtEachStamp(&*truth); repeated > 0) {
    std::printf("ground truth %s: %zu poses repeat an earlier stamp; the first at each stamp is used\n",
                args.truth.c_str(), repeated);
  }
  const eval::Association association =
      eval::AssociateByStamp(estimate, *truth, args.tolerance_s);
  eval::AlignOptions align{args.planar, args.with_scale};
  auto ate = eval::ComputeAte(estimate, *truth, association, align);
  if (!ate.ok()) return ate.status();
  const eval::RpeResult rpe =
      eval::ComputeKittiRpe(estimate, *truth, association, args.segments_m);
  std::printf("ground truth %s: %zu poses; %zu estimate poses matched within %.3f s, %zu not\n",
              args.truth.c_str(), truth->size(), ate->matched, args.tolerance_s,
              ate->unmatched);
  std::printf("ATE after %s alignment%s:\n", args.planar ? "SE(2)" : "SE(3)",
              args.with_scale ? " with scale" : "");
  PrintRow("translation", ate->translation_m, "m");
  PrintRow("rotation", ate->rotation_deg, "deg");
  if (rpe.segments > 0) {
    std::printf("RPE (KITTI): %.4f %% translation, %.4f deg/100 m rotation over %zu segments\n",
                rpe.translation_percent, rpe.rotation_deg_per_100m, rpe.segments);
  } else {
    std::printf("RPE (KITTI): no segment fits the trajectory (use --segments)\n");
  }
  nlohmann::json by_length = nlohmann::json::array();
  for (const auto& seg : rpe.by_length) {
    by_length.push_back({{"length_m", seg.length_m}, {"count", seg.count},
                         {"translation_percent", seg.translation_percent},
                         {"rotation_deg_per_100m", seg.rotation_deg_per_100m}});
  }
  report["truth"] = args.truth;
  report["ate"] = {{"alignment", args.planar ? "se2" : "se3"},
                   {"with_scale", args.with_scale},
                   {"scale", ate->scale},
                   {"matched", ate->matched},
                   {"unmatched", ate->unmatched},
                   {"translation_m", ToJson(ate->translation_m)},
                   {"rotation_deg", ToJson(ate->rotation_deg)}};
  report["rpe"] = {{"translation_percent", rpe.translation_percent},
                   {"rotation_deg_per_100m", rpe.rotation_deg_per_100m},
                   {"segments", rpe.segments},
                   {"by_length", by_length}};
  layers->push_back({{TopView(*truth)}, 0, 0, 0, 2});
  layers->push_back({{TopView(estimate, ate->T_truth_estimate, ate->scale)}, 220, 30, 30, 1});
  return Alignment{ate->T_truth_estimate, ate->scale};
}

// The Freiburg relations' error: printed and into the report.
absl::Status EvaluateRelations(const EvalArgs& args, const io::Trajectory& estimate, nlohmann::json* report_out) {
  nlohmann::json& report = *report_out;
  auto text = io::ReadFileMaybeCompressed(args.relations);
  if (!text.ok()) return text.status();
  auto relations = io::ReadRelations(*text, args.relations);
  if (!relations.ok()) return relations.status();
  if (args.relations_max_interval_s > 0) {
    // Local accuracy alone: the relations between poses close in time.
    relations->erase(std::remove_if(relations->begin(), relations->end(),
                                    [&](const io::Relation& r) {
                                      return std::abs(r.t2_s - r.t1_s) > args.relations_max_interval_s;
                                    }),
                     relations->end());
    if (relations->empty()) {
      return absl::InvalidArgumentError(absl::StrFormat("%s: no relation within %g s", args.relations,
                                                        args.relations_max_interval_s));
    }
  }
  const eval::RelationsResult rel =
      eval::ComputeRelationsError(estimate, *relations, args.relations_tolerance_s);
  std::printf("relations %s: %zu of %zu matched within %.2f s\n", args.relations.c_str(),
              rel.matched, rel.total, args.relations_tolerance_s);
  PrintRow("relations translation", rel.translation_m, "m");
  PrintRow("relations rotation", rel.rotation_deg, "deg");
  report["relations"] = {{"file", args.relations},
                         {"max_interval_s", args.relations_max_interval_s},
                         {"matched", rel.matched},
                         {"total", rel.total},
                         {"translation_m", ToJson(rel.translation_m)},
                         {"rotation_deg", ToJson(rel.rotation_deg)}};
  return absl::OkStatus();
}

// The --loops graph's loop-closure edges as a layer, moved like the estimate.
absl::StatusOr<eval::PlotLayer> LoopLayer(const EvalArgs& args, const std::optional<Alignment>& alignment) {
  graph::G2oReadOptions keep;
  keep.information_policy = graph::InformationPolicy::kKeep;  // only positions are drawn
  auto g2o = graph::ReadG2oFile(args.loops, keep);
  if (!g2o.ok()) return g2o.status();
  // The graph is drawn in the estimate's frame, moved like the estimate.
  const Pose3 T = alignment ? alignment->T_truth_estimate : Pose3::Identity();
  const double alignment_scale = alignment ? alignment->scale : 1.0;
  eval::PlotLayer loops{{}, 40, 170, 40, 1};
  size_t count = 0;
  for (const auto& e : g2o->graph.edges) {
    if (e.kind != graph::EdgeKind::kLoop) continue;
    const auto moved = [&](uint64_t id) -> Eigen::Vector3d {
      return alignment_scale * (T.rotation * g2o->graph.FindNode(id)->T_map_node.translation) +
             T.translation;
    };
    const Eigen::Vector3d a = moved(e.from_id), b = moved(e.to_id);
    loops.polylines.push_back({a.head<2>(), b.head<2>()});
    ++count;
  }
  std::printf("plot: %zu loop-closure edges of %s in green\n", count, args.loops.c_str());
  return loops;
}

int RunEval(const EvalArgs& args) {
  if (args.truth.empty() && args.relations.empty()) {
    return Fail("give --truth, --relations or both");
  }
  auto estimate = io::LoadTrajectory(args.estimate, ParseFormat(args.estimate_format), args.estimate_times);
  if (!estimate.ok()) return Fail(std::string(estimate.status().message()));
  if (const size_t repeated = eval::KeepFirstPoseAtEachStamp(&*estimate); repeated > 0) {
    std::printf("estimate %s: %zu poses repeat an earlier stamp; the first at each stamp is evaluated\n",
                args.estimate.c_str(), repeated);
  }
  nlohmann::json report = {{"estimate", args.estimate}, {"estimate_poses", estimate->size()}};
  std::printf("estimate %s: %zu poses\n", args.estimate.c_str(), estimate->size());
  std::vector<eval::PlotLayer> layers;
  std::optional<Alignment> alignment;
  if (!args.truth.empty()) {
    auto aligned = EvaluateAgainstTruth(args, *estimate, &report, &layers);
    if (!aligned.ok()) return Fail(std::string(aligned.status().message()));
    alignment = *aligned;
  } else {
    layers.push_back({{TopView(*estimate)}, 220, 30, 30, 1});
  }
  if (!args.relations.empty()) {
    if (auto s = EvaluateRelations(args, *estimate, &report); !s.ok()) return Fail(std::string(s.message()));
  }
  if (!args.plot.empty() && !args.loops.empty()) {
    auto loops = LoopLayer(args, alignment);
    if (!loops.ok()) return Fail(std::string(loops.status().message()));
    layers.insert(layers.begin(), *loops);
  }
  if (!args.plot.empty()) {
    auto spacing = eval::WriteTopViewPng(args.plot, layers);
    if (!spacing.ok()) return Fail(std::string(spacing.status().message()));
    std::printf("plot %s: top view, %s, grid every %g m\n", args.plot.c_str(),
                args.truth.empty() ? "estimate in red" : "ground truth in black, aligned estimate in red", *spacing);
  }
  if (!args.json.empty()) {
    if (auto s = graph::WriteTextFile(args.json, report.dump(2) + "\n"); !s.ok()) return Fail(std::string(s.message()));
  }
  return 0;
}

}  // namespace

void AddEvalCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* cmd = app->add_subcommand(
      "eval", "ATE, KITTI RPE and the Freiburg relations metric of an estimated trajectory");
  const auto formats = CLI::IsMember({"auto", "tum", "kitti", "carmen"});
  cmd->add_option("estimate", args->estimate, "TUM, KITTI or CARMEN (.clf[.bz2]) trajectory")
      ->required();
  cmd->add_option("--estimate-format", args->estimate_format)->check(formats);
  cmd->add_option("--estimate-times", args->estimate_times, "times file of a KITTI estimate");
  cmd->add_option("--truth", args->truth, "ground-truth trajectory");
  cmd->add_option("--truth-format", args->truth_format)->check(formats);
  cmd->add_option("--truth-times", args->truth_times, "times file of a KITTI ground truth");
  cmd->add_option("--relations", args->relations, "Freiburg relations file");
  cmd->add_flag("--planar", args->planar, "align in SE(2) instead of SE(3)");
  cmd->add_flag("--scale", args->with_scale, "also estimate a scale (Sim(3) / Sim(2))");
  cmd->add_option("--tolerance", args->tolerance_s, "timestamp matching tolerance, s")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--relations-tolerance", args->relations_tolerance_s, "s")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--relations-max-interval", args->relations_max_interval_s,
                  "only the relations between poses at most this far apart in time, s (local accuracy)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--segments", args->segments_m, "RPE segment lengths, m")->delimiter(',');
  cmd->add_option("--plot", args->plot, "write a top-view PNG");
  cmd->add_option("--loops", args->loops, "draw this g2o graph's loop-closure edges on the plot");
  cmd->add_option("--json", args->json, "write the figures as JSON");
  cmd->callback([args, action] { *action = [args] { return RunEval(*args); }; });
}

}  // namespace tether::cli
