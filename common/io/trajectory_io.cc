#include "common/io/trajectory_io.h"

#include <bzlib.h>

#include <charconv>
#include <cmath>
#include <algorithm>
#include <fstream>
#include <optional>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "common/io/file_io.h"
#include <Eigen/SVD>

namespace tether::io {
namespace {

// Line-by-line tokenizer over a text buffer, tracking the line number for errors.
class LineReader {
 public:
  LineReader(std::string_view text, std::string_view source)
      : text_(text.data(), text.size()), source_(source) {}

  // Next non-blank, non-comment line split into tokens; false at the end.
  bool Next(std::vector<absl::string_view>* tokens) {
    while (offset_ < text_.size()) {
      size_t end = text_.find('\n', offset_);
      if (end == absl::string_view::npos) end = text_.size();
      const absl::string_view line = text_.substr(offset_, end - offset_);
      offset_ = end + 1;
      ++line_number_;
      tokens->clear();
      size_t i = 0;
      while (i < line.size()) {
        while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
        const size_t start = i;
        while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
        if (i > start) tokens->push_back(line.substr(start, i - start));
      }
      if (!tokens->empty() && (*tokens)[0][0] != '#') return true;
    }
    return false;
  }

  absl::Status Error(absl::string_view what) const {
    return absl::InvalidArgumentError(absl::StrCat(source_, ":", line_number_, ": ", what));
  }

  // Parses tokens[first, first + count) as finite doubles.
  absl::Status Numbers(const std::vector<absl::string_view>& tokens, size_t first, size_t count,
                       double* out) const {
    if (tokens.size() < first + count) {
      return Error(absl::StrCat("expected at least ", first + count, " fields, found ",
                                tokens.size()));
    }
    for (size_t k = 0; k < count; ++k) {
      const absl::string_view t = tokens[first + k];
      const auto [ptr, ec] = std::from_chars(t.data(), t.data() + t.size(), out[k]);
      if (ec != std::errc() || ptr != t.data() + t.size() || !std::isfinite(out[k])) {
        return Error(absl::StrCat("field ", first + k + 1, " '", t, "' is not a finite number"));
      }
    }
    return absl::OkStatus();
  }

  size_t line_number() const { return line_number_; }

 private:
  absl::string_view text_;
  std::string source_;
  size_t offset_ = 0;
  size_t line_number_ = 0;
};

Pose3 PlanarPose(double x, double y, double theta) { return PoseFromPlanar(x, y, theta); }

}  // namespace

Eigen::Quaterniond QuaternionFromRpy(double roll, double pitch, double yaw) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                            Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                            Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .normalized();
}

Eigen::Vector3d RpyFromQuaternion(const Eigen::Quaterniond& q) {
  const Eigen::Matrix3d R = q.toRotationMatrix();
  const double pitch = std::asin(std::clamp(-R(2, 0), -1.0, 1.0));
  const double roll = std::atan2(R(2, 1), R(2, 2));
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  return {roll, pitch, yaw};
}

absl::StatusOr<Trajectory> ReadTum(std::string_view text, std::string_view source) {
  LineReader reader(text, source);
  std::vector<absl::string_view> tokens;
  Trajectory out;
  while (reader.Next(&tokens)) {
    if (tokens.size() != 8) {
      return reader.Error(absl::StrCat("a TUM line has 8 fields, found ", tokens.size()));
    }
    double v[8];
    if (auto s = reader.Numbers(tokens, 0, 8, v); !s.ok()) return s;
    Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (q.norm() < 1e-6) return reader.Error("quaternion has zero norm");
    out.push_back({v[0], Pose3{q.normalized(), Eigen::Vector3d(v[1], v[2], v[3])}});
  }
  if (out.empty()) return absl::InvalidArgumentError(absl::StrCat(std::string(source), ": no poses"));
  return out;
}

std::string FormatKittiPose(const Pose3& T) {
  const Eigen::Matrix3d R = T.rotation.toRotationMatrix();
  std::string line;
  char buffer[32];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) {
      const double v = c < 3 ? R(r, c) : T.translation[r];
      const auto result = std::to_chars(buffer, buffer + sizeof buffer, v);
      if (!line.empty()) line += ' ';
      line.append(buffer, result.ptr);
    }
  }
  return line;
}

