#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "cli/commands.h"
#include "cli/sibling_tool.h"
#include "client/health_check.h"
#include "client/pose_graph_client.h"
#include "common/graph/g2o_io.h"
#include "common/routing/map_shards.h"
#include "rpc/wire.h"

namespace tether::cli {
namespace {

// Connects to the server of `map` among `servers` (one address, or the shards' "A,B,..."),
// then runs `body` with the client; failures are one line and exit 1.
template <typename Body>
int WithClient(const std::string& servers, const std::string& map, Body body) {
  if (auto shards = routing::SplitAddresses(servers); !shards.ok()) return FailStatus(shards.status());
  auto client = client::PoseGraphClient::Connect(client::AddressOfMap(servers, map));
  if (!client.ok()) return FailStatus(client.status());
  return body(**client);
}

void PrintMap(const v1::MapInfo& m) {
  std::printf("%s revision=%llu nodes=%llu edges=%llu optimized_revision=%llu", m.name().c_str(),
              static_cast<unsigned long long>(m.revision()),
              static_cast<unsigned long long>(m.node_count()),
              static_cast<unsigned long long>(m.edge_count()),
              static_cast<unsigned long long>(m.optimized_revision()));
  for (const auto& t : m.trajectories()) {
    std::printf(" trajectory=%s(%s,%llu)", t.name().c_str(), t.planar() ? "planar" : "3d",
                static_cast<unsigned long long>(t.node_count()));
  }
  if (m.optimized_revision() != 0) {
    std::printf(" final_chi2=%.6g", m.last_optimization().final_chi2());
  }
  if (m.settings().live().enabled()) {
    std::printf(" live=%s", v1::RobustMode_Name(m.settings().live().robust()).c_str());
  }
  std::printf("\n");
}

const std::vector<std::string> kRobustNames = {"none", "huber", "cauchy", "gnc", "pcm+gnc"};

v1::RobustMode RobustFromName(const std::string& r) {
  return r == "huber"     ? v1::ROBUST_MODE_HUBER
         : r == "cauchy"  ? v1::ROBUST_MODE_CAUCHY
         : r == "gnc"     ? v1::ROBUST_MODE_GNC
         : r == "pcm+gnc" ? v1::ROBUST_MODE_PCM_GNC
                          : v1::ROBUST_MODE_NONE;
}

const char* CauseName(v1::PoseUpdate::Cause cause) {
  switch (cause) {
    case v1::PoseUpdate::CAUSE_COMPOSED: return "composed";
    case v1::PoseUpdate::CAUSE_SOLVED: return "solved";
    case v1::PoseUpdate::CAUSE_SNAPSHOT: return "snapshot";
    default: return "unknown";
  }
}

struct Args {
  std::string map, source, file, trajectory, output, format = "g2o", init = "default", robust = "none";
  std::string live_robust, live_switch;
  bool live = false;
  uint64_t updates = 0;
  double timeout_s = 0;
  std::string health_service;
  double health_timeout_s = 5.0;
  bool repair_information = false;
  uint64_t edge_id_offset = 0;
  uint32_t max_iterations = 0;
  uint32_t min_links = 0;
};

std::string JoinNames(const google::protobuf::RepeatedPtrField<std::string>& names) {
  std::string out;
  for (const std::string& n : names) absl::StrAppend(&out, out.empty() ? "" : ",", n);
  return out;
}

// --- map: create, live, list, show, delete, merge ---------------------------------------

int RunMapCreate(const Args& args, const std::string& server) {
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    grpc::ClientContext ctx;
    v1::CreateMapRequest req;
    v1::CreateMapResponse resp;
    req.set_name(args.map);
    if (args.live || !args.live_robust.empty()) {
      v1::LiveRelaxation* live = req.mutable_settings()->mutable_live();
      live->set_enabled(true);
      live->set_robust(RobustFromName(args.live_robust));
    }
    auto s = client::FromGrpc(c.stub().CreateMap(&ctx, req, &resp));
    if (!s.ok()) return FailStatus(s);
    std::printf("%s map %s\n", resp.created() ? "created" : "exists:", args.map.c_str());
    return 0;
  });
}

