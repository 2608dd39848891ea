#include "rpc/wire.h"

#include <cmath>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "common/io/zstd_codec.h"

namespace tether::wire {

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), std::string(status.message()));
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

absl::StatusOr<Pose3> FromProto(const v1::Pose& pose, const char* what) {
  const Eigen::Vector3d t(pose.x(), pose.y(), pose.z());
  const Eigen::Quaterniond q(pose.qw(), pose.qx(), pose.qy(), pose.qz());
  if (!t.allFinite() || !q.coeffs().allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": pose is not finite"));
  }
  const double norm = q.norm();
  if (std::abs(norm - 1.0) > 1e-3) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, ": quaternion norm ", norm, " is not 1 (set qw = 1 for no rotation)"));
  }
  return Pose3{q.normalized(), t};
}

void ToProto(const Pose3& pose, v1::Pose* out) {
  out->set_x(pose.translation.x());
  out->set_y(pose.translation.y());
  out->set_z(pose.translation.z());
  out->set_qx(pose.rotation.x());
  out->set_qy(pose.rotation.y());
  out->set_qz(pose.rotation.z());
  out->set_qw(pose.rotation.w());
}

void ToProto(const graph::Edge& e, v1::Edge* out) {
  out->set_id(e.id);
  out->set_from_id(e.from_id);
  out->set_to_id(e.to_id);
  out->set_kind(static_cast<v1::EdgeKind>(static_cast<int>(e.kind)));
  ToProto(e.T_from_to, out->mutable_t_from_to());
  out->mutable_information()->mutable_values()->Add(e.information.data(),
                                                    e.information.data() + e.information.size());
}

absl::Status PackPointCloud(const std::vector<Eigen::Vector3f>& points,
                            const std::vector<float>& time_offsets_s, bool compress,
                            v1::PointCloud* out) {
  const bool timed = !time_offsets_s.empty();
  if (timed && time_offsets_s.size() != points.size()) {
    return absl::InvalidArgumentError("one time offset per point is needed");
  }
  const size_t stride = (timed ? 4 : 3) * sizeof(float);
  std::string raw(points.size() * stride, '\0');
  for (size_t i = 0; i < points.size(); ++i) {
    std::memcpy(&raw[i * stride], points[i].data(), 3 * sizeof(float));
    if (timed) std::memcpy(&raw[i * stride + 3 * sizeof(float)], &time_offsets_s[i], sizeof(float));
  }
  out->set_point_count(static_cast<uint32_t>(points.size()));
  out->set_has_time(timed);
  out->set_has_intensity(false);
  if (compress) {
    auto packed = io::ZstdCompress(raw);
    if (!packed.ok()) return packed.status();
    out->set_data(std::move(*packed));
    out->set_compression(v1::COMPRESSION_ZSTD);
  } else {
    out->set_data(std::move(raw));
    out->set_compression(v1::COMPRESSION_NONE);
  }
  return absl::OkStatus();
}

absl::StatusOr<graph::Node> FromProto(const v1::Node& node) {
  graph::Node n;
  n.id = node.id();
  n.trajectory = node.trajectory();
  n.stamp_ns = node.stamp_ns();
  if (!node.has_t_map_node()) {
    return absl::InvalidArgumentError(absl::StrCat("node ", n.id, ": T_map_node is missing"));
  }
  const std::string what = absl::StrCat("node ", n.id);
  auto pose = FromProto(node.t_map_node(), what.c_str());
  if (!pose.ok()) return pose.status();
  n.T_map_node = *pose;
  return n;
}

absl::StatusOr<graph::Edge> FromProto(const v1::Edge& edge) {
  graph::Edge e;
  e.id = edge.id();
  e.from_id = edge.from_id();
  e.to_id = edge.to_id();
  const std::string what = absl::StrCat("edge ", e.id);
  switch (edge.kind()) {
    case v1::EDGE_KIND_ODOMETRY:
      e.kind = graph::EdgeKind::kOdometry;
      break;
    case v1::EDGE_KIND_LOOP:
      e.kind = graph::EdgeKind::kLoop;
      break;
    case v1::EDGE_KIND_INTER_ROBOT:
      e.kind = graph::EdgeKind::kInterRobot;
      break;
    case v1::EDGE_KIND_PRIOR:
      e.kind = graph::EdgeKind::kPrior;
      break;
    default:
      return absl::InvalidArgumentError(absl::StrCat(what, ": kind is unspecified or unknown"));
  }
  if (!edge.has_t_from_to()) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": T_from_to is missing"));
  }
  auto pose = FromProto(edge.t_from_to(), what.c_str());
  if (!pose.ok()) return pose.status();
  e.T_from_to = *pose;
  const int count = edge.information().values_size();
  if (count != 9 && count != 36) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, ": information needs 36 values (6x6) or 9 values (planar 3x3), got ", count));
  }
  const int dim = count == 9 ? 3 : 6;
  e.information.resize(dim, dim);
  for (int r = 0; r < dim; ++r)
    for (int c = 0; c < dim; ++c) e.information(r, c) = edge.information().values(r * dim + c);
  e.planar = dim == 3;
  return e;
}

}  // namespace tether::wire