absl::StatusOr<Trajectory> ReadKitti(std::string_view text, std::string_view source,
                                     std::string_view times) {
  std::vector<double> stamps;
  if (!times.empty()) {
    LineReader times_reader(times, absl::StrCat(std::string(source), " times"));
    std::vector<absl::string_view> tokens;
    while (times_reader.Next(&tokens)) {
      double t;
      if (auto s = times_reader.Numbers(tokens, 0, 1, &t); !s.ok()) return s;
      stamps.push_back(t);
    }
  }
  LineReader reader(text, source);
  std::vector<absl::string_view> tokens;
  Trajectory out;
  while (reader.Next(&tokens)) {
    if (tokens.size() != 12) {
      return reader.Error(absl::StrCat("a KITTI line has 12 fields, found ", tokens.size()));
    }
    double v[12];
    if (auto s = reader.Numbers(tokens, 0, 12, v); !s.ok()) return s;
    Eigen::Matrix3d R;
    R << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
    // Re-orthonormalise: the files carry 7 significant digits.
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
    R = svd.matrixU() * svd.matrixV().transpose();
    if (R.determinant() < 0) return reader.Error("rotation has a negative determinant");
    const size_t index = out.size();
    if (!stamps.empty() && index >= stamps.size()) {
      return reader.Error("more poses than timestamps");
    }
    out.push_back({stamps.empty() ? static_cast<double>(index) : stamps[index],
                   Pose3{Eigen::Quaterniond(R).normalized(), Eigen::Vector3d(v[3], v[7], v[11])}});
  }
  if (out.empty()) return absl::InvalidArgumentError(absl::StrCat(std::string(source), ": no poses"));
  if (!stamps.empty() && stamps.size() != out.size()) {
    return absl::InvalidArgumentError(absl::StrCat(std::string(source), ": ", out.size(), " poses but ",
                                                   stamps.size(), " timestamps"));
  }
  return out;
}

namespace {

// A FLASER line gives ranges only. With a field of view from a PARAM the beams span it evenly,
// centred on the heading. Without one, the beams are those of CARMEN's own reader, which wrote
// the Freiburg logs and whose geometry their ground-truth relations assume: it guesses a SICK
// LMS from the beam count, 181 or 180 beams 1 degree apart, 361 or 360 beams 0.5 degrees
// apart, the first at -90 degrees (180 beams are the 181 of a half turn with the last left
// out; spreading them over 180 degrees instead stretches the scan by up to one beam step at
// its left end, 17 cm at 10 m).
void SetFlaserBeams(size_t n, std::optional<double> fov_param_rad, LaserScan* scan) {
  scan->start_angle_rad = -M_PI / 2.0;
  if (fov_param_rad) {
    scan->start_angle_rad = -*fov_param_rad / 2.0;
    scan->angular_step_rad = n > 1 ? *fov_param_rad / static_cast<double>(n - 1) : 0.0;
  } else if (n == 180 || n == 181) {
    scan->angular_step_rad = M_PI / 180.0;
  } else if (n == 360 || n == 361) {
    scan->angular_step_rad = M_PI / 360.0;
  } else if (n == 400 || n == 401) {
    // The LMS's 100-degree mode, 0.25 degrees apart; centred on the heading as the sensor
    // sweeps it (CARMEN's guess keeps the -90 degree start here too).
    scan->angular_step_rad = M_PI / 720.0;
    scan->start_angle_rad = -M_PI * 50.0 / 180.0;
  } else {
    scan->angular_step_rad = n > 1 ? M_PI / static_cast<double>(n - 1) : 0.0;
  }
}

}  // namespace

