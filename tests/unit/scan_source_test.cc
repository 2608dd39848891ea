#include "common/io/scan_source.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "common/io/point_cloud_io.h"
#include "common/sim/simulator.h"
#include "frontend/odometry/keyframe_odometry.h"
#include "tests/test_util.h"

namespace tether::io {
namespace {

namespace fs = std::filesystem;

TEST(NaturalOrder, NumericRunsCompareAsNumbers) {
  EXPECT_TRUE(NaturalLess("full2.pcd", "full10.pcd"));
  EXPECT_FALSE(NaturalLess("full10.pcd", "full2.pcd"));
  EXPECT_TRUE(NaturalLess("000009.bin", "000010.bin"));
  EXPECT_TRUE(NaturalLess("scan_9_b.ply", "scan_10_a.ply"));
  EXPECT_TRUE(NaturalLess("a.pcd", "b.pcd"));
  EXPECT_FALSE(NaturalLess("x1.pcd", "x1.pcd"));
  EXPECT_TRUE(NaturalLess("1630577758.9.pcd", "1630577758.10.pcd"));
}

TEST(StampedNames, SecondsWithAFractionOrAWholeNumberOfKnownPrecision) {
  EXPECT_EQ(StampFromFileName("1630577758.569490"), int64_t{1630577758569490000});
  EXPECT_EQ(StampFromFileName("1630577758.5"), int64_t{1630577758500000000});
  EXPECT_EQ(StampFromFileName("1630577758569490000"), int64_t{1630577758569490000});
  EXPECT_EQ(StampFromFileName("1630577758569490"), int64_t{1630577758569490000});
  EXPECT_EQ(StampFromFileName("1630577758569"), int64_t{1630577758569000000});
  EXPECT_EQ(StampFromFileName("1630577758"), int64_t{1630577758000000000});
  EXPECT_FALSE(StampFromFileName("000123").has_value());  // a sequence number, not a stamp
  EXPECT_FALSE(StampFromFileName("full10").has_value());
  EXPECT_FALSE(StampFromFileName("1630577758.1234567891").has_value());  // below a nanosecond
  EXPECT_FALSE(StampFromFileName("").has_value());
}

// A PCD with fields beyond x y z, as drivers write them.
void WritePcdWithExtraFields(const fs::path& path, const std::vector<Eigen::Vector3f>& points) {
  std::ofstream out(path);
  out << "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity ring\nSIZE 4 4 4 4 2\n"
         "TYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH "
      << points.size() << "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << points.size()
      << "\nDATA ascii\n";
  out.precision(9);
  for (size_t i = 0; i < points.size(); ++i) {
    out << points[i].x() << " " << points[i].y() << " " << points[i].z() << " " << 10.5 << " "
        << i % 16 << "\n";
  }
}

std::vector<Eigen::Vector3f> SomePoints(int k) {
  std::vector<Eigen::Vector3f> points;
  for (int i = 0; i < 20; ++i) points.emplace_back(0.5f * i, 1.0f * k, 0.25f);
  return points;
}

class ScanFolderTest : public ::testing::Test {
 protected:
  testing::TempDir dir_;
};

TEST_F(ScanFolderTest, FilesSortNaturallyAndTakeTheirStampsFromTimesTxt) {
  const fs::path folder = fs::path(dir_.path()) / "velodyne_points";
  fs::create_directories(folder);
  std::ofstream times(folder / "times.txt");
  for (int k = 1; k <= 12; ++k) {
    WritePcdWithExtraFields(folder / ("full" + std::to_string(k) + ".pcd"), SomePoints(k));
    times << 100.0 + 0.1 * k << "\n";
  }
  times.close();
  auto source = ScanSource::Open(folder.string(), {});
  ASSERT_TRUE(source.ok()) << source.status();
  EXPECT_EQ((*source)->format(), SourceFormat::kScanFolder);
  EXPECT_EQ((*source)->name(), "velodyne_points");
  ASSERT_EQ((*source)->size(), 12u);
  for (size_t k = 0; k < 12; ++k) {
    auto scan = (*source)->Read(k);
    ASSERT_TRUE(scan.ok()) << scan.status();
    // full1 .. full12 in order: scan k holds y = k + 1, and the (k + 1)-th stamp.
    ASSERT_EQ(scan->points.size(), 20u);
    EXPECT_FLOAT_EQ(scan->points[3].y(), static_cast<float>(k + 1));
    EXPECT_FLOAT_EQ(scan->points[3].x(), 1.5f);
    EXPECT_EQ(scan->stamp_ns, std::llround((100.0 + 0.1 * static_cast<double>(k + 1)) * 1e9));
    EXPECT_EQ((*source)->StampNs(k), scan->stamp_ns);
    EXPECT_FALSE(scan->T_odom_base.has_value());
  }
}

TEST_F(ScanFolderTest, StampedNamesInAScansSubfolderNeedNoTimesFile) {
  const fs::path folder = fs::path(dir_.path()) / "recording";
  fs::create_directories(folder / "scans");
  // Written out of order; names in nanoseconds and in seconds with a fraction.
  WritePcdWithExtraFields(folder / "scans" / "1630577759000000000.pcd", SomePoints(2));
  WritePcdWithExtraFields(folder / "scans" / "1630577758.569490.pcd", SomePoints(1));
  auto source = ScanSource::Open(folder.string(), {});
  ASSERT_TRUE(source.ok()) << source.status();
  ASSERT_EQ((*source)->size(), 2u);
  EXPECT_EQ((*source)->StampNs(0), int64_t{1630577758569490000});
  EXPECT_EQ((*source)->StampNs(1), int64_t{1630577759000000000});
  auto first = (*source)->Read(0);
  ASSERT_TRUE(first.ok());
  EXPECT_FLOAT_EQ(first->points[0].y(), 1.0f);
}

TEST_F(ScanFolderTest, UnstampedFilesAndMismatchedTimesSayWhatIsWrong) {
  const fs::path folder = fs::path(dir_.path()) / "unstamped";
  fs::create_directories(folder);
  WritePcdWithExtraFields(folder / "000001.pcd", SomePoints(1));
  WritePcdWithExtraFields(folder / "000002.pcd", SomePoints(2));
  auto unstamped = ScanSource::Open(folder.string(), {});
  ASSERT_FALSE(unstamped.ok());
  EXPECT_NE(unstamped.status().message().find("times.txt"), std::string::npos) << unstamped.status();
  std::ofstream(folder / "times.txt") << "1.0\n";
  auto mismatched = ScanSource::Open(folder.string(), {});
  ASSERT_FALSE(mismatched.ok());
  EXPECT_NE(mismatched.status().message().find("1 stamps for 2 scans"), std::string::npos)
      << mismatched.status();
}

TEST_F(ScanFolderTest, APathOfNoLayoutListsTheLayoutsAndAForcedFormatIsObeyed) {
  const fs::path empty = fs::path(dir_.path()) / "nothing_here";
  fs::create_directories(empty);
  auto none = ScanSource::Open(empty.string(), {});
  ASSERT_FALSE(none.ok());
  for (const char* layout : {"run folder", "KITTI", "scan folder", "CARMEN"}) {
    EXPECT_NE(none.status().message().find(layout), std::string::npos) << none.status();
  }
  ScanSourceOptions kitti;
  kitti.format = SourceFormat::kKitti;
  auto forced = ScanSource::Open(empty.string(), kitti);
  ASSERT_FALSE(forced.ok());
  EXPECT_NE(forced.status().message().find("velodyne"), std::string::npos) << forced.status();
  EXPECT_FALSE(ParseSourceFormat("rosbag").ok());
  EXPECT_EQ(*ParseSourceFormat("scans"), SourceFormat::kScanFolder);
}

// A CARMEN log whose FLASER lines put the laser `forward_m` ahead of the robot (or, with
// `corrected`, at poses that wander off the odometry, as logs with corrected laser poses do).
std::string CarmenLog(double forward_m, bool corrected, const std::string& params = "") {
  std::string text = params;
  for (int k = 0; k < 40; ++k) {
    const double x = 0.1 * k, y = 0.02 * k, theta = 0.05 * k;
    double lx = x + forward_m * std::cos(theta), ly = y + forward_m * std::sin(theta);
    if (corrected) lx += 0.03 * k;
    text += "FLASER 5 1 2 3 2 1 " + std::to_string(lx) + " " + std::to_string(ly) + " " +
            std::to_string(theta) + " " + std::to_string(x) + " " + std::to_string(y) + " " +
            std::to_string(theta) + " " + std::to_string(100.0 + 0.2 * k) + " host 0\n";
  }
  return text;
}

TEST_F(ScanFolderTest, ACarmenLogsLaserMountComesFromItsReadingsOrItsParam) {
  const auto mount_of = [&](const std::string& name, const std::string& text) {
    const std::string path = dir_.path() + "/" + name + ".clf";
    std::ofstream(path) << text;
    auto source = ScanSource::Open(path, {});
    EXPECT_TRUE(source.ok()) << source.status();
    return source.ok() ? (*source)->T_base_sensor() : Pose3::Identity();
  };
  EXPECT_POSE_NEAR(mount_of("behind", CarmenLog(-0.04, false)), PoseFromPlanar(-0.04, 0, 0), 1e-5, 1e-3);
  EXPECT_POSE_NEAR(mount_of("centred", CarmenLog(0.0, false)), Pose3::Identity(), 1e-5, 1e-3);
  // Laser poses that do not keep one offset: the PARAM's forward offset, else none.
  EXPECT_POSE_NEAR(mount_of("corrected", CarmenLog(0.0, true, "PARAM robot_frontlaser_offset 0.12 nohost 0\n")),
                   PoseFromPlanar(0.12, 0, 0), 1e-9, 1e-6);
  EXPECT_POSE_NEAR(mount_of("unknown", CarmenLog(0.0, true)), Pose3::Identity(), 0.0, 0.0);
}

void WriteKittiBin(const fs::path& path, const std::vector<Eigen::Vector3f>& points) {
  std::FILE* f = std::fopen(path.string().c_str(), "wb");
  ASSERT_NE(f, nullptr);
  for (const auto& p : points) {
    const float v[4] = {p.x(), p.y(), p.z(), 0.5f};
    std::fwrite(v, sizeof v, 1, f);
  }
  std::fclose(f);
}

// A simulated run written three ways (the run folder, a KITTI sequence with the extrinsic in
// calib.txt, a folder of stamped PCDs, which carries no extrinsic) gives the same odometry: the
// KITTI form the run's, the PCD form the run's registered in the sensor frame.
TEST(ScanSources, ARunAsKittiSequenceAndAsStampedPcdFolderGivesTheSameTrajectory) {
  testing::TempDir dir;
  sim::SimulationConfig config;
  config.max_scans = 40;
  config.seed = 4;
  auto run = sim::Simulate(config, dir.path() + "/sim");
  ASSERT_TRUE(run.ok()) << run.status();
  const std::string robot = run->robots[0].folder;
  ScanSourceOptions no_wheels;
  no_wheels.use_wheel_odometry = false;
  auto original = ScanSource::Open(robot, no_wheels);
  ASSERT_TRUE(original.ok()) << original.status();
  ASSERT_EQ((*original)->format(), SourceFormat::kRunFolder);
  const Pose3 T_base_sensor = (*original)->T_base_sensor();
  ASSERT_GT(T_base_sensor.translation.norm(), 0.0) << "the mount must be more than identity";

  constexpr int64_t kUnixStart = 1630577758000000000;
  const fs::path kitti = fs::path(dir.path()) / "kitti" / "00";
  const fs::path pcds = fs::path(dir.path()) / "stamped_pcds";
  fs::create_directories(kitti / "velodyne");
  fs::create_directories(pcds);
  std::ofstream times(kitti / "times.txt");
  times.precision(17);
  for (size_t k = 0; k < (*original)->size(); ++k) {
    auto scan = (*original)->Read(k);
    ASSERT_TRUE(scan.ok());
    char name[32];
    std::snprintf(name, sizeof name, "%06zu.bin", k);
    WriteKittiBin(kitti / "velodyne" / name, scan->points);
    times << static_cast<double>(scan->stamp_ns) * 1e-9 << "\n";
    // Named by Unix-time stamps, as drivers name them (the simulator's start at 0).
    WritePcdWithExtraFields(pcds / (std::to_string(kUnixStart + scan->stamp_ns) + ".pcd"), scan->points);
  }
  times.close();
  {
    const Eigen::Matrix3d R = T_base_sensor.rotation.toRotationMatrix();
    const Eigen::Vector3d& t = T_base_sensor.translation;
    std::ofstream calib(kitti / "calib.txt");
    calib.precision(17);
    calib << "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr:";
    for (int r = 0; r < 3; ++r) calib << " " << R(r, 0) << " " << R(r, 1) << " " << R(r, 2) << " " << t(r);
    calib << "\n";
  }
  std::ofstream(kitti / "poses.txt") << "1 0 0 0 0 1 0 0 0 0 1 0\n";

  auto as_kitti = ScanSource::Open(kitti.string(), {});
  ASSERT_TRUE(as_kitti.ok()) << as_kitti.status();
  EXPECT_EQ((*as_kitti)->format(), SourceFormat::kKitti);
  EXPECT_EQ((*as_kitti)->name(), "00");
  EXPECT_EQ((*as_kitti)->ground_truth_path(), (kitti / "poses.txt").string());
  EXPECT_POSE_NEAR((*as_kitti)->T_base_sensor(), T_base_sensor, 1e-12, 1e-9);
  auto as_pcds = ScanSource::Open(pcds.string(), {});
  ASSERT_TRUE(as_pcds.ok()) << as_pcds.status();
  EXPECT_EQ((*as_pcds)->format(), SourceFormat::kScanFolder);

  const auto odometry = [](const ScanSource& source, const Pose3& extrinsic) {
    odometry::KeyframeOdometry pipeline(odometry::DefaultConfig3d(), extrinsic);
    std::vector<std::pair<int64_t, Pose3>> poses;
    for (size_t k = 0; k < source.size(); ++k) {
      auto scan = source.Read(k);
      EXPECT_TRUE(scan.ok()) << scan.status();
      odometry::ScanInput input;
      input.stamp_ns = scan->stamp_ns;
      for (const auto& p : scan->points) input.points_sensor.push_back(p.cast<double>());
      poses.emplace_back(scan->stamp_ns, pipeline.Process(input).T_map_base);
    }
    return poses;
  };
  const auto reference = odometry(**original, T_base_sensor);
  const auto in_sensor_frame = odometry(**original, Pose3::Identity());
  const auto from_kitti = odometry(**as_kitti, (*as_kitti)->T_base_sensor());
  const auto from_pcds = odometry(**as_pcds, (*as_pcds)->T_base_sensor());
  EXPECT_POSE_NEAR((*as_pcds)->T_base_sensor(), Pose3::Identity(), 0.0, 0.0);
  ASSERT_EQ(from_kitti.size(), reference.size());
  ASSERT_EQ(from_pcds.size(), reference.size());
  for (size_t k = 0; k < reference.size(); ++k) {
    EXPECT_EQ(from_kitti[k].first, reference[k].first) << "scan " << k;
    EXPECT_EQ(from_pcds[k].first, kUnixStart + reference[k].first) << "scan " << k;
    // The KITTI form carries the same float32 points and the same extrinsic: the same poses.
    EXPECT_POSE_NEAR(from_kitti[k].second, reference[k].second, 1e-9, 1e-7) << "scan " << k;
    // The PCD form holds the same float32 values in ascii (9 digits round-trip them).
    EXPECT_POSE_NEAR(from_pcds[k].second, in_sensor_frame[k].second, 1e-9, 1e-7) << "scan " << k;
  }
}

}  // namespace
}  // namespace tether::io
