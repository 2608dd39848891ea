#include "common/io/bundle.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/io/file_io.h"
#include "common/io/trajectory_io.h"

namespace tether::io {
namespace {

namespace fs = std::filesystem;

nlohmann::json PoseJson(const Pose3& T) {
  return {{"t", {T.translation.x(), T.translation.y(), T.translation.z()}},
          {"q_xyzw", {T.rotation.x(), T.rotation.y(), T.rotation.z(), T.rotation.w()}}};
}

absl::StatusOr<Pose3> PoseFromJson(const nlohmann::json& j) {
  const auto& t = j.at("t");
  const auto& q = j.at("q_xyzw");
  if (t.size() != 3 || q.size() != 4) return absl::InvalidArgumentError("a pose has t[3] and q_xyzw[4]");
  Pose3 T;
  T.translation = {t[0].get<double>(), t[1].get<double>(), t[2].get<double>()};
  T.rotation = Eigen::Quaterniond(q[3].get<double>(), q[0].get<double>(), q[1].get<double>(), q[2].get<double>());
  if (!IsFinitePose(T)) return absl::InvalidArgumentError("a pose is not finite or not unit");
  return T;
}

std::string ScanFile(size_t index) { return absl::StrFormat("scans/%06d.ply", index); }

}  // namespace

absl::StatusOr<BundleWriter> BundleWriter::Create(const std::string& dir, BundleInfo info) {
  std::error_code ec;
  if (fs::exists(fs::path(dir) / "meta.json", ec)) {
    return absl::AlreadyExistsError(absl::StrCat(dir, ": already holds a bundle (meta.json)"));
  }
  fs::create_directories(fs::path(dir) / "scans", ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat(dir, ": cannot create: ", ec.message()));
  return BundleWriter(dir, std::move(info));
}

absl::Status BundleWriter::AddTrajectory(const std::string& name, const BundleTrajectory& t) {
  auto [it, inserted] = info_.trajectories.emplace(name, t);
  if (!inserted && (it->second.planar != t.planar || it->second.T_base_sensor != t.T_base_sensor)) {
    return absl::InvalidArgumentError(absl::StrCat("trajectory '", name, "' declared twice differently"));
  }
  return absl::OkStatus();
}

absl::Status BundleWriter::Add(const BundleEntry& entry, const PointCloud& cloud_sensor) {
  if (!info_.trajectories.count(entry.trajectory)) {
    return absl::InvalidArgumentError(absl::StrCat("scan of unknown trajectory '", entry.trajectory, "'"));
  }
  PointCloud cloud = cloud_sensor;
  cloud.stamp_ns = entry.stamp_ns;
  if (auto s = WritePly((fs::path(dir_) / ScanFile(entries_.size())).string(), cloud); !s.ok()) return s;
  entries_.push_back(entry);
  return absl::OkStatus();
}

absl::Status BundleWriter::Finish() {
  std::string poses, times;
  nlohmann::json scans = nlohmann::json::array();
  for (const BundleEntry& e : entries_) {
    absl::StrAppend(&poses, FormatKittiPose(e.T_map_sensor), "\n");
    const int64_t s = e.stamp_ns / 1'000'000'000, ns = e.stamp_ns % 1'000'000'000;
    absl::StrAppendFormat(&times, "%s%d.%09d\n", e.stamp_ns < 0 && s == 0 ? "-" : "", s, ns < 0 ? -ns : ns);
    scans.push_back({{"trajectory", e.trajectory}, {"scan_id", e.scan_id}, {"stamp_ns", e.stamp_ns},
                     {"keyframe", e.keyframe}});
  }
  nlohmann::json trajectories = nlohmann::json::object();
  for (const auto& [name, t] : info_.trajectories) {
    trajectories[name] = {{"T_base_sensor", PoseJson(t.T_base_sensor)}, {"planar", t.planar}};
  }
  const nlohmann::json meta = {
      {"format", "tether-bundle"},
      {"version", 1},
      {"map", info_.map},
      {"revision", info_.revision},
      {"pose_source", info_.pose_source},
      {"points", info_.points},
      {"frames",
       {{"poses", "T_map_sensor: sensor pose in the map frame, KITTI 3x4 [R | t] per line"},
        {"scans", "sensor frame, metres"},
        {"map", "the backend map frame (REP-105 'map')"}}},
      {"files", {{"poses", "poses.txt"}, {"times", "times.txt"}, {"scans", "scans/%06d.ply"}}},
      {"trajectories", trajectories},
      {"scans", scans}};
  if (auto s = WriteFile((fs::path(dir_) / "poses.txt").string(), poses); !s.ok()) return s;
  if (auto s = WriteFile((fs::path(dir_) / "times.txt").string(), times); !s.ok()) return s;
  // meta.json last: its presence says the bundle is complete.
  return WriteFile((fs::path(dir_) / "meta.json").string(), meta.dump(1) + "\n");
}

std::string Bundle::ScanPath(size_t index) const { return (fs::path(dir) / ScanFile(index)).string(); }

absl::StatusOr<Bundle> ReadBundle(const std::string& dir) {
  Bundle bundle;
  bundle.dir = dir;
  const std::string meta_path = (fs::path(dir) / "meta.json").string();
  auto meta_text = ReadFile(meta_path);
  if (!meta_text.ok()) {
    return absl::NotFoundError(absl::StrCat(dir, ": not a bundle (no readable meta.json)"));
  }
  try {
    const nlohmann::json meta = nlohmann::json::parse(*meta_text);
    if (meta.at("format").get<std::string>() != "tether-bundle") {
      return absl::InvalidArgumentError(absl::StrCat(meta_path, ": format is not tether-bundle"));
    }
    bundle.info.map = meta.value("map", "");
    bundle.info.revision = meta.value("revision", uint64_t{0});
    bundle.info.points = meta.value("points", "full");
    bundle.info.pose_source = meta.value("pose_source", "optimized");
    for (const auto& [name, t] : meta.at("trajectories").items()) {
      auto T = PoseFromJson(t.at("T_base_sensor"));
      if (!T.ok()) return absl::InvalidArgumentError(absl::StrCat(meta_path, ": trajectory ", name, ": ", T.status().message()));
      bundle.info.trajectories[name] = {*T, t.value("planar", false)};
    }
    for (const auto& s : meta.at("scans")) {
      BundleEntry e;
      e.trajectory = s.at("trajectory").get<std::string>();
      e.scan_id = s.at("scan_id").get<uint64_t>();
      e.stamp_ns = s.at("stamp_ns").get<int64_t>();
      e.keyframe = s.value("keyframe", false);
      if (!bundle.info.trajectories.count(e.trajectory)) {
        return absl::InvalidArgumentError(absl::StrCat(meta_path, ": scan of unknown trajectory '", e.trajectory, "'"));
      }
      bundle.entries.push_back(std::move(e));
    }
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(meta_path, ": ", e.what()));
  }
  const std::string poses_path = (fs::path(dir) / "poses.txt").string();
  auto poses_text = ReadFile(poses_path);
  if (!poses_text.ok()) return poses_text.status();
  auto poses = ReadKitti(*poses_text, poses_path);
  if (!poses.ok()) return poses.status();
  if (poses->size() != bundle.entries.size()) {
    return absl::InvalidArgumentError(absl::StrCat(poses_path, ": ", poses->size(), " poses for ",
                                                   bundle.entries.size(), " scans in meta.json"));
  }
  for (size_t i = 0; i < poses->size(); ++i) bundle.entries[i].T_map_sensor = (*poses)[i].T_world_body;
  return bundle;
}

absl::StatusOr<PointCloud> ReadBundleScan(const Bundle& bundle, size_t index) {
  if (index >= bundle.entries.size()) return absl::OutOfRangeError("no such scan in the bundle");
  return ReadPly(bundle.ScanPath(index));
}

}  // namespace tether::io