absl::StatusOr<CarmenLog> ReadCarmen(std::string_view text, std::string_view source) {
  LineReader reader(text, source);
  std::vector<absl::string_view> tokens;
  CarmenLog log;
  std::optional<double> fov_param_rad;  // FLASER: the field of view a PARAM states
  while (reader.Next(&tokens)) {
    const absl::string_view tag = tokens[0];
    if (tag == "PARAM") {
      if (tokens.size() < 3) return reader.Error("PARAM needs a name and a value");
      log.params[std::string(tokens[1])] = std::string(tokens[2]);
      if (tokens[1] == "laser_front_laser_fov" || tokens[1] == "laser_fov") {
        double deg;
        if (auto s = reader.Numbers(tokens, 2, 1, &deg); !s.ok()) return s;
        fov_param_rad = deg * M_PI / 180.0;
      }
    } else if (tag == "ODOM") {
      double v[7];
      if (auto s = reader.Numbers(tokens, 1, 6, v); !s.ok()) return s;
      if (auto s = reader.Numbers(tokens, 7, 1, v + 6); !s.ok()) return s;
      log.odometry.push_back({v[6], PlanarPose(v[0], v[1], v[2])});
    } else if (tag == "FLASER") {
      double n_value;
      if (auto s = reader.Numbers(tokens, 1, 1, &n_value); !s.ok()) return s;
      if (n_value < 1 || n_value > 100000 || n_value != std::floor(n_value)) {
        return reader.Error("FLASER reading count is not a positive integer");
      }
      const size_t n = static_cast<size_t>(n_value);
      std::vector<double> values(n + 7);
      if (auto s = reader.Numbers(tokens, 2, n + 6, values.data()); !s.ok()) return s;
      if (auto s = reader.Numbers(tokens, 2 + n + 6, 1, values.data() + n + 6); !s.ok()) return s;
      LaserScan scan;
      scan.ranges_m.assign(values.begin(), values.begin() + n);
      scan.T_world_laser = PlanarPose(values[n], values[n + 1], values[n + 2]);
      scan.T_odom_robot = PlanarPose(values[n + 3], values[n + 4], values[n + 5]);
      scan.stamp_s = values[n + 6];
      SetFlaserBeams(n, fov_param_rad, &scan);
      log.scans.push_back(std::move(scan));
    } else if (tag == "ROBOTLASER1") {
      // laser_type start_angle fov angular_res max_range accuracy remission_mode n r1..rn
      // nr rem1..rem_nr laser_x laser_y laser_theta robot_x robot_y robot_theta
      // tv rv forward_safety side_safety turn_axis ipc_timestamp hostname logger_timestamp
      double head[7];
      if (auto s = reader.Numbers(tokens, 1, 7, head); !s.ok()) return s;
      double n_value;
      if (auto s = reader.Numbers(tokens, 8, 1, &n_value); !s.ok()) return s;
      if (n_value < 1 || n_value > 100000) return reader.Error("bad ROBOTLASER1 reading count");
      const size_t n = static_cast<size_t>(n_value);
      std::vector<double> ranges(n);
      if (auto s = reader.Numbers(tokens, 9, n, ranges.data()); !s.ok()) return s;
      double nr_value;
      if (auto s = reader.Numbers(tokens, 9 + n, 1, &nr_value); !s.ok()) return s;
      if (nr_value < 0 || nr_value > 100000) return reader.Error("bad ROBOTLASER1 remission count");
      const size_t nr = static_cast<size_t>(nr_value);
      double tail[12];
      if (auto s = reader.Numbers(tokens, 10 + n + nr, 12, tail); !s.ok()) return s;
      LaserScan scan;
      scan.ranges_m.assign(ranges.begin(), ranges.end());
      scan.start_angle_rad = head[1];
      scan.angular_step_rad = head[3];
      scan.max_range_m = head[4];
      scan.T_world_laser = PlanarPose(tail[0], tail[1], tail[2]);
      scan.T_odom_robot = PlanarPose(tail[3], tail[4], tail[5]);
      scan.stamp_s = tail[11];
      log.scans.push_back(std::move(scan));
    }
    // Other messages (SYNC, TRUEPOS, RLASER, ...) carry nothing the pipeline uses.
  }
  if (log.scans.empty() && log.odometry.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(std::string(source), ": no ODOM, FLASER or ROBOTLASER1"));
  }
  return log;
}

absl::StatusOr<std::vector<Relation>> ReadRelations(std::string_view text,
                                                    std::string_view source) {
  LineReader reader(text, source);
  std::vector<absl::string_view> tokens;
  std::vector<Relation> out;
  while (reader.Next(&tokens)) {
    if (tokens.size() != 8) {
      return reader.Error(absl::StrCat("a relation has 8 fields, found ", tokens.size()));
    }
    double v[8];
    if (auto s = reader.Numbers(tokens, 0, 8, v); !s.ok()) return s;
    out.push_back({v[0], v[1],
                   Pose3{QuaternionFromRpy(v[5], v[6], v[7]), Eigen::Vector3d(v[2], v[3], v[4])}});
  }
  if (out.empty()) return absl::InvalidArgumentError(absl::StrCat(std::string(source), ": no relations"));
  return out;
}

