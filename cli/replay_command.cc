// `tether replay SOURCE --frontend ADDR`: streams a recorded or simulated run through a
// tether-frontend, optionally at the recording's pace, shows progress, then has the map relaxed
// and writes the optimised pose of every scan as TUM with the source's timestamps.

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <thread>

#include <grpcpp/grpcpp.h>
#include <nlohmann/json.hpp>

#include "absl/strings/str_format.h"
#include "cli/commands.h"
#include "cli/source_options.h"
#include "cli/sibling_tool.h"
#include "client/pose_graph_client.h"
#include "client/scan_packing.h"
#include "common/graph/g2o_io.h"
#include "common/io/zstd_codec.h"
#include "rpc/wire.h"
#include "tether/v1/frontend.grpc.pb.h"

namespace tether::cli {
namespace {

struct ReplayArgs {
  RecordingArgs recording;
  std::string frontend = "127.0.0.1:50052";
  std::string backend = "127.0.0.1:50051";
  std::string map = "replay";
  std::string trajectory;  // default: the source's name
  std::string out;
  std::string odometry_out;  // the frontend's odometry estimate of every scan, before relaxation
  std::string graph_out;     // the backend's relaxed graph as g2o
  std::string report;
  double rate = 0.0;  // 0: as fast as the frontend takes them
  bool compress = false;
  bool optimize = true;
  int max_scans = 0;
  size_t min_points = 10;  // the frontend's default minimum
  // Loop-closure options for the trajectory (0: the frontend's defaults).
  bool loop_closure = true;
  uint32_t loop_sample = 0;
  double loop_distance_m = 0.0, loop_overlap = 0.0, loop_separation_m = 0.0;
  bool list = false;  // print what the source holds and stop
};

// `tether replay --list SOURCE`: what was found, without a frontend.
int ListSource(const io::ScanSource& source) {
  std::printf("%s '%s': %zu scans, %s\n", io::SourceFormatName(source.format()),
              source.name().c_str(), source.size(), source.planar() ? "planar laser" : "3D points");
  if (source.size() > 0) {
    const int64_t first = source.StampNs(0), last = source.StampNs(source.size() - 1);
    size_t back = 0;
    if (source.format() != io::SourceFormat::kRunFolder) {  // the others know stamps without reading
      for (size_t k = 1; k < source.size(); ++k) back += source.StampNs(k) < source.StampNs(k - 1) ? 1 : 0;
    }
    std::printf("  stamps %.9f .. %.9f s (%.1f s)%s\n", first * 1e-9, last * 1e-9, (last - first) * 1e-9,
                back ? absl::StrFormat(", %zu stepping back", back).c_str() : "");
  }
  const Pose3& T = source.T_base_sensor();
  const Eigen::Vector3d rpy = T.rotation.toRotationMatrix().eulerAngles(2, 1, 0);
  std::printf("  T_base_sensor: x %.4f y %.4f z %.4f m, yaw %.2f pitch %.2f roll %.2f deg\n",
              T.translation.x(), T.translation.y(), T.translation.z(), rpy[0] * 180 / M_PI,
              rpy[1] * 180 / M_PI, rpy[2] * 180 / M_PI);
  std::printf("  wheel odometry: %s\n", source.has_wheel_odometry() ? "yes" : "no");
  for (const std::string& note : source.notes()) std::printf("  %s\n", note.c_str());
  if (!source.ground_truth_path().empty()) {
    std::printf("  ground truth: %s\n", source.ground_truth_path().c_str());
  }
  return 0;
}

// The scan as the frontend receives it, with the replay's map, trajectory and loop options.
absl::Status BuildScan(const ReplayArgs& args, const io::ScanSource& source, const std::string& trajectory,
                       uint64_t scan_id, const io::SourceScan& in, v1::Scan* out) {
  if (auto s = client::PackScan(source, scan_id, in, args.compress, out); !s.ok()) return s;
  out->set_map(args.map);
  out->set_trajectory(trajectory);
  const bool loop_options = !args.loop_closure || args.loop_sample > 0 ||
                            args.loop_distance_m > 0 || args.loop_overlap != 0 ||
                            args.loop_separation_m > 0;
  if (!loop_options) return absl::OkStatus();  // the frontend's own settings
  v1::LoopClosureOptions* loops = out->mutable_loop_closure();
  loops->set_disabled(!args.loop_closure);
  loops->set_sample_every(args.loop_sample);
  loops->set_max_distance_m(args.loop_distance_m);
  loops->set_min_view_overlap(args.loop_overlap);
  loops->set_min_separation_m(args.loop_separation_m);
  return absl::OkStatus();
}

// A one-line progress bar on a terminal; a line every tenth of the run otherwise.
class Progress {
 public:
  explicit Progress(size_t total) : total_(total), tty_(isatty(STDERR_FILENO) != 0) {}
  void Update(size_t done, double seconds, bool final = false) {
    const auto now = std::chrono::steady_clock::now();
    const size_t tenth = std::max<size_t>(1, total_ / 10);
    if (tty_) {
      if (!final && now - last_ < std::chrono::milliseconds(200)) return;
    } else if (!final && done / tenth == last_tenth_) {
      return;
    }
    last_ = now;
    last_tenth_ = done / tenth;
    const int width = 30;
    const int filled = total_ ? static_cast<int>(width * done / total_) : width;
    std::fprintf(stderr, "%s[%s%s] %zu/%zu scans, %.1f scans/s%s", tty_ ? "\r" : "",
                 std::string(filled, '#').c_str(), std::string(width - filled, ' ').c_str(), done,
                 total_, seconds > 0 ? done / seconds : 0.0, tty_ && !final ? "" : "\n");
    std::fflush(stderr);
  }

