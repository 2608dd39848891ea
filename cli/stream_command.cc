// `tether graph stream`: a g2o pose graph streamed node by node into a map with live
// relaxation on, as iSAM2's papers replay their benchmarks. Each node arrives with the edges
// that close on it (one write per node on a StreamWrites stream) while a WatchPoses subscriber
// records when each change reaches it. Reported (and written as one JSON line with --json):
//  - total_s: first write to the update that holds the solve of the last write needing one;
//  - odometry_latency_ms / loop_latency_ms: p50, p99, max from a write's acknowledgement to the
//    first update that reflects it (composed for odometry-only steps, solved for steps with a
//    loop closure); an update that arrives before the acknowledgement counts as 0;
//  - final_chi2, batch_chi2 (a chordal-initialised batch solve of the whole graph, locally) and
//    their relative gap; solves: distinct solved revisions the subscriber saw.
// The map must be new (or --replace deletes it first).

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "cli/commands.h"
#include "client/pose_graph_client.h"
#include "client/pose_watcher.h"
#include "common/graph/g2o_io.h"
#include "rpc/wire.h"
#include "server/solver/optimizer.h"

namespace tether::cli {
namespace {

using Clock = std::chrono::steady_clock;

nlohmann::json LatencyStats(std::vector<double> ms) {
  if (ms.empty()) return nullptr;
  std::sort(ms.begin(), ms.end());
  // Nearest rank.
  const auto quantile = [&](double q) {
    return ms[std::min(ms.size() - 1, static_cast<size_t>(std::ceil(q * static_cast<double>(ms.size()))) - 1)];
  };
  double sum = 0;
  for (double v : ms) sum += v;
  return {{"count", ms.size()}, {"p50", quantile(0.5)}, {"p99", quantile(0.99)}, {"max", ms.back()},
          {"mean", sum / static_cast<double>(ms.size())}};
}

absl::Status Check(const grpc::Status& s, const std::string& what) {
  if (s.ok()) return absl::OkStatus();
  return absl::Status(client::FromGrpc(s).code(), what + ": " + s.error_message());
}

// The graph as the stream sends it: nodes by id (the first `limit`), each edge with the step of
// its later node.
struct StreamPlan {
  graph::PoseGraph nodes_by_id;
  std::vector<std::vector<const graph::Edge*>> edges_at;
  graph::PoseGraph streamed;  // what the map holds at the end
};

StreamPlan PlanSteps(const graph::PoseGraph& input, size_t limit) {
  StreamPlan plan;
  graph::PoseGraph& g = plan.nodes_by_id;
  g = input;
  std::sort(g.nodes.begin(), g.nodes.end(), [](const graph::Node& a, const graph::Node& b) { return a.id < b.id; });
  if (limit > 0 && g.nodes.size() > limit) g.nodes.resize(limit);
  g.RebuildIndex();
  std::map<uint64_t, size_t> step_of;
  for (size_t i = 0; i < g.nodes.size(); ++i) step_of[g.nodes[i].id] = i;
  plan.edges_at.resize(g.nodes.size());
  for (const graph::Node& n : g.nodes) plan.streamed.AddNode(n);
  for (const graph::Edge& e : g.edges) {
    auto a = step_of.find(e.from_id), b = step_of.find(e.to_id);
    if (a == step_of.end() || b == step_of.end()) continue;
    plan.edges_at[std::max(a->second, b->second)].push_back(&e);
    plan.streamed.edges.push_back(e);
  }
  return plan;
}

// A new map (--replace deletes an old one first) with live relaxation as asked, and its one
// trajectory.
absl::Status PrepareMap(client::PoseGraphClient& client, const std::string& map, v1::RobustMode robust, bool live_on,
                        bool replace, bool planar) {
  if (replace) {
    grpc::ClientContext ctx;
    v1::DeleteMapRequest request;
    request.set_name(map);
    request.set_allow_missing(true);
    v1::DeleteMapResponse response;
    if (auto s = Check(client.stub().DeleteMap(&ctx, request, &response), "DeleteMap"); !s.ok()) return s;
  }
  {
    grpc::ClientContext ctx;
    v1::CreateMapRequest request;
    request.set_name(map);
    v1::LiveRelaxation* live = request.mutable_settings()->mutable_live();
    live->set_enabled(live_on);
    live->set_robust(robust);
    v1::CreateMapResponse response;
    if (auto s = Check(client.stub().CreateMap(&ctx, request, &response), "CreateMap"); !s.ok()) return s;
    if (!response.created()) {
      return absl::AlreadyExistsError(absl::StrCat("map '", map, "' exists: the stream needs a new map (--replace deletes it first)"));
    }
  }
  grpc::ClientContext ctx;
  v1::AddTrajectoryRequest request;
  request.set_map(map);
  request.set_name("robot");
  request.set_planar(planar);
  v1::AddTrajectoryResponse response;
  return Check(client.stub().AddTrajectory(&ctx, request, &response), "AddTrajectory");
}

struct Step {
  Clock::time_point acknowledged;
  uint64_t revision = 0;
  bool loop = false;  // closes a cycle: waits for a solve
};

// One write per node on a StreamWrites stream: sent ahead, acknowledged in order on the reading
// side, each step's acknowledgement time and revision noted.
absl::StatusOr<std::vector<Step>> SendSteps(client::PoseGraphClient& client, const std::string& map, const StreamPlan& plan,
                                            Clock::time_point* start) {
  const graph::PoseGraph& g = plan.nodes_by_id;
  std::vector<Step> steps(g.nodes.size());
  grpc::ClientContext stream_context;
  auto stream = client.stub().StreamWrites(&stream_context);
  absl::Status stream_error;
  std::thread acknowledgements([&] {
    v1::WriteResponse response;
    while (stream->Read(&response)) {
      const Clock::time_point at = Clock::now();
      if (response.code() != 0) {
        if (stream_error.ok()) {
          stream_error = absl::Status(static_cast<absl::StatusCode>(response.code()),
                                      absl::StrCat("write ", response.sequence(), ": ", response.message()));
        }
        continue;
      }
      if (response.sequence() < steps.size()) {
        steps[response.sequence()].acknowledged = at;
        steps[response.sequence()].revision = response.revision();
      }
    }
  });
  *start = Clock::now();
  for (size_t i = 0; i < g.nodes.size(); ++i) {
    v1::WriteRequest request;
    request.set_map(map);
    request.set_sequence(i);
    const graph::Node& n = g.nodes[i];
    v1::Node* node = request.add_nodes();
    node->set_id(n.id);
    node->set_trajectory("robot");
    node->set_stamp_ns(static_cast<int64_t>(i) * 100'000'000);
    wire::ToProto(n.T_map_node, node->mutable_t_map_node());
    bool loop = false;
    for (const graph::Edge* e : plan.edges_at[i]) {
      wire::ToProto(*e, request.add_edges());
      // Only the first edge to the previous node is odometry that composition places exactly.
      const bool to_previous = i > 0 && e->kind == graph::EdgeKind::kOdometry &&
                               ((e->from_id == g.nodes[i - 1].id && e->to_id == n.id) ||
                                (e->to_id == g.nodes[i - 1].id && e->from_id == n.id));
      if (!to_previous || plan.edges_at[i].size() > 1) loop = true;
    }
    steps[i].loop = loop;
    if (!stream->Write(request)) break;
  }
  stream->WritesDone();
  acknowledgements.join();
  if (auto s = Check(stream->Finish(), "StreamWrites"); !s.ok()) return s;
  if (!stream_error.ok()) return stream_error;
  for (const Step& step : steps) {
    if (step.revision == 0) return absl::InternalError("a write was not acknowledged");
  }
  return steps;
}

// Each step's latency: from its acknowledgement to the first update reflecting it (composed
// for odometry steps, solved for loop closures).
void MeasureLatencies(const std::vector<client::PoseWatcher::Received>& seen, const std::vector<Step>& steps,
                      std::vector<double>* odometry_ms, std::vector<double>* loop_ms) {
  size_t cursor_any = 0, cursor_solved = 0;
  for (const Step& step : steps) {
    // Updates arrive with non-decreasing revisions; walk each cursor forward.
    while (cursor_any < seen.size() && seen[cursor_any].map_revision < step.revision) ++cursor_any;
    while (cursor_solved < seen.size() && seen[cursor_solved].solved_revision < step.revision) ++cursor_solved;
    const size_t k = step.loop ? cursor_solved : cursor_any;
    if (k >= seen.size()) continue;  // never seen (an odometry step at the very end)
    const double ms = std::max(0.0, std::chrono::duration<double, std::milli>(seen[k].at - step.acknowledged).count());
    (step.loop ? loop_ms : odometry_ms)->push_back(ms);
  }
}

absl::StatusOr<nlohmann::json> Stream(client::PoseGraphClient& client, const std::string& name, const std::string& map,
                                      const graph::PoseGraph& input, size_t limit, v1::RobustMode robust, bool live_on,
                                      bool replace) {
  const StreamPlan plan = PlanSteps(input, limit);
  if (auto s = PrepareMap(client, map, robust, live_on, replace, plan.nodes_by_id.planar()); !s.ok()) return s;
  client::PoseWatcher watcher(client.stub(), map);
  Clock::time_point start;
  auto steps = SendSteps(client, map, plan, &start);
  if (!steps.ok()) return steps.status();
  uint64_t last_loop_revision = 0;
  for (const Step& step : *steps) {
    if (step.loop) last_loop_revision = std::max(last_loop_revision, step.revision);
  }
  const Clock::time_point written = Clock::now();
  if (live_on && last_loop_revision > 0 && !watcher.WaitForSolved(last_loop_revision, 600)) {
    return absl::DeadlineExceededError("no solve of the last loop closure within 600 s");
  }
  const Clock::time_point finished = Clock::now();

  const std::vector<client::PoseWatcher::Received> seen = watcher.received();
  std::vector<double> odometry_ms, loop_ms;
  MeasureLatencies(seen, *steps, &odometry_ms, &loop_ms);
  std::set<uint64_t> solves;
  for (const auto& s : seen) solves.insert(s.solved_revision);
  solves.erase(0);

  v1::MapInfo info;
  {
    grpc::ClientContext ctx;
    v1::GetMapRequest request;
    request.set_name(map);
    if (auto s = Check(client.stub().GetMap(&ctx, request, &info), "GetMap"); !s.ok()) return s;
  }
  // The batch optimum of the same graph: chordal initialisation, then the same solver.
  graph::PoseGraph batch = plan.streamed;
  solver::OptimizerOptions batch_options;
  batch_options.initialization = solver::Initialization::kChordal;
  batch_options.num_threads = 2;
  auto batch_summary = solver::Optimize(&batch, batch_options);
  if (!batch_summary.ok()) return batch_summary.status();
  const double final_chi2 = info.last_optimization().final_chi2();
  const double batch_chi2 = batch_summary->final_chi2;
  return nlohmann::json{
      {"file", name},
      {"nodes", plan.nodes_by_id.nodes.size()},
      {"edges", plan.streamed.edges.size()},
      {"writes", steps->size()},
      {"total_s", std::chrono::duration<double>(finished - start).count()},
      {"write_s", std::chrono::duration<double>(written - start).count()},
      {"odometry_latency_ms", LatencyStats(odometry_ms)},
      {"loop_latency_ms", LatencyStats(loop_ms)},
      {"updates", seen.size()},
      {"solves", solves.size()},
      {"final_revision", info.revision()},
      {"solved_revision", info.optimized_revision()},
      {"final_chi2", final_chi2},
      {"batch_chi2", batch_chi2},
      {"chi2_gap", batch_chi2 > 0 ? (final_chi2 - batch_chi2) / batch_chi2 : 0.0},
  };
}

}  // namespace

void AddStreamCommand(CLI::App* graph_cmd, const std::string* server, Action* action) {
  struct Args {
    std::string file, map, robust = "none", json;
    size_t limit = 0;
    bool no_live = false, replace = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* stream = graph_cmd->add_subcommand("stream", "stream a g2o graph node by node into a new live map and time it");
  stream->add_option("file", args->file, "g2o file")->required()->check(CLI::ExistingFile);
  stream->add_option("map", args->map, "the map to create")->required();
  stream->add_option("--limit", args->limit, "only the first N nodes");
  stream->add_option("--robust", args->robust, "robust mode of the live solves")
      ->check(CLI::IsMember({"none", "huber", "cauchy", "gnc"}));
  stream->add_flag("--replace", args->replace, "delete the map first if it exists");
  stream->add_flag("--no-live", args->no_live, "leave live relaxation off: the writes alone, nothing solved");
  stream->add_option("--json", args->json, "write the figures as one JSON line to this file");
  stream->callback([=] {
    *action = [=] {
      graph::G2oReadOptions read;
      read.information_policy = graph::InformationPolicy::kRepair;
      auto parsed = graph::ReadG2oFile(args->file, read);
      if (!parsed.ok()) return FailStatus(parsed.status());
      auto client = client::PoseGraphClient::Connect(client::AddressOfMap(*server, args->map));
      if (!client.ok()) return FailStatus(client.status());
      const v1::RobustMode robust = args->robust == "huber"    ? v1::ROBUST_MODE_HUBER
                                    : args->robust == "cauchy" ? v1::ROBUST_MODE_CAUCHY
                                    : args->robust == "gnc"    ? v1::ROBUST_MODE_GNC
                                                               : v1::ROBUST_MODE_NONE;
      const std::string name = std::filesystem::path(args->file).stem().string();
      auto line = Stream(**client, name, args->map, parsed->graph, args->limit, robust, !args->no_live, args->replace);
      if (!line.ok()) return FailStatus(line.status());
      const nlohmann::json& j = *line;
      const auto stat = [&](const char* key, const char* q) {
        return j[key].is_null() ? 0.0 : j[key][q].get<double>();
      };
      std::printf("streamed %s into %s: %zu nodes, %zu edges in %zu writes, %.2f s (%zu solves)\n", name.c_str(),
                  args->map.c_str(), j["nodes"].get<size_t>(), j["edges"].get<size_t>(), j["writes"].get<size_t>(),
                  j["total_s"].get<double>(), j["solves"].get<size_t>());
      std::printf("  odometry-only writes: update p50 %.3f ms, p99 %.3f ms, max %.3f ms after the acknowledgement\n",
                  stat("odometry_latency_ms", "p50"), stat("odometry_latency_ms", "p99"), stat("odometry_latency_ms", "max"));
      if (!args->no_live) {
        std::printf("  loop-closing writes:  solved update p50 %.1f ms, p99 %.1f ms after the acknowledgement\n",
                    stat("loop_latency_ms", "p50"), stat("loop_latency_ms", "p99"));
      }
      if (!args->no_live) {
        std::printf("  final chi2 %.9g, batch optimum %.9g (relative gap %.2e)\n", j["final_chi2"].get<double>(),
                    j["batch_chi2"].get<double>(), j["chi2_gap"].get<double>());
      }
      if (!args->json.empty()) {
        std::ofstream out(args->json);
        out << j.dump() << "\n";
        if (!out) return Fail("cannot write " + args->json);
      }
      return 0;
    };
  });
}

}  // namespace tether::cli