absl::StatusOr<std::string> ReadFileMaybeCompressed(const std::string& path) {
  auto file = ReadFile(path);
  if (!file.ok()) return file.status();
  std::string raw = std::move(*file);
  if (path.size() < 4 || path.compare(path.size() - 4, 4, ".bz2") != 0) return raw;
  bz_stream stream{};
  if (BZ2_bzDecompressInit(&stream, 0, 0) != BZ_OK) {
    return absl::InternalError("bzip2: cannot initialise");
  }
  std::string out;
  char chunk[1 << 16];
  stream.next_in = raw.data();
  stream.avail_in = static_cast<unsigned>(raw.size());
  int rc = BZ_OK;
  while (rc == BZ_OK) {
    stream.next_out = chunk;
    stream.avail_out = sizeof chunk;
    rc = BZ2_bzDecompress(&stream);
    out.append(chunk, sizeof chunk - stream.avail_out);
    if (rc == BZ_OK && stream.avail_in == 0 && stream.avail_out != 0) break;  // truncated
  }
  BZ2_bzDecompressEnd(&stream);
  if (rc != BZ_STREAM_END) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not a complete bzip2 stream"));
  }
  return out;
}

absl::StatusOr<Pose3> ReadTransformFile(const std::string& path) {
  auto text = ReadFileMaybeCompressed(path);
  if (!text.ok()) return text.status();
  LineReader reader(*text, path);
  std::vector<absl::string_view> tokens;
  std::vector<double> values;
  while (reader.Next(&tokens)) {
    std::vector<double> row(tokens.size());
    if (auto s = reader.Numbers(tokens, 0, tokens.size(), row.data()); !s.ok()) return s;
    values.insert(values.end(), row.begin(), row.end());
  }
  if (values.size() != 16) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": expected 16 numbers (a 4x4 matrix), found ", values.size()));
  }
  Eigen::Matrix3d R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = values[4 * r + c];
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": the 3x3 block is not a rotation"));
  }
  return Pose3{Eigen::Quaterniond(R).normalized(), Eigen::Vector3d(values[3], values[7], values[11])};
}

bool IsCarmenLogPath(const std::string& path) {
  for (const std::string suffix : {".clf", ".clf.bz2", ".log", ".log.bz2"}) {
    if (path.size() >= suffix.size() &&
        path.compare(path.size() - suffix.size(), suffix.size(), suffix) == 0) {
      return true;
    }
  }
  return false;
}

absl::StatusOr<Trajectory> LoadTrajectory(const std::string& path, TrajectoryFormat format,
                                          const std::string& kitti_times_path) {
  auto text = ReadFileMaybeCompressed(path);
  if (!text.ok()) return text.status();
  if (format == TrajectoryFormat::kAuto) {
    if (IsCarmenLogPath(path)) {
      format = TrajectoryFormat::kCarmen;
    } else {
      // Count the fields of the first data line.
      std::istringstream lines(*text);
      std::string line;
      size_t fields = 0;
      while (std::getline(lines, line)) {
        std::istringstream words(line);
        std::string w;
        fields = 0;
        while (words >> w) ++fields;
        if (fields > 0 && line.find_first_not_of(" \t") != std::string::npos &&
            line[line.find_first_not_of(" \t")] != '#') {
          break;
        }
      }
      format = fields == 12 ? TrajectoryFormat::kKitti : TrajectoryFormat::kTum;
    }
  }
  switch (format) {
    case TrajectoryFormat::kCarmen: {
      auto log = ReadCarmen(*text, path);
      if (!log.ok()) return log.status();
      Trajectory out;
      for (const LaserScan& s : log->scans) out.push_back({s.stamp_s, s.T_odom_robot});
      if (out.empty()) out = log->odometry;
      return out;
    }
    case TrajectoryFormat::kKitti: {
      std::string times;
      if (!kitti_times_path.empty()) {
        auto t = ReadFileMaybeCompressed(kitti_times_path);
        if (!t.ok()) return t.status();
        times = *t;
      }
      return ReadKitti(*text, path, times);
    }
    default:
      return ReadTum(*text, path);
  }
}

}  // namespace tether::io