int RunMapLive(const Args& args, const std::string& server) {
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    grpc::ClientContext ctx;
    v1::UpdateMapSettingsRequest req;
    v1::MapInfo resp;
    req.set_map(args.map);
    v1::LiveRelaxation* l = req.mutable_settings()->mutable_live();
    l->set_enabled(args.live_switch == "on");
    l->set_robust(RobustFromName(args.live_robust));
    auto s = client::FromGrpc(c.stub().UpdateMapSettings(&ctx, req, &resp));
    if (!s.ok()) return FailStatus(s);
    PrintMap(resp);
    return 0;
  });
}

// Every shard's maps, shard by shard.
int RunMapList(const std::string& server) {
  auto shards = routing::SplitAddresses(server);
  if (!shards.ok()) return FailStatus(shards.status());
  for (const std::string& shard : *shards) {
    auto client = client::PoseGraphClient::Connect(shard);
    if (!client.ok()) return FailStatus(client.status());
    grpc::ClientContext ctx;
    v1::ListMapsResponse resp;
    auto s = client::FromGrpc((*client)->stub().ListMaps(&ctx, {}, &resp));
    if (!s.ok()) return FailStatus(s);
    for (const auto& m : resp.maps()) PrintMap(m);
  }
  return 0;
}

int RunMapShow(const Args& args, const std::string& server) {
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    grpc::ClientContext ctx;
    v1::GetMapRequest req;
    v1::MapInfo resp;
    req.set_name(args.map);
    auto s = client::FromGrpc(c.stub().GetMap(&ctx, req, &resp));
    if (!s.ok()) return FailStatus(s);
    PrintMap(resp);
    return 0;
  });
}

int RunMapDelete(const Args& args, const std::string& server) {
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    grpc::ClientContext ctx;
    v1::DeleteMapRequest req;
    v1::DeleteMapResponse resp;
    req.set_name(args.map);
    auto s = client::FromGrpc(c.stub().DeleteMap(&ctx, req, &resp));
    if (!s.ok()) return FailStatus(s);
    std::printf("deleted map %s\n", args.map.c_str());
    return 0;
  });
}

int RunMapMerge(const Args& args, const std::string& server) {
  auto links = graph::ReadG2oFile(args.file);
  if (!links.ok()) return FailStatus(links.status());
  if (links->graph.edges.empty()) return Fail(args.file + ": no EDGE lines");
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    grpc::ClientContext ctx;
    v1::MergeMapsRequest req;
    v1::MergeMapsResponse resp;
    req.set_target(args.map);
    req.set_source(args.source);
    req.set_min_inter_robot_links(args.min_links);
    for (const graph::Edge& e : links->graph.edges) wire::ToProto(e, req.add_links());
    auto s = client::FromGrpc(c.stub().MergeMaps(&ctx, req, &resp));
    if (!s.ok()) return FailStatus(s);
    std::printf("merged %s into %s (revision %llu): %s\n", args.source.c_str(), args.map.c_str(),
                static_cast<unsigned long long>(resp.revision()), resp.reason().c_str());
    return 0;
  });
}

// --- graph: import, optimize, poses, watch, export (stream: stream_command.cc) ----------

int RunGraphImport(const Args& args, const std::string& server) {
  auto text = graph::ReadTextFile(args.file);
  if (!text.ok()) return FailStatus(text.status());
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    v1::ImportOptions options;
    options.set_map(args.map);
    options.set_trajectory(args.trajectory);
    options.set_create_map(true);
    options.set_repair_information(args.repair_information);
    options.set_edge_id_offset(args.edge_id_offset);
    auto resp = c.ImportG2o(options, *text);
    if (!resp.ok()) return FailStatus(resp.status());
    std::printf("imported %s into %s: %llu nodes (%llu new), %llu edges (%llu new), revision %llu",
                args.file.c_str(), args.map.c_str(), (unsigned long long)resp->nodes(),
                (unsigned long long)resp->nodes_added(), (unsigned long long)resp->edges(),
                (unsigned long long)resp->edges_added(), (unsigned long long)resp->revision());
    if (resp->repaired_information() > 0) {
      std::printf(", repaired %llu information matrices", (unsigned long long)resp->repaired_information());
    }
    std::printf("\n");
    return 0;
  });
}

