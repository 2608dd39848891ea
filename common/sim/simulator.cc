#include "common/sim/simulator.h"

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/io/ply_io.h"
#include "common/sim/scenario.h"

namespace tether::sim {
namespace {

namespace fs = std::filesystem;

// SplitMix64: decorrelated seeds for each (robot, scan, column), so that noise does not
// depend on how columns are split between threads.
uint64_t Mix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

struct TimedPose {
  double t;
  double x, y, yaw;
};

// Unicycle following the waypoints at 100 Hz: turn in place when the heading error exceeds
// 30 degrees, else drive at `speed` with proportional heading control.
std::vector<TimedPose> Drive(const std::vector<Eigen::Vector2d>& route, double speed,
                             double max_seconds) {
  constexpr double dt = 0.01, max_turn_rate = 1.2;  // rad/s
  std::vector<TimedPose> path;
  if (route.size() < 2) return path;
  double x = route[0].x(), y = route[0].y();
  double yaw = std::atan2(route[1].y() - y, route[1].x() - x);
  double t = 0.0;
  path.push_back({t, x, y, yaw});
  for (size_t w = 1; w < route.size() && t < max_seconds; ++w) {
    for (int guard = 0; guard < 1000000 && t < max_seconds; ++guard) {
      const double dx = route[w].x() - x, dy = route[w].y() - y;
      const double dist = std::hypot(dx, dy);
      if (dist < 0.05) break;
      const double error = WrapAngle(std::atan2(dy, dx) - yaw);
      const double turn = std::clamp(3.0 * error, -max_turn_rate, max_turn_rate);
      yaw = WrapAngle(yaw + turn * dt);
      if (std::abs(error) < 0.5) {
        const double step = std::min(speed * dt, dist);
        x += step * std::cos(yaw);
        y += step * std::sin(yaw);
      }
      t += dt;
      path.push_back({t, x, y, yaw});
    }
  }
  return path;
}

// Pose at time t by linear interpolation of the 100 Hz path.
TimedPose PoseAt(const std::vector<TimedPose>& path, double t) {
  const double dt = 0.01;
  const double f = std::clamp(t / dt, 0.0, static_cast<double>(path.size() - 1));
  const size_t i = std::min(static_cast<size_t>(f), path.size() - 2);
  const double a = f - i;
  const TimedPose& p = path[i];
  const TimedPose& q = path[i + 1];
  return {t, p.x + a * (q.x - p.x), p.y + a * (q.y - p.y), p.yaw + a * WrapAngle(q.yaw - p.yaw)};
}

Pose3 ToPose(const TimedPose& p) { return PoseFromPlanar(p.x, p.y, p.yaw); }

// One scan: each column is cast from the sensor pose at its own time (a spinning sensor moves
// while it turns), and returned in the sensor frame of the scan's start.
io::PointCloud Scan(const Scenario& scenario, const LidarModel& m,
                    const std::vector<TimedPose>& path, double t0, uint64_t seed, int threads) {
  const World& world = scenario.world;
  const double period = 1.0 / m.rate_hz;
  const Pose3 T_world_sensor0 = ToPose(PoseAt(path, t0)) * m.T_base_sensor;
  const Pose3 T_sensor0_world = T_world_sensor0.Inverse();
  const int rows = m.planar ? 1 : m.beams;
  const int cols = m.columns;
  // Each column is written by one thread into its own slot, then joined in column order, so
  // the file does not depend on the thread count.
  std::vector<io::PointCloud> columns(cols);
  const int workers = std::max(1, threads);
  const auto work = [&](int part) {
    for (int c = part; c < cols; c += workers) {
      io::PointCloud& out = columns[c];
      const double frac = static_cast<double>(c) / cols;
      const double t = t0 + (m.planar ? 0.0 : frac * period);
      const Pose3 T_world_sensor = ToPose(PoseAt(path, t)) * m.T_base_sensor;
      const Pose3 T_s0_s = T_sensor0_world * T_world_sensor;
      std::vector<Cylinder> people;
      for (const MovingObject& o : scenario.moving) people.push_back(o.ShapeAt(t));
      const double fov = m.horizontal_fov_deg * M_PI / 180.0;
      const double azimuth = m.planar ? -fov / 2 + fov * c / std::max(1, cols - 1) : 2 * M_PI * frac;
      std::mt19937_64 rng(Mix(seed ^ Mix(static_cast<uint64_t>(c))));
      std::normal_distribution<double> noise(0.0, m.range_sigma_m);
      std::uniform_real_distribution<double> u(0.0, 1.0);
      for (int r = 0; r < rows; ++r) {
        const double elevation =
            m.planar ? 0.0
                     : (-m.vertical_fov_deg / 2 + m.vertical_fov_deg * r / std::max(1, rows - 1)) *
                           M_PI / 180.0;
        const Eigen::Vector3d dir_sensor(std::cos(elevation) * std::cos(azimuth),
                                         std::cos(elevation) * std::sin(azimuth),
                                         std::sin(elevation));
        const Eigen::Vector3d dir_world = T_world_sensor.rotation * dir_sensor;
        double range = world.Raycast(T_world_sensor.translation, dir_world, m.max_range_m);
        for (const Cylinder& person : people) {
          range = std::min(range, RayCylinderDistance(person, T_world_sensor.translation, dir_world));
        }
        const double drop = u(rng), spurious = u(rng), extra = u(rng), n = noise(rng);
        if (drop < m.dropout_probability) continue;
        if (spurious < m.spurious_probability) range = m.min_range_m + extra * (m.max_range_m - m.min_range_m);
        if (range > m.max_range_m) continue;  // no return
        range += n;
        if (range < m.min_range_m) continue;
        const Eigen::Vector3d p =
            m.motion_compensated ? T_s0_s * (range * dir_sensor) : range * dir_sensor;
        out.points.push_back(p.cast<float>());
        out.time_offsets_s.push_back(static_cast<float>(t - t0));
        if (!m.planar) out.rings.push_back(static_cast<uint16_t>(r));
      }
    }
  };
  std::vector<std::thread> pool;
  for (int part = 1; part < workers; ++part) pool.emplace_back(work, part);
  work(0);
  for (auto& th : pool) th.join();
  io::PointCloud cloud;
  for (const io::PointCloud& column : columns) {
    cloud.points.insert(cloud.points.end(), column.points.begin(), column.points.end());
    cloud.time_offsets_s.insert(cloud.time_offsets_s.end(), column.time_offsets_s.begin(),
                                column.time_offsets_s.end());
    cloud.rings.insert(cloud.rings.end(), column.rings.begin(), column.rings.end());
  }
  return cloud;
}

std::string PoseJson(const Pose3& T) {
  return absl::StrFormat(
      "{\"x\": %.9g, \"y\": %.9g, \"z\": %.9g, \"qx\": %.9g, \"qy\": %.9g, \"qz\": %.9g, "
      "\"qw\": %.9g}",
      T.translation.x(), T.translation.y(), T.translation.z(), T.rotation.x(), T.rotation.y(),
      T.rotation.z(), T.rotation.w());
}

std::string TumLine(double t, const Pose3& T) {
  return absl::StrFormat("%.6f %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", t, T.translation.x(),
                         T.translation.y(), T.translation.z(), T.rotation.x(), T.rotation.y(),
                         T.rotation.z(), T.rotation.w());
}

}  // namespace

LidarModel Default3dLidar() {
  LidarModel m;
  m.T_base_sensor.translation = Eigen::Vector3d(0.0, 0.0, 1.0);
  return m;
}

LidarModel Default2dLidar() {
  LidarModel m;
  m.planar = true;
  m.columns = 1081;
  m.horizontal_fov_deg = 270.0;
  m.max_range_m = 30.0;
  m.range_sigma_m = 0.01;
  m.rate_hz = 10.0;
  m.T_base_sensor.translation = Eigen::Vector3d(0.2, 0.0, 0.3);
  return m;
}

absl::StatusOr<SimulationSummary> Simulate(const SimulationConfig& config,
                                           const std::string& out_dir) {
  const auto start = std::chrono::steady_clock::now();
  auto scenario = MakeScenario(config.preset, config.seed, config.robots, config.moving_objects);
  if (!scenario.ok()) return scenario.status();
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat(out_dir, ": ", ec.message()));
  if (auto s = scenario->world.WriteMeshPly((fs::path(out_dir) / "world.ply").string()); !s.ok()) {
    return s;
  }
  const LidarModel& m = config.lidar;
  const double period = 1.0 / m.rate_hz;
  SimulationSummary summary;
  for (int k = 0; k < config.robots; ++k) {
    const double max_seconds = config.max_scans > 0 ? config.max_scans * period + 1.0 : 3600.0;
    const std::vector<TimedPose> path = Drive(scenario->routes[k], config.speed_m_per_s, max_seconds);
    RobotSummary robot;
    robot.folder = (fs::path(out_dir) / absl::StrCat("robot_", k)).string();
    fs::create_directories(fs::path(robot.folder) / "scans", ec);
    if (ec) return absl::PermissionDeniedError(absl::StrCat(robot.folder, ": ", ec.message()));
    std::mt19937_64 odom_rng(Mix(config.seed * 1000003u + k));
    std::normal_distribution<double> normal(0.0, 1.0);
    const OdometryNoise& n = config.odometry;
    std::string odometry_tum = "# stamp x y z qx qy qz qw (odom frame: the start pose)\n";
    std::string truth_tum = "# stamp x y z qx qy qz qw (world frame)\n";
    const Pose3 T_world_odom = ToPose(path.front());
    Pose3 odom = Pose3::Identity();
    Pose3 previous_truth = T_world_odom;
    const double duration = path.back().t;
    int scan_index = 0;
    for (double t = 0.0; t + period <= duration + 1e-9; t += period, ++scan_index) {
      if (config.max_scans > 0 && scan_index >= config.max_scans) break;
      const Pose3 truth = ToPose(PoseAt(path, t));
      if (scan_index > 0) {
        // Odometry increment: the true one with noise proportional to the motion, plus bias.
        const Eigen::Vector3d d = PlanarFromPose(previous_truth.Inverse() * truth);
        const double length = std::hypot(d.x(), d.y());
        const double dx = d.x() * (1.0 + n.translation_sigma_fraction * normal(odom_rng));
        const double dy = d.y() + n.lateral_sigma_per_m * length * normal(odom_rng);
        const double dyaw = d.z() +
                            (n.yaw_sigma_per_rad * std::abs(d.z()) + n.yaw_sigma_per_m * length) *
                                normal(odom_rng) +
                            n.yaw_bias_rad_per_s * period;
        odom = odom * PoseFromPlanar(dx, dy, dyaw);
        robot.path_length_m += length;
      }
      previous_truth = truth;
      const uint64_t scan_seed = Mix(config.seed ^ Mix(1000u * k + 7) ^ Mix(scan_index + 0x51ull));
      io::PointCloud cloud = Scan(*scenario, m, path, t, scan_seed, config.threads);
      cloud.stamp_ns = static_cast<int64_t>(std::llround(t * 1e9));
      robot.points += cloud.points.size();
      const std::string file = absl::StrFormat("%06d.ply", scan_index);
      if (auto s = io::WritePly((fs::path(robot.folder) / "scans" / file).string(), cloud); !s.ok()) {
        return s;
      }
      odometry_tum += TumLine(t, odom);
      truth_tum += TumLine(t, truth);
      robot.odometry_final_error_m = ((T_world_odom * odom).translation - truth.translation).norm();
    }
    robot.scans = scan_index;
    std::ofstream(fs::path(robot.folder) / "odometry.tum") << odometry_tum;
    std::ofstream(fs::path(robot.folder) / "groundtruth.tum") << truth_tum;
    std::ofstream meta(fs::path(robot.folder) / "meta.json");
    meta << "{\n  \"preset\": \"" << config.preset << "\",\n  \"seed\": " << config.seed
         << ",\n  \"robot\": " << k << ",\n  \"scans\": " << robot.scans
         << ",\n  \"moving_objects\": " << config.moving_objects
         << ",\n  \"sensor\": {\"type\": \"" << (m.planar ? "lidar_2d" : "lidar_3d")
         << "\", \"beams\": " << (m.planar ? 1 : m.beams) << ", \"columns\": " << m.columns
         << ", \"vertical_fov_deg\": " << (m.planar ? 0.0 : m.vertical_fov_deg)
         << ", \"horizontal_fov_deg\": " << m.horizontal_fov_deg
         << ", \"max_range_m\": " << m.max_range_m << ", \"min_range_m\": " << m.min_range_m
         << ", \"range_sigma_m\": " << m.range_sigma_m
         << ", \"dropout_probability\": " << m.dropout_probability
         << ", \"spurious_probability\": " << m.spurious_probability
         << ", \"rate_hz\": " << m.rate_hz << ", \"points\": \""
         << (m.motion_compensated ? "scan_start" : "capture_time")
         << "\"},\n  \"T_base_sensor\": " << PoseJson(m.T_base_sensor)
         << ",\n  \"odometry_noise\": {\"translation_sigma_fraction\": " << n.translation_sigma_fraction
         << ", \"lateral_sigma_per_m\": " << n.lateral_sigma_per_m
         << ", \"yaw_sigma_per_rad\": " << n.yaw_sigma_per_rad
         << ", \"yaw_sigma_per_m\": " << n.yaw_sigma_per_m
         << ", \"yaw_bias_rad_per_s\": " << n.yaw_bias_rad_per_s
         << "},\n  \"T_world_odom_truth\": " << PoseJson(T_world_odom)
         << ",\n  \"path_length_m\": " << robot.path_length_m << "\n}\n";
    if (!meta) return absl::DataLossError(absl::StrCat(robot.folder, "/meta.json: write failed"));
    summary.robots.push_back(robot);
  }
  summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace tether::sim
