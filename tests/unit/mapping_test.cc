// Marching cubes, TSDF integration and its regularisation, and the mesh metrics, on fields and
// worlds whose surfaces are known exactly.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>

#include "common/eval/mesh_metrics.h"
#include "common/io/bundle.h"
#include "common/mapping/marching_cubes.h"
#include "common/mapping/occupancy_grid.h"
#include "common/mapping/octree_map.h"
#include "common/mapping/tsdf_volume.h"
#include "common/sim/world.h"
#include "tests/test_util.h"

namespace tether::mapping {
namespace {

// A closed, consistently oriented surface uses every edge as often in one direction as in the
// other; a manifold one uses it exactly once each way.
::testing::AssertionResult ClosedAndOriented(const io::TriangleMesh& mesh, bool manifold) {
  std::map<std::pair<int, int>, int> directed;
  for (const auto& f : mesh.faces) {
    for (int k = 0; k < 3; ++k) ++directed[{f[k], f[(k + 1) % 3]}];
  }
  for (const auto& [edge, count] : directed) {
    const auto reverse = directed.find({edge.second, edge.first});
    if (reverse == directed.end() || reverse->second != count) {
      return ::testing::AssertionFailure() << "edge " << edge.first << "-" << edge.second << " is open or misoriented";
    }
    if (manifold && count != 1) return ::testing::AssertionFailure() << "edge used " << count << " times one way";
  }
  return ::testing::AssertionSuccess();
}

double SignedVolume(const io::TriangleMesh& mesh) {
  double v = 0;
  for (const auto& f : mesh.faces) {
    v += mesh.vertices[f[0]].cast<double>().dot(
             mesh.vertices[f[1]].cast<double>().cross(mesh.vertices[f[2]].cast<double>())) / 6.0;
  }
  return v;
}

template <typename Field>
io::TriangleMesh ExtractDense(int n, double voxel, Field&& field) {
  std::vector<Eigen::Vector3i> cubes;
  for (int x = -n; x < n; ++x)
    for (int y = -n; y < n; ++y)
      for (int z = -n; z < n; ++z) cubes.emplace_back(x, y, z);
  const auto value = [&](const Eigen::Vector3i& c, float* v) {
    *v = static_cast<float>(field(voxel * c.cast<double>()));
    return true;
  };
  return ExtractZeroSurface(cubes, value, voxel, Eigen::Vector3d::Zero(), 1e9);
}

TEST(MarchingCubesTest, EveryConfigurationHasTrianglesExceptTheUniformOnes) {
  EXPECT_TRUE(CubeTriangles(0).empty());
  EXPECT_TRUE(CubeTriangles(255).empty());
  for (int config = 1; config < 255; ++config) EXPECT_FALSE(CubeTriangles(uint8_t(config)).empty()) << config;
  // One corner inside: one triangle; the classic table's 15 base cases have at most 4 loops'
  // worth of triangles (5 at most per cube).
  EXPECT_EQ(CubeTriangles(1).size(), 1u);
  for (int config = 0; config < 256; ++config) EXPECT_LE(CubeTriangles(uint8_t(config)).size(), 5u) << config;
}

TEST(MarchingCubesTest, SphereIsClosedOutwardAndOnTheSurface) {
  const double radius = 0.73, voxel = 0.05;
  const io::TriangleMesh mesh =
      ExtractDense(20, voxel, [&](const Eigen::Vector3d& p) { return p.norm() - radius; });
  ASSERT_GT(mesh.faces.size(), 1000u);
  EXPECT_TRUE(ClosedAndOriented(mesh, true));
  // Positive volume: normals point outwards (towards positive values).
  EXPECT_NEAR(SignedVolume(mesh), 4.0 / 3.0 * M_PI * radius * radius * radius, 0.01);
  double worst = 0;
  for (const auto& v : mesh.vertices) worst = std::max(worst, std::abs(v.cast<double>().norm() - radius));
  EXPECT_LT(worst, 0.1 * voxel);
  // Euler characteristic of a sphere.
  EXPECT_EQ(static_cast<long>(mesh.vertices.size()) - static_cast<long>(mesh.faces.size() * 3 / 2) +
                static_cast<long>(mesh.faces.size()),
            2);
}

TEST(MarchingCubesTest, RandomFieldsGiveClosedOrientedSurfaces) {
  // Random signs exercise every configuration, the ambiguous faces included; a positive border
  // closes the surface. Loops of neighbouring cubes may touch along a fan diagonal that lies in
  // their shared face, so the surface is closed and oriented but not always manifold.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::map<std::tuple<int, int, int>, double> values;
  const int n = 6;
  const auto field = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3i c = p.array().round().cast<int>();
    if (c.cwiseAbs().maxCoeff() >= n) return 1.0;
    auto key = std::make_tuple(c.x(), c.y(), c.z());
    auto it = values.find(key);
    if (it == values.end()) it = values.emplace(key, u(rng)).first;
    return it->second;
  };
  const io::TriangleMesh mesh = ExtractDense(n, 1.0, field);
  ASSERT_GT(mesh.faces.size(), 500u);
  EXPECT_TRUE(ClosedAndOriented(mesh, false));
  EXPECT_GT(SignedVolume(mesh), 0.0);
}

// A room (floor, ceiling, four walls) with a box and a pillar, scanned by an ideal spinning
// LiDAR from a few poses.
TsdfConfig Config(double voxel, double truncation, bool carving) {
  TsdfConfig config;
  config.voxel_m = voxel;
  config.truncation_m = truncation;
  config.space_carving = carving;
  return config;
}

sim::World Room() {
  std::vector<sim::Box> boxes = {
      {{-5.2, -4.2, 0.0}, {5.2, -4.0, 3.0}}, {{-5.2, 4.0, 0.0}, {5.2, 4.2, 3.0}},
      {{-5.2, -4.2, 0.0}, {-5.0, 4.2, 3.0}}, {{5.0, -4.2, 0.0}, {5.2, 4.2, 3.0}},
      {{1.0, 1.0, 0.0}, {2.0, 2.5, 1.2}}};
  std::vector<sim::Cylinder> cylinders = {{{-2.0, -1.5}, 0.3, 0.0, 3.0}};
  return sim::World(boxes, cylinders, 0.0, 3.0);
}

std::vector<Eigen::Vector3f> Scan(const sim::World& world, const Pose3& T_world_sensor, double noise_m,
                                  std::mt19937* rng) {
  std::normal_distribution<double> noise(0.0, noise_m);
  std::vector<Eigen::Vector3f> points;
  for (int ring = 0; ring < 32; ++ring) {
    const double elevation = (-30.0 + 60.0 * ring / 31.0) * M_PI / 180.0;
    for (int col = 0; col < 720; ++col) {
      const double azimuth = 2 * M_PI * col / 720.0;
      const Eigen::Vector3d dir_sensor(std::cos(elevation) * std::cos(azimuth),
                                       std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      const Eigen::Vector3d dir_world = T_world_sensor.rotation * dir_sensor;
      double range = world.Raycast(T_world_sensor.translation, dir_world, 30.0);
      if (range > 30.0) continue;
      if (noise_m > 0) range += noise(*rng);
      points.push_back((range * dir_sensor).cast<float>());
    }
  }
  return points;
}

std::vector<Pose3> ScanPoses() {
  std::vector<Pose3> poses;
  for (int k = 0; k < 6; ++k) {
    Pose3 T;
    T.translation = Eigen::Vector3d(-3.5 + 1.4 * k, -2.5 + 0.8 * k, 1.0);
    T.rotation = Eigen::AngleAxisd(0.4 * k, Eigen::Vector3d::UnitZ());
    poses.push_back(T);
  }
  return poses;
}

TEST(TsdfVolumeTest, MeshOfAnIdealScanLiesOnTheWorld) {
  const sim::World world = Room();
  TsdfVolume volume(Config(0.1, 0.3, false));
  for (const Pose3& T : ScanPoses()) volume.Integrate(Scan(world, T, 0.0, nullptr), T);
  const io::TriangleMesh mesh = volume.ExtractMesh();
  ASSERT_GT(mesh.faces.size(), 10000u);
  std::vector<double> distances;
  for (const auto& v : mesh.vertices) distances.push_back(world.SurfaceDistance(v.cast<double>()));
  const eval::Statistics accuracy = eval::Summarize(distances);
  EXPECT_LT(accuracy.mean, 0.02);  // a fifth of a voxel
  EXPECT_LT(accuracy.p90, 0.05);
  // The inner faces of the room are complete: samples on the box's visible side and the walls.
  const eval::MeshProximity near_mesh(mesh, 0.2);
  int hit = 0, total = 0;
  for (double x = -4.5; x <= 4.5; x += 0.25) {
    for (double z = 0.3; z <= 2.7; z += 0.25) {
      ++total;
      hit += std::isfinite(near_mesh.Distance({x, -4.0, z}));
    }
  }
  EXPECT_GT(hit, 0.95 * total);
  const TsdfStats stats = volume.Stats();
  EXPECT_EQ(stats.scans, 6u);
  EXPECT_GT(stats.voxel_updates, stats.points);
  EXPECT_GT(stats.memory_bytes, 0u);
}

TEST(TsdfVolumeTest, SpaceCarvingErasesAnObjectThatLeft) {
  const sim::World room = Room();
  std::vector<sim::Box> boxes = room.boxes();
  boxes.push_back({{-1.0, -3.0, 0.0}, {-0.5, -2.5, 1.8}});  // a person, then gone
  const sim::World with_person(boxes, room.cylinders(), 0.0, 3.0);
  const Eigen::Vector3d person(-0.75, -2.75, 1.0);
  for (bool carving : {false, true}) {
    TsdfVolume volume(Config(0.1, 0.3, carving));
    const auto poses = ScanPoses();
    volume.Integrate(Scan(with_person, poses[0], 0.0, nullptr), poses[0]);
    for (size_t k = 1; k < poses.size(); ++k) {
      for (int repeat = 0; repeat < 3; ++repeat) volume.Integrate(Scan(room, poses[k], 0.0, nullptr), poses[k]);
    }
    const io::TriangleMesh mesh = volume.ExtractMesh();
    const eval::MeshProximity near_mesh(mesh, 0.3);
    // The person's side facing the first pose.
    const bool person_in_mesh = std::isfinite(near_mesh.Distance(person + Eigen::Vector3d(-0.25, 0, 0))) ||
                                std::isfinite(near_mesh.Distance(person + Eigen::Vector3d(0, 0.25, 0)));
    EXPECT_EQ(person_in_mesh, !carving) << (carving ? "carving kept the person" : "no surface without carving?");
  }
}

TEST(TsdfVolumeTest, TotalVariationReducesNoise) {
  const sim::World world = Room();
  std::mt19937 rng(3);
  TsdfVolume volume(Config(0.05, 0.15, false));
  const auto poses = ScanPoses();
  for (size_t k = 0; k < 2; ++k) volume.Integrate(Scan(world, poses[k], 0.03, &rng), poses[k]);
  const auto error_of = [&](const io::TriangleMesh& mesh) {
    std::vector<double> d;
    for (const auto& v : mesh.vertices) d.push_back(world.SurfaceDistance(v.cast<double>()));
    return eval::Summarize(d).rmse;
  };
  const double before = error_of(volume.ExtractMesh());
  TvConfig tv;
  volume.Regularize(tv);
  const double after = error_of(volume.ExtractMesh());
  EXPECT_LT(after, 0.9 * before) << "before " << before << " after " << after;
}

TEST(MeshMetricsTest, PointTriangleDistanceInEveryRegion) {
  const Eigen::Vector3d a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  EXPECT_NEAR(eval::PointTriangleDistance({0.2, 0.2, 0.5}, a, b, c), 0.5, 1e-12);   // face
  EXPECT_NEAR(eval::PointTriangleDistance({-1, -1, 0}, a, b, c), std::sqrt(2.0), 1e-12);  // vertex a
  EXPECT_NEAR(eval::PointTriangleDistance({2, 0, 0}, a, b, c), 1.0, 1e-12);         // vertex b
  EXPECT_NEAR(eval::PointTriangleDistance({0.5, -1, 0}, a, b, c), 1.0, 1e-12);      // edge ab
  EXPECT_NEAR(eval::PointTriangleDistance({1, 1, 0}, a, b, c), std::sqrt(0.5), 1e-12);  // edge bc
  EXPECT_NEAR(eval::PointTriangleDistance({-1, 0.5, 0}, a, b, c), 1.0, 1e-12);      // edge ca
}

TEST(MeshMetricsTest, SamplesCoverTheWorldUniformly) {
  const io::TriangleMesh mesh = Room().Mesh();
  const auto samples = eval::SampleSurface(mesh, 0.01, 5);
  const sim::World world = Room();
  double worst = 0;
  for (const auto& s : samples) worst = std::max(worst, world.SurfaceDistance(s));
  // Cylinders are 24-gons: the chord of a 0.3 m pillar lies 2.6 mm inside it at worst.
  EXPECT_LT(worst, 0.3 * (1 - std::cos(M_PI / 24)) + 1e-6);
  EXPECT_GT(samples.size(), 10000u);
}

// Rays of an ideal planar scan of Room() at the sensor's height.
std::vector<Eigen::Vector3d> PlanarScan(const sim::World& world, const Eigen::Vector3d& origin) {
  std::vector<Eigen::Vector3d> points;
  for (int k = 0; k < 1440; ++k) {
    const double a = 2 * M_PI * k / 1440;
    const Eigen::Vector3d dir(std::cos(a), std::sin(a), 0.0);
    const double range = world.Raycast(origin, dir, 30.0);
    if (range <= 30.0) points.push_back(origin + range * dir);
  }
  return points;
}

TEST(OccupancyGridTest, WallsOccupiedInsideFreeOutsideUnknown) {
  const sim::World world = Room();
  // 7 cm cells put no wall face on a cell boundary, so the cell of a face point is the end cell.
  mapping::OccupancyGrid2d grid(0.07, mapping::InverseSensorModel{});
  for (const Pose3& T : ScanPoses()) {
    for (int repeat = 0; repeat < 3; ++repeat) {
      const Eigen::Vector3d origin(T.translation.x(), T.translation.y(), 0.5);
      grid.InsertScan3d(origin, PlanarScan(world, origin), 0.0, 1.0);
    }
  }
  EXPECT_EQ(grid.StateAt(grid.CellOf({0.0, -4.0})), CellState::kOccupied);
  EXPECT_EQ(grid.StateAt(grid.CellOf({5.0, 0.0})), CellState::kOccupied);
  EXPECT_EQ(grid.StateAt(grid.CellOf({-2.0, -1.2})), CellState::kOccupied);  // the pillar's side
  EXPECT_EQ(grid.StateAt(grid.CellOf({0.0, 0.0})), CellState::kFree);
  EXPECT_EQ(grid.StateAt(grid.CellOf({-4.0, 3.0})), CellState::kFree);
  EXPECT_EQ(grid.StateAt(grid.CellOf({0.0, -6.0})), CellState::kUnknown);  // behind the wall
  EXPECT_FALSE(grid.Observed(grid.CellOf({0.0, -6.0})));
  // Clamping: repeated evidence stops at the bound, so a cell can still change its mind.
  EXPECT_NEAR(mapping::Probability(grid.LogOddsAt(grid.CellOf({0.0, 0.0}))), 0.12, 1e-6);
}

TEST(OccupancyGridTest, ObstaclesBelowOrAboveTheSlabDoNotCount) {
  mapping::OccupancyGrid2d grid(0.1, mapping::InverseSensorModel{});
  const Eigen::Vector3d origin(0, 0, 1.0);
  // A floor point 4 m ahead (z = 0) and a wall point at 3 m (z = 1).
  grid.InsertScan3d(origin, {{4.0, 0.0, 0.0}, {0.0, 3.0, 1.0}}, 0.1, 2.0);
  EXPECT_FALSE(grid.Observed(grid.CellOf({4.0, 0.0})));  // the ray left the slab at x = 3.6
  EXPECT_LT(grid.LogOddsAt(grid.CellOf({3.5, 0.0})), 0.0);
  EXPECT_GT(grid.LogOddsAt(grid.CellOf({0.0, 3.0})), 0.0);
}

TEST(OccupancyGridTest, FusionAddsEvidenceAndMapServerFilesRoundTrip) {
  mapping::InverseSensorModel model;
  mapping::OccupancyGrid2d a(0.1, model), b(0.1, model);
  a.InsertScan({0.05, 0.05}, {{1.05, 0.05}});
  b.InsertScan({0.05, 0.05}, {{1.05, 0.05}});
  ASSERT_TRUE(a.Fuse(b).ok());
  EXPECT_NEAR(a.LogOddsAt(a.CellOf({1.05, 0.05})), 2 * mapping::LogOdds(0.7), 1e-6);
  EXPECT_NEAR(a.LogOddsAt(a.CellOf({0.55, 0.05})), 2 * mapping::LogOdds(0.4), 1e-6);
  EXPECT_EQ(a.Fuse(mapping::OccupancyGrid2d(0.2, model)).code(), absl::StatusCode::kInvalidArgument);

  testing::TempDir dir;
  const std::string stem = (std::filesystem::path(dir.path()) / "grid").string();
  ASSERT_TRUE(a.WriteMapServer(stem).ok());
  auto map = mapping::ReadMapServer(stem + ".yaml");
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ(map->width, 11);
  EXPECT_EQ(map->height, 1);
  EXPECT_NEAR(map->origin.x(), 0.0, 1e-12);
  EXPECT_EQ(map->pixels[10], 0);   // occupied
  // Two free observations give 0.31: not yet below map_server's 0.196, so still unknown.
  EXPECT_EQ(map->pixels[5], 205);
  for (int k = 0; k < 2; ++k) a.InsertScan({0.05, 0.05}, {{1.05, 0.05}});
  ASSERT_TRUE(a.WriteMapServer(stem).ok());
  map = mapping::ReadMapServer(stem + ".yaml");
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ(map->pixels[5], 254);  // four: 0.17
}

TEST(OccupancyGridTest, SensorModelIsValidated) {
  mapping::InverseSensorModel model;
  EXPECT_TRUE(mapping::ValidateSensorModel(model).ok());
  model.p_free = 0.6;
  EXPECT_EQ(mapping::ValidateSensorModel(model).code(), absl::StatusCode::kInvalidArgument);
  mapping::InverseSensorModel biased;
  biased.p_prior = 0.45;
  EXPECT_EQ(mapping::OctreeMap::Create(0.1, biased).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(OctreeMapTest, WallsOccupiedAndBinaryTreeWritten) {
  const sim::World world = Room();
  auto octree = mapping::OctreeMap::Create(0.07, mapping::InverseSensorModel{});
  ASSERT_TRUE(octree.ok()) << octree.status();
  for (const Pose3& T : ScanPoses()) {
    std::vector<Eigen::Vector3d> points;
    for (const auto& p : Scan(world, T, 0.0, nullptr)) points.push_back(T * p.cast<double>());
    (*octree)->InsertScan(T.translation, points);
  }
  EXPECT_GT((*octree)->Probability({0.0, -4.0, 1.5}), 0.5);  // wall face
  EXPECT_LT((*octree)->Probability({0.0, 0.0, 1.5}), 0.5);    // room
  EXPECT_EQ((*octree)->Probability({0.0, -8.0, 1.5}), 0.5);   // never seen
  testing::TempDir dir;
  const std::string path = (std::filesystem::path(dir.path()) / "map.bt").string();
  ASSERT_TRUE((*octree)->WriteBinary(path).ok());
  std::ifstream f(path, std::ios::binary);
  std::string first_line;
  std::getline(f, first_line);
  EXPECT_EQ(first_line, "# Octomap OcTree binary file");
  EXPECT_GT((*octree)->Stats().occupied_leaves, 1000u);
}

TEST(BundleTest, RoundTripGivesTheSamePosesAndScans) {
  testing::TempDir dir;
  const std::string path = (std::filesystem::path(dir.path()) / "bundle").string();
  io::BundleInfo info;
  info.map = "site";
  info.revision = 42;
  Pose3 T_base_sensor;
  T_base_sensor.translation = {0.1, 0.0, 1.0};
  T_base_sensor.rotation = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY());
  info.trajectories["robot_a"] = {T_base_sensor, false};
  info.trajectories["robot_b"] = {Pose3::Identity(), true};
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-10.0, 10.0);
  std::vector<io::BundleEntry> entries;
  std::vector<io::PointCloud> clouds;
  {
    auto writer = io::BundleWriter::Create(path, info);
    ASSERT_TRUE(writer.ok()) << writer.status();
    for (int k = 0; k < 5; ++k) {
      io::BundleEntry e;
      e.trajectory = k % 2 ? "robot_b" : "robot_a";
      e.scan_id = 100 + k;
      e.stamp_ns = 1'700'000'000'123'456'789 + k * 100'000'000LL;
      e.keyframe = k % 3 == 0;
      e.T_map_sensor.translation = {u(rng), u(rng), u(rng)};
      e.T_map_sensor.rotation = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized();
      io::PointCloud cloud;
      for (int i = 0; i < 100 + k; ++i) cloud.points.emplace_back(u(rng), u(rng), u(rng));
      ASSERT_TRUE(writer->Add(e, cloud).ok());
      entries.push_back(e);
      clouds.push_back(cloud);
    }
    io::BundleEntry unknown = entries[0];
    unknown.trajectory = "nobody";
    EXPECT_EQ(writer->Add(unknown, clouds[0]).code(), absl::StatusCode::kInvalidArgument);
    ASSERT_TRUE(writer->Finish().ok());
  }
  EXPECT_EQ(io::BundleWriter::Create(path, info).status().code(), absl::StatusCode::kAlreadyExists);
  auto bundle = io::ReadBundle(path);
  ASSERT_TRUE(bundle.ok()) << bundle.status();
  EXPECT_EQ(bundle->info.map, "site");
  EXPECT_EQ(bundle->info.revision, 42u);
  ASSERT_EQ(bundle->info.trajectories.size(), 2u);
  EXPECT_TRUE(bundle->info.trajectories.at("robot_b").planar);
  EXPECT_LT((bundle->info.trajectories.at("robot_a").T_base_sensor.translation - T_base_sensor.translation).norm(), 1e-15);
  ASSERT_EQ(bundle->entries.size(), entries.size());
  for (size_t k = 0; k < entries.size(); ++k) {
    const io::BundleEntry& e = bundle->entries[k];
    EXPECT_EQ(e.trajectory, entries[k].trajectory);
    EXPECT_EQ(e.scan_id, entries[k].scan_id);
    EXPECT_EQ(e.stamp_ns, entries[k].stamp_ns);
    EXPECT_EQ(e.keyframe, entries[k].keyframe);
    EXPECT_LT((e.T_map_sensor.translation - entries[k].T_map_sensor.translation).norm(), 1e-12);
    EXPECT_LT(e.T_map_sensor.rotation.angularDistance(entries[k].T_map_sensor.rotation), 1e-12);
    auto cloud = io::ReadBundleScan(*bundle, k);
    ASSERT_TRUE(cloud.ok()) << cloud.status();
    EXPECT_EQ(cloud->stamp_ns, entries[k].stamp_ns);
    EXPECT_EQ(cloud->points, clouds[k].points);  // float32 written and read bit for bit
  }
}

TEST(BundleTest, RefusesWhatIsNotABundle) {
  testing::TempDir dir;
  EXPECT_EQ(io::ReadBundle(dir.path()).status().code(), absl::StatusCode::kNotFound);
  std::ofstream(std::filesystem::path(dir.path()) / "meta.json") << "{\"format\": \"something\"}";
  EXPECT_EQ(io::ReadBundle(dir.path()).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace tether::mapping