v1::Initialization InitializationFromName(const std::string& i) {
  return i == "warm"       ? v1::INITIALIZATION_WARM_START
         : i == "odometry" ? v1::INITIALIZATION_ODOMETRY
         : i == "chordal"  ? v1::INITIALIZATION_CHORDAL
         : i == "initial"  ? v1::INITIALIZATION_INITIAL_GUESS
                           : v1::INITIALIZATION_DEFAULT;
}

int RunGraphOptimize(const Args& args, const std::string& server) {
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    grpc::ClientContext ctx;
    v1::OptimizeRequest req;
    v1::OptimizeResponse resp;
    req.set_map(args.map);
    req.set_max_iterations(args.max_iterations);
    req.set_min_inter_robot_links(args.min_links);
    req.set_initialization(InitializationFromName(args.init));
    req.set_robust(RobustFromName(args.robust));
    auto s = client::FromGrpc(c.stub().Optimize(&ctx, req, &resp));
    if (!s.ok()) return FailStatus(s);
    const auto& m = resp.summary();
    std::printf("optimised %s revision %llu: %llu nodes, %llu edges, chi2 %.6g -> %.6g in %u iterations, %.3f s, %s\n",
                args.map.c_str(), (unsigned long long)m.revision(), (unsigned long long)m.nodes(),
                (unsigned long long)m.edges(), m.initial_chi2(), m.final_chi2(), m.iterations(), m.seconds(),
                m.converged() ? "converged" : m.termination().c_str());
    if (m.robust() != v1::ROBUST_MODE_NONE) {
      std::printf("  %d edges rejected as outliers; inlier chi2 %.6g\n", m.rejected_edge_ids_size(), m.inlier_chi2());
    }
    for (const v1::Merge& verdict : m.merges()) {
      std::printf("  %s + %s: %s%s\n", JoinNames(verdict.trajectories_a()).c_str(),
                  JoinNames(verdict.trajectories_b()).c_str(), verdict.merged() ? "merged, " : "",
                  verdict.reason().c_str());
    }
    return 0;
  });
}

int RunGraphPoses(const Args& args, const std::string& server) {
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    uint64_t revision = 0;
    std::vector<v1::TrajectoryAnchor> anchors;
    auto all = c.AllPoses(args.map, args.trajectory, &revision, 0, 0.0, &anchors);
    if (!all.ok()) return FailStatus(all.status());
    for (const v1::TrajectoryAnchor& a : anchors) {
      const auto& T = a.t_map_odom();
      std::printf("# anchor %s T_map_odom %.9g %.9g %.9g %.9g %.9g %.9g %.9g, in one frame with %s\n",
                  a.trajectory().c_str(), T.x(), T.y(), T.z(), T.qx(), T.qy(), T.qz(), T.qw(),
                  JoinNames(a.linked()).c_str());
    }
    std::printf("# revision %llu: id trajectory stamp_ns x y z qx qy qz qw optimized\n", (unsigned long long)revision);
    for (const auto& p : *all) {
      const auto& T = p.t_map_node();
      std::printf("%llu %s %lld %.9g %.9g %.9g %.9g %.9g %.9g %.9g %d\n", (unsigned long long)p.id(),
                  p.trajectory().c_str(), (long long)p.stamp_ns(), T.x(), T.y(), T.z(), T.qx(), T.qy(), T.qz(),
                  T.qw(), p.optimized() ? 1 : 0);
    }
    return 0;
  });
}

