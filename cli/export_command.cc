// `tether export MAP`: what a map holds, in the formats other tools read.
//   --backend ADDR --format g2o|open3d|tum|kitti -o FILE   the server's graph, or one
//       trajectory's keyframe poses (TUM, KITTI)
//   --frontend ADDR --scan-poses --format tum|kitti -o FILE --trajectory T   every scan's pose
//   --frontend ADDR --bundle DIR [--trajectory T] [--all-scans]   a reconstruction bundle

#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/strings/str_cat.h"
#include "cli/commands.h"
#include "cli/sibling_tool.h"
#include "client/pose_graph_client.h"
#include "common/graph/g2o_io.h"
#include "common/io/bundle.h"
#include "common/io/zstd_codec.h"
#include "rpc/wire.h"

namespace tether::cli {
namespace {

struct ExportArgs {
  std::string map, backend, frontend, format, output, bundle, trajectory;
  bool scan_poses = false, all_scans = false;
};

absl::StatusOr<io::PointCloud> DecodeCloud(const v1::PointCloud& cloud) {
  const size_t bytes = size_t{cloud.point_count()} * 3 * sizeof(float);
  std::string raw;
  if (cloud.compression() == v1::COMPRESSION_ZSTD) {
    auto unpacked = io::ZstdDecompress(cloud.data(), bytes);
    if (!unpacked.ok()) return unpacked.status();
    raw = std::move(*unpacked);
  } else {
    raw = cloud.data();
  }
  if (raw.size() != bytes || cloud.has_intensity() || cloud.has_time()) {
    return absl::DataLossError("an exported cloud is not packed float32 x y z of its point_count");
  }
  io::PointCloud out;
  out.points.resize(cloud.point_count());
  for (size_t i = 0; i < out.points.size(); ++i) {
    float xyz[3];
    std::memcpy(xyz, raw.data() + i * sizeof xyz, sizeof xyz);
    out.points[i] = Eigen::Vector3f(xyz[0], xyz[1], xyz[2]);
  }
  return out;
}

int RunScanPoses(const ExportArgs& args) {
  if (args.format != "tum" && args.format != "kitti") return Fail("--scan-poses writes --format tum or kitti");
  if (args.trajectory.empty()) return Fail("--scan-poses needs --trajectory");
  const std::string frontend = client::AddressOfMap(args.frontend, args.map);
  auto stub = client::ConnectFrontend(frontend);
  if (!stub) return Fail("no tether-frontend answers at " + frontend);
  v1::GetScanPosesRequest request;
  request.set_map(args.map);
  request.set_trajectory(args.trajectory);
  v1::GetScanPosesResponse response;
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  if (const grpc::Status s = stub->GetScanPoses(&context, request, &response); !s.ok()) {
    return FailStatus(client::FromGrpc(s));
  }
  std::vector<graph::Node> nodes;
  for (const v1::ScanPose& p : response.poses()) {
    graph::Node n;
    n.stamp_ns = p.stamp_ns();
    auto T = wire::FromProto(p.t_map_base(), "scan pose");
    if (!T.ok()) return FailStatus(T.status());
    n.T_map_node = *T;
    nodes.push_back(n);
  }
  const std::string text = args.format == "tum" ? graph::WriteTum(nodes) : graph::WriteKitti(nodes);
  if (auto s = graph::WriteTextFile(args.output, text); !s.ok()) return FailStatus(s);
  std::printf("wrote %s: %zu scan poses (T_map_base, %s, backend revision %llu)\n", args.output.c_str(),
              nodes.size(), args.format.c_str(), static_cast<unsigned long long>(response.revision()));
  return 0;
}

int RunBundleExport(const ExportArgs& args) {
  const std::string frontend = client::AddressOfMap(args.frontend, args.map);
  auto stub = client::ConnectFrontend(frontend);
  if (!stub) return Fail("no tether-frontend answers at " + frontend);
  v1::ExportScansRequest request;
  request.set_map(args.map);
  request.set_trajectory(args.trajectory);
  request.set_selection(args.all_scans ? v1::SCAN_SELECTION_ALL : v1::SCAN_SELECTION_KEYFRAMES);
  request.set_compress(true);
  io::BundleInfo info;
  info.map = args.map;
  info.points = args.all_scans ? "full" : "keyframe";
  info.pose_source = "optimized";
  auto writer = io::BundleWriter::Create(args.bundle, info);
  if (!writer.ok()) return FailStatus(writer.status());
  grpc::ClientContext context;
  auto reader = stub->ExportScans(&context, request);
  v1::ExportedScan scan;
  uint64_t revision = 0;
  size_t not_optimized = 0;
  while (reader->Read(&scan)) {
    auto T_map_base = wire::FromProto(scan.t_map_base(), "T_map_base");
    auto T_base_sensor = wire::FromProto(scan.t_base_sensor(), "T_base_sensor");
    if (!T_map_base.ok() || !T_base_sensor.ok()) return Fail("an exported scan has an invalid pose");
    if (auto s = writer->AddTrajectory(scan.trajectory(), {*T_base_sensor, scan.planar()}); !s.ok()) {
      return FailStatus(s);
    }
    auto cloud = DecodeCloud(scan.points());
    if (!cloud.ok()) return FailStatus(cloud.status());
    io::BundleEntry entry;
    entry.trajectory = scan.trajectory();
    entry.scan_id = scan.scan_id();
    entry.stamp_ns = scan.stamp_ns();
    entry.keyframe = scan.keyframe();
    entry.T_map_sensor = *T_map_base * *T_base_sensor;
    if (auto s = writer->Add(entry, *cloud); !s.ok()) return FailStatus(s);
    revision = scan.revision();
    not_optimized += scan.optimized() ? 0 : 1;
  }
  if (const grpc::Status s = reader->Finish(); !s.ok()) return FailStatus(client::FromGrpc(s));
  if (writer->size() == 0) return Fail("the frontend exported no scans");
  writer->set_revision(revision);
  if (auto s = writer->Finish(); !s.ok()) return FailStatus(s);
  std::printf("bundle %s: %zu %s (%zu not optimised yet)\n", args.bundle.c_str(), writer->size(),
              args.all_scans ? "scans" : "keyframes", not_optimized);
  return 0;
}

}  // namespace

int RunBackendExport(const std::string& server, const std::string& map, const std::string& format,
                     const std::string& trajectory, const std::string& output) {
  auto client = client::PoseGraphClient::Connect(client::AddressOfMap(server, map));
  if (!client.ok()) return FailStatus(client.status());
  v1::ExportGraphRequest request;
  request.set_map(map);
  request.set_trajectory(trajectory);
  request.set_format(format == "tum"      ? v1::EXPORT_FORMAT_TUM
                     : format == "kitti"  ? v1::EXPORT_FORMAT_KITTI
                     : format == "open3d" ? v1::EXPORT_FORMAT_OPEN3D
                                          : v1::EXPORT_FORMAT_G2O);
  uint64_t revision = 0;
  auto text = (*client)->Export(request, &revision);
  if (!text.ok()) return FailStatus(text.status());
  if (auto s = graph::WriteTextFile(output, *text); !s.ok()) return FailStatus(s);
  std::printf("wrote %s (%s, optimised revision %llu)\n", output.c_str(), format.c_str(),
              static_cast<unsigned long long>(revision));
  return 0;
}

void AddExportCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<ExportArgs>();
  CLI::App* cmd = app->add_subcommand("export", RemoteCommandDescription("export"));
  cmd->add_option("map", args->map)->required();
  cmd->add_option("--backend", args->backend, "tether-server HOST:PORT (or A,B,... by map shard)");
  cmd->add_option("--frontend", args->frontend, "tether-frontend HOST:PORT (or A,B,... by map shard)");
  cmd->add_option("--format", args->format, "g2o, open3d (graph), tum, kitti (trajectory)")
      ->check(CLI::IsMember({"g2o", "open3d", "tum", "kitti"}));
  cmd->add_option("-o,--output", args->output, "file to write");
  cmd->add_option("--trajectory", args->trajectory, "one trajectory (TUM/KITTI: required with several)");
  cmd->add_flag("--scan-poses", args->scan_poses, "every scan's optimised pose, from the frontend");
  cmd->add_option("--bundle", args->bundle, "write a reconstruction bundle folder, from the frontend");
  cmd->add_flag("--all-scans", args->all_scans,
                "bundle every scan as received (tether-frontend --keep-scans) instead of the keyframes");
  cmd->callback([args, action] {
    *action = [args]() -> int {
      const bool from_frontend = args->scan_poses || !args->bundle.empty();
      if (from_frontend) {
        if (args->frontend.empty()) return Fail("--scan-poses and --bundle read from --frontend ADDR");
        if (args->scan_poses && !args->bundle.empty()) return Fail("give one of --scan-poses and --bundle");
        if (args->scan_poses && args->output.empty()) return Fail("--scan-poses needs -o FILE");
        return args->scan_poses ? RunScanPoses(*args) : RunBundleExport(*args);
      }
      if (args->backend.empty()) return Fail("give --backend ADDR (graph, trajectories) or --frontend ADDR with --scan-poses or --bundle");
      if (args->format.empty() || args->output.empty()) return Fail("--backend exports need --format and -o FILE");
      return RunBackendExport(args->backend, args->map, args->format, args->trajectory, args->output);
    };
  });
}

}  // namespace tether::cli