 private:
  size_t total_;
  bool tty_;
  std::chrono::steady_clock::time_point last_{};
  size_t last_tenth_ = static_cast<size_t>(-1);
};

// A pose from the frontend as a node for graph::WriteTum (exact nanosecond stamps).
graph::Node TumNode(int64_t stamp_ns, const v1::Pose& pose) {
  graph::Node n;
  n.stamp_ns = stamp_ns;
  auto T = wire::FromProto(pose, "pose");
  if (T.ok()) n.T_map_node = *T;
  return n;
}

// What streaming the scans through the frontend gave back.
struct StreamTally {
  size_t sent = 0, skipped = 0, results = 0;
  size_t keyframes = 0, degenerate = 0, rejected = 0, loop_candidates = 0, loops_verified = 0;
  // Stamps that step back or repeat the previous scan's: real logs have them (clock jitter);
  // the scans go as recorded, in the source's order, and are counted.
  size_t stamps_stepping_back = 0, stamps_repeated = 0;
  std::map<std::string, size_t> loop_refusals;  // by reason, numbers stripped
  double registration_s = 0.0;
  double stream_s = 0.0;
  std::vector<graph::Node> odometry_poses;  // the frontend's odometry estimate of each scan
};

// The frontend's answer to one scan, added to the tally.
void Count(const v1::ScanResult& result, StreamTally* tally) {
  ++tally->results;
  tally->keyframes += result.new_keyframe() ? 1 : 0;
  for (const v1::LoopClosure& l : result.loop_closures()) {
    ++tally->loop_candidates;
    tally->loops_verified += l.verified() ? 1 : 0;
    if (!l.verified()) {
      std::string reason = l.reason();
      reason.erase(std::remove_if(reason.begin(), reason.end(), [](char c) { return std::isdigit(c) || c == '.'; }),
                   reason.end());
      ++tally->loop_refusals[reason];
    }
  }
  if (result.has_registration()) {
    tally->degenerate += result.registration().degenerate() ? 1 : 0;
    tally->rejected += result.registration().accepted() ? 0 : 1;
    tally->registration_s += result.registration().seconds();
  }
}

// Streams the first `total` scans: a writer thread paces and sends them, this thread reads the
// results. Fails on a source error, the stream's end or a missing answer.
absl::StatusOr<StreamTally> StreamScans(const ReplayArgs& args, const io::ScanSource& source,
                                        const std::string& trajectory, size_t total, v1::Frontend::Stub& stub) {
  const auto start = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  grpc::ClientContext context;
  auto stream = stub.StreamScans(&context);
  std::atomic<size_t> sent{0}, skipped{0}, stepping_back{0}, repeated{0};
  absl::Status source_error;
  // Each scan's stamp, written by the writer before it sends the scan, read once its result is
  // back (atomics: the two threads share no lock).
  std::unique_ptr<std::atomic<int64_t>[]> stamps(new std::atomic<int64_t>[total]);
  for (size_t k = 0; k < total; ++k) stamps[k] = 0;
  std::thread writer([&] {
    int64_t first_stamp = 0, previous_stamp = 0;
    for (size_t k = 0; k < total; ++k) {
      auto scan = source.Read(k);
      if (!scan.ok()) {
        source_error = scan.status();
        break;
      }
      if (scan->points.size() < args.min_points) {
        ++skipped;  // the frontend would refuse it; it gets no pose
        continue;
      }
      if (sent == 0) {
        first_stamp = scan->stamp_ns;
      } else if (scan->stamp_ns < previous_stamp) {
        ++stepping_back;
      } else if (scan->stamp_ns == previous_stamp) {
        ++repeated;
      }
      previous_stamp = scan->stamp_ns;
      stamps[k] = scan->stamp_ns;
      if (args.rate > 0) {
        const double wait_s = (scan->stamp_ns - first_stamp) * 1e-9 / args.rate - elapsed();
        if (wait_s > 0) std::this_thread::sleep_for(std::chrono::duration<double>(wait_s));
      }
      v1::Scan message;
      if (auto s = BuildScan(args, source, trajectory, k, *scan, &message); !s.ok()) {
        source_error = s;
        break;
      }
      if (!stream->Write(message)) break;  // the stream ended; Finish says why
      ++sent;
    }
    stream->WritesDone();
  });

  Progress progress(total);
  StreamTally tally;
  v1::ScanResult result;
  while (stream->Read(&result)) {
    if (result.scan_id() < total) {
      tally.odometry_poses.push_back(TumNode(stamps[result.scan_id()].load(), result.t_map_base()));
    }
    Count(result, &tally);
    progress.Update(tally.results + skipped, elapsed());
  }
  writer.join();
  const grpc::Status status = stream->Finish();
  tally.stream_s = elapsed();
  tally.sent = sent;
  tally.skipped = skipped;
  tally.stamps_stepping_back = stepping_back;
  tally.stamps_repeated = repeated;
  progress.Update(tally.results + tally.skipped, tally.stream_s, true);
  if (!source_error.ok()) return source_error;
  if (!status.ok()) return absl::UnavailableError("frontend: " + status.error_message());
  if (tally.results != tally.sent) {
    return absl::DataLossError(absl::StrFormat("frontend answered %zu of %zu scans", tally.results, tally.sent));
  }
  return tally;
}

// Has the frontend deliver everything to the backend (and relax the map, unless told not to).
absl::StatusOr<v1::FlushResponse> FlushMap(const ReplayArgs& args, v1::Frontend::Stub& stub) {
  v1::FlushRequest flush;
  flush.set_map(args.map);
  flush.set_optimize(args.optimize);
  flush.set_timeout_s(120);
  v1::FlushResponse flushed;
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(600));
  const grpc::Status s = stub.Flush(&context, flush, &flushed);
  if (!s.ok()) return absl::UnavailableError("frontend flush: " + s.error_message());
  return flushed;
}

// Writes --out (the optimised pose of every scan), --odometry-out and --graph-out.
absl::Status WriteOutputs(const ReplayArgs& args, const v1::GetScanPosesResponse& poses, const StreamTally& tally) {
  std::vector<graph::Node> scan_poses;  // the source's own stamps, exact to the nanosecond
  for (const v1::ScanPose& p : poses.poses()) scan_poses.push_back(TumNode(p.stamp_ns(), p.t_map_base()));
  if (!args.out.empty()) {
    const std::string tum = "# stamp x y z qx qy qz qw (T_map_base, optimised keyframes)\n" + graph::WriteTum(scan_poses);
    if (auto s = graph::WriteTextFile(args.out, tum); !s.ok()) return s;
  }
  if (!args.odometry_out.empty()) {
    const std::string tum = "# stamp x y z qx qy qz qw (T_map_base, the frontend's odometry)\n" +
                            graph::WriteTum(tally.odometry_poses);
    if (auto s = graph::WriteTextFile(args.odometry_out, tum); !s.ok()) return s;
  }
  if (!args.graph_out.empty()) {
    // The backend's graph: the frontend owns scans, the server owns graphs.
    auto backend = client::PoseGraphClient::Connect(client::AddressOfMap(args.backend, args.map));
    if (!backend.ok()) return backend.status();
    v1::ExportGraphRequest request;
    request.set_map(args.map);
    request.set_format(v1::EXPORT_FORMAT_G2O);
    auto text = (*backend)->Export(request);
    if (!text.ok()) return absl::Status(text.status().code(), "backend export: " + std::string(text.status().message()));
    if (auto s = graph::WriteTextFile(args.graph_out, *text); !s.ok()) return s;
  }
  return absl::OkStatus();
}

nlohmann::json Report(const ReplayArgs& args, const std::string& trajectory, const StreamTally& tally,
                      const v1::FlushResponse& flushed, const v1::GetScanPosesResponse& poses, double seconds) {
  size_t optimized = 0;
  for (const v1::ScanPose& p : poses.poses()) optimized += p.optimized() ? 1 : 0;
  return {{"source", args.recording.path},
          {"map", args.map},
          {"trajectory", trajectory},
          {"scans", tally.results},
          {"skipped", tally.skipped},
          {"skipped_reason", absl::StrFormat("fewer than %zu points", args.min_points)},
          {"stamps_stepping_back", tally.stamps_stepping_back},
          {"stamps_repeated", tally.stamps_repeated},
          {"keyframes", tally.keyframes},
          {"degenerate", tally.degenerate},
          {"prediction_used", tally.rejected},
          {"loop_candidates", tally.loop_candidates},
          {"loops_verified", tally.loops_verified},
          {"loops_rejected_by_backend", flushed.rejected_edge_ids_size()},
          {"loop_refusals", tally.loop_refusals},
          {"rejected_edge_ids", std::vector<uint64_t>(flushed.rejected_edge_ids().begin(), flushed.rejected_edge_ids().end())},
          {"stream_seconds", tally.stream_s},
          {"scans_per_second", tally.results / std::max(tally.stream_s, 1e-9)},
          {"registration_ms_mean", 1e3 * tally.registration_s / std::max<size_t>(1, tally.results - 1)},
          {"nodes_delivered", flushed.nodes_delivered()},
          {"edges_delivered", flushed.edges_delivered()},
          {"optimized", flushed.optimized()},
          {"revision", flushed.revision()},
          {"final_chi2", flushed.final_chi2()},
          {"optimize_seconds", flushed.seconds()},
          {"poses", poses.poses_size()},
          {"poses_optimized", optimized},
          {"seconds", seconds}};
}

int RunReplay(const ReplayArgs& args) {
  const auto start = std::chrono::steady_clock::now();
  auto opened = OpenRecording(args.recording);
  if (!opened.ok()) return Fail(std::string(opened.status().message()));
  const io::ScanSource& source = **opened;
  if (args.list) return ListSource(source);
  for (const std::string& note : source.notes()) std::fprintf(stderr, "%s\n", note.c_str());
  const std::string trajectory = args.trajectory.empty() ? source.name() : args.trajectory;
  size_t total = source.size();
  if (args.max_scans > 0) total = std::min<size_t>(total, static_cast<size_t>(args.max_scans));

  const std::string frontend = client::AddressOfMap(args.frontend, args.map);
  auto stub = client::ConnectFrontend(frontend);
  if (!stub) return Fail("cannot connect to the frontend at " + frontend);
  auto tally = StreamScans(args, source, trajectory, total, *stub);
  if (!tally.ok()) return Fail(std::string(tally.status().message()));
  auto flushed = FlushMap(args, *stub);
  if (!flushed.ok()) return Fail(std::string(flushed.status().message()));

  v1::GetScanPosesRequest poses_request;
  poses_request.set_map(args.map);
  poses_request.set_trajectory(trajectory);
  v1::GetScanPosesResponse poses;
  {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    const grpc::Status s = stub->GetScanPoses(&context, poses_request, &poses);
    if (!s.ok()) return Fail("frontend poses: " + s.error_message());
  }
  if (auto s = WriteOutputs(args, poses, *tally); !s.ok()) return Fail(std::string(s.message()));

  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf(
      "replayed %zu scans of %s (%zu skipped with fewer than %zu points) in %.2f s: %.1f scans/s, "
      "%zu keyframes, %zu degenerate, %zu registrations replaced by the prediction; "
      "%zu loop-closure candidates, %zu verified, %d rejected by the backend; "
      "backend revision %llu%s%s%s\n",
      tally->results, trajectory.c_str(), tally->skipped, args.min_points, tally->stream_s,
      tally->results / std::max(tally->stream_s, 1e-9), tally->keyframes, tally->degenerate, tally->rejected,
      tally->loop_candidates, tally->loops_verified, flushed->rejected_edge_ids_size(),
      static_cast<unsigned long long>(flushed->revision()),
      tally->stamps_stepping_back + tally->stamps_repeated == 0
          ? ""
          : absl::StrFormat("; %zu stamps stepped back and %zu repeated the previous scan's (sent as recorded)",
                            tally->stamps_stepping_back, tally->stamps_repeated)
                .c_str(),
      args.out.empty() ? "" : "; wrote ", args.out.c_str());
  if (!args.report.empty()) {
    const nlohmann::json report = Report(args, trajectory, *tally, *flushed, poses, seconds);
    if (auto s = graph::WriteTextFile(args.report, report.dump(2) + "\n"); !s.ok()) return Fail(std::string(s.message()));
  }
  return 0;
}

struct LoopsArgs {
  std::string frontend = "127.0.0.1:50052";
  std::string map;
  std::string trajectory;
  bool all = false;
};

int RunLoops(const LoopsArgs& args) {
  const std::string frontend = client::AddressOfMap(args.frontend, args.map);
  auto stub = client::ConnectFrontend(frontend);
  if (!stub) return Fail("cannot connect to the frontend at " + frontend);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  v1::GetLoopClosuresRequest request;
  request.set_map(args.map);
  request.set_trajectory(args.trajectory);
  v1::GetLoopClosuresResponse response;
  const grpc::Status s = stub->GetLoopClosures(&context, request, &response);
  if (!s.ok()) return Fail("frontend: " + s.error_message());
  for (const v1::LoopClosure& c : response.closures()) {
    const bool accepted = c.verified() && !c.rejected_by_backend();
    if (!args.all && !accepted) continue;
    // Node ids carry the keyframe's scan id in their low 40 bits.
    constexpr uint64_t kScanBits = (uint64_t{1} << 40) - 1;
    const std::string surfaces =
        c.has_surface_agreement() ? absl::StrFormat(", %.2f on its surfaces", c.surface_agreement()) : "";
    std::printf("%s %llu (scan %llu) -> %llu (scan %llu)  %s  distance %.2f m, view overlap %.2f, "
                "registered overlap %.2f, rmse %.3f m%s%s%s\n",
                c.trajectory().c_str(), static_cast<unsigned long long>(c.from_node_id()),
                static_cast<unsigned long long>(c.from_node_id() & kScanBits),
                static_cast<unsigned long long>(c.to_node_id()),
                static_cast<unsigned long long>(c.to_node_id() & kScanBits),
                accepted ? "accepted" : c.verified() ? "rejected by the backend" : "refused",
                c.distance_m(), c.view_overlap(), c.registered_overlap(), c.rmse_m(), surfaces.c_str(),
                c.reason().empty() ? "" : ": ", c.reason().c_str());
  }
  std::printf("%llu candidates, %llu verified, %llu rejected by the backend's relaxation\n",
              static_cast<unsigned long long>(response.candidates()),
              static_cast<unsigned long long>(response.verified()),
              static_cast<unsigned long long>(response.rejected_by_backend()));
  return 0;
}

}  // namespace

void AddLoopsCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<LoopsArgs>();
  CLI::App* cmd = app->add_subcommand("loops", RemoteCommandDescription("loops"));
  cmd->add_option("map", args->map)->required();
  cmd->add_option("--trajectory", args->trajectory, "one trajectory (default: all)");
  cmd->add_option("--frontend", args->frontend, "tether-frontend HOST:PORT (or A,B,... by map shard)");
  cmd->add_flag("--all", args->all, "also the candidates refused or rejected, with the reason");
  cmd->callback([args, action] { *action = [args] { return RunLoops(*args); }; });
}

void AddReplayCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<ReplayArgs>();
  CLI::App* cmd = app->add_subcommand("replay", RemoteCommandDescription("replay"));
  AddRecordingOptions(cmd, &args->recording, "send no odometry");
  cmd->add_option("--frontend", args->frontend, "tether-frontend HOST:PORT (or A,B,... by map shard)");
  cmd->add_option("--map", args->map, "map to build");
  cmd->add_option("--trajectory", args->trajectory, "trajectory name (default: the source's)");
  cmd->add_option("--out", args->out, "TUM file: the optimised pose of every scan");
  cmd->add_option("--odometry-out", args->odometry_out,
                  "TUM file: every scan's odometry estimate, before relaxation");
  cmd->add_option("--graph-out", args->graph_out,
                  "g2o file: the relaxed graph, exported from the backend (needs --backend)");
  cmd->add_option("--backend", args->backend, "tether-server HOST:PORT (or A,B,... by map shard), for --graph-out");
  cmd->add_option("--report", args->report, "JSON summary");
  cmd->add_option("--rate", args->rate, "playback speed relative to the recording (0: unpaced)")
      ->check(CLI::Range(0.0, 1000.0));
  cmd->add_flag("--compress", args->compress, "zstd-compress point clouds on the wire");
  cmd->add_flag("!--no-optimize", args->optimize, "deliver to the backend without relaxing");
  cmd->add_option("--max-scans", args->max_scans)->check(CLI::Range(0, 100000000));
  cmd->add_flag("!--no-loop-closure", args->loop_closure, "odometry only for this trajectory");
  cmd->add_option("--loop-sample", args->loop_sample, "S: candidates are every S-th keyframe")
      ->check(CLI::Range(0u, 1000u));
  cmd->add_option("--loop-distance", args->loop_distance_m, "E: largest candidate distance, m")
      ->check(CLI::Range(0.0, 1000.0));
  cmd->add_option("--loop-overlap", args->loop_overlap,
                  "O: smallest estimated view overlap (negative: no filter)")
      ->check(CLI::Range(-1.0, 1.0));
  cmd->add_option("--loop-separation", args->loop_separation_m, "path between candidates, m")
      ->check(CLI::Range(0.0, 1e6));
  cmd->add_flag("--list", args->list, "print what the source holds (scans, stamps, extrinsic) and stop");
  cmd->callback([args, action] { *action = [args] { return RunReplay(*args); }; });
}

}  // namespace tether::cli