int RunGraphWatch(const Args& args, const std::string& server) {
  return WithClient(server, args.map, [&](client::PoseGraphClient& c) {
    grpc::ClientContext ctx;
    if (args.timeout_s > 0) {
      ctx.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::microseconds(static_cast<int64_t>(args.timeout_s * 1e6)));
    }
    v1::WatchPosesRequest req;
    req.set_map(args.map);
    req.set_trajectory(args.trajectory);
    auto reader = c.stub().WatchPoses(&ctx, req);
    v1::PoseUpdate update;
    uint64_t seen = 0;
    while (reader->Read(&update)) {
      std::printf("update %llu %s revision=%llu solved_revision=%llu poses=%d anchors=%d\n",
                  (unsigned long long)update.sequence(), CauseName(update.cause()),
                  (unsigned long long)update.map_revision(), (unsigned long long)update.solved_revision(),
                  update.poses_size(), update.anchors_size());
      std::fflush(stdout);
      if (args.updates > 0 && ++seen == args.updates) {
        ctx.TryCancel();
        break;
      }
    }
    const grpc::Status status = reader->Finish();
    const bool expected_end = (args.updates > 0 && seen == args.updates) ||
                              (args.timeout_s > 0 && status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED);
    if (!status.ok() && !expected_end) return FailStatus(client::FromGrpc(status));
    return 0;
  });
}

// Works against either service (both serve grpc.health.v1): the container health check.
int RunHealth(const Args& args, const std::string& server) {
  auto status = client::CheckHealth(client::PoseGraphClient::MakeChannel(server), args.health_service,
                                    args.health_timeout_s);
  if (!status.ok()) return FailStatus(status.status());
  if (*status != client::ServingStatus::kServing) {
    return Fail(absl::StrCat(server, " is ", client::ServingStatusName(*status)));
  }
  std::printf("%s SERVING\n", server.c_str());
  return 0;
}

// The command's action: `run` with the parsed arguments and the --server address as they are
// when the command line has been read.
template <typename Run>
void OnParsed(CLI::App* cmd, std::shared_ptr<Args> args, const std::string* server, Action* action, Run run) {
  cmd->callback([=] { *action = [=] { return run(*args, *server); }; });
}

void AddMapCommands(CLI::App* app, const std::shared_ptr<Args>& args, const std::string* server, Action* action) {
  CLI::App* map_cmd = app->add_subcommand("map", RemoteCommandDescription("map"));
  map_cmd->require_subcommand(1);

  CLI::App* create = map_cmd->add_subcommand("create", "create a map (a retry is harmless)");
  create->add_option("name", args->map)->required();
  create->add_flag("--live", args->live, "relax the map in the background after each write");
  create->add_option("--live-robust", args->live_robust, "robust mode of the live solves (implies --live)")
      ->check(CLI::IsMember(kRobustNames));
  OnParsed(create, args, server, action, RunMapCreate);

  CLI::App* live = map_cmd->add_subcommand("live", "switch a map's live relaxation on or off");
  live->add_option("name", args->map)->required();
  live->add_option("state", args->live_switch)->required()->check(CLI::IsMember({"on", "off"}));
  live->add_option("--robust", args->live_robust, "robust mode of the live solves")->check(CLI::IsMember(kRobustNames));
  OnParsed(live, args, server, action, RunMapLive);

  CLI::App* list = map_cmd->add_subcommand("list", "list maps");
  OnParsed(list, args, server, action, [](const Args&, const std::string& s) { return RunMapList(s); });

  CLI::App* show = map_cmd->add_subcommand("show", "show one map");
  show->add_option("name", args->map)->required();
  OnParsed(show, args, server, action, RunMapShow);

  CLI::App* remove = map_cmd->add_subcommand("delete", "delete a map and everything in it");
  remove->add_option("name", args->map)->required();
  OnParsed(remove, args, server, action, RunMapDelete);

  CLI::App* merge = map_cmd->add_subcommand(
      "merge", "move map SOURCE into TARGET when the links (g2o EDGE lines between them) pass the merge gate");
  merge->add_option("target", args->map)->required();
  merge->add_option("source", args->source)->required();
  merge->add_option("--links", args->file, "g2o file whose EDGE lines join the two maps")->required()->check(CLI::ExistingFile);
  merge->add_option("--min-links", args->min_links, "mutually consistent links needed (default 3)")
      ->check(CLI::Range(1, 1000));
  OnParsed(merge, args, server, action, RunMapMerge);
}

void AddGraphCommands(CLI::App* app, const std::shared_ptr<Args>& args, const std::string* server, Action* action) {
  CLI::App* graph_cmd = app->add_subcommand("graph", RemoteCommandDescription("graph"));
  graph_cmd->require_subcommand(1);

  CLI::App* import = graph_cmd->add_subcommand("import", "stream a local g2o file into a map");
  import->add_option("map", args->map)->required();
  import->add_option("file", args->file)->required()->check(CLI::ExistingFile);
  import->add_option("--trajectory", args->trajectory, "trajectory name (default: default)");
  import->add_flag("--repair-information", args->repair_information,
                   "project non-positive-definite information matrices to the nearest PD ones");
  import->add_option("--edge-id-offset", args->edge_id_offset, "first edge id");
  OnParsed(import, args, server, action, RunGraphImport);

  CLI::App* optimize = graph_cmd->add_subcommand("optimize", "relax a map on the server");
  optimize->add_option("map", args->map)->required();
  optimize->add_option("--init", args->init)->check(CLI::IsMember({"default", "warm", "odometry", "chordal", "initial"}));
  optimize->add_option("--max-iterations", args->max_iterations)->check(CLI::Range(0, 10000));
  optimize->add_option("--robust", args->robust, "treatment of loop-closure edges")->check(CLI::IsMember(kRobustNames));
  optimize->add_option("--min-links", args->min_links,
                       "mutually consistent inter-robot edges needed to merge two robots (default 3)")
      ->check(CLI::Range(1, 1000));
  OnParsed(optimize, args, server, action, RunGraphOptimize);

  CLI::App* poses = graph_cmd->add_subcommand("poses", "print the latest poses");
  poses->add_option("map", args->map)->required();
  poses->add_option("--trajectory", args->trajectory);
  OnParsed(poses, args, server, action, RunGraphPoses);

  AddStreamCommand(graph_cmd, server, action);

  CLI::App* watch = graph_cmd->add_subcommand("watch", "print a map's pose updates as they happen");
  watch->add_option("map", args->map)->required();
  watch->add_option("--trajectory", args->trajectory, "only this trajectory's poses and anchor");
  watch->add_option("--updates", args->updates, "stop after this many updates (0: until interrupted)");
  watch->add_option("--timeout", args->timeout_s, "stop after this many seconds (0: never)")->check(CLI::NonNegativeNumber);
  OnParsed(watch, args, server, action, RunGraphWatch);

  CLI::App* export_cmd = graph_cmd->add_subcommand("export", "write the graph or a trajectory");
  export_cmd->add_option("map", args->map)->required();
  export_cmd->add_option("--format", args->format)->check(CLI::IsMember({"g2o", "tum", "kitti", "open3d"}));
  export_cmd->add_option("-o,--output", args->output)->required();
  export_cmd->add_option("--trajectory", args->trajectory);
  OnParsed(export_cmd, args, server, action, [](const Args& a, const std::string& s) {
    return RunBackendExport(s, a.map, a.format, a.trajectory, a.output);
  });
}

void AddHealthCommand(CLI::App* app, const std::shared_ptr<Args>& args, const std::string* server, Action* action) {
  CLI::App* health = app->add_subcommand("health", RemoteCommandDescription("health"));
  health->add_option("--service", args->health_service, "a service name; the whole server by default");
  health->add_option("--timeout", args->health_timeout_s, "seconds to wait for an answer (default 5)")
      ->check(CLI::PositiveNumber);
  OnParsed(health, args, server, action, RunHealth);
}

}  // namespace

void AddRemoteCommands(CLI::App* app, const std::string* server, Action* action) {
  auto args = std::make_shared<Args>();
  AddMapCommands(app, args, server, action);
  AddGraphCommands(app, args, server, action);
  AddHealthCommand(app, args, server, action);
}

}  // namespace tether::cli
