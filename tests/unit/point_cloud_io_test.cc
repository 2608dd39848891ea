#include "common/io/point_cloud_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstring>
#include <fstream>

#include "tests/test_util.h"

namespace tether::io {
namespace {

using ::testing::HasSubstr;

std::string Header(const std::string& data, size_t points) {
  return "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH " +
         std::to_string(points) + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " +
         std::to_string(points) + "\nDATA " + data + "\n";
}

TEST(Pcd, AsciiBinaryAndCompressedAgree) {
  testing::TempDir dir;
  std::ofstream(dir.path() + "/a.pcd") << Header("ascii", 2) << "1 2 3\n4 5 nan\n";
  auto ascii = ReadPcd(dir.path() + "/a.pcd");
  ASSERT_TRUE(ascii.ok()) << ascii.status();
  ASSERT_EQ(ascii->points.size(), 1u) << "the NaN point is dropped";
  EXPECT_EQ(ascii->points[0], Eigen::Vector3f(1, 2, 3));

  const float xyz[3] = {1.5f, 1.5f, 1.5f};
  std::string binary = Header("binary", 1);
  binary.append(reinterpret_cast<const char*>(xyz), 12);
  std::ofstream(dir.path() + "/b.pcd", std::ios::binary) << binary;
  auto bin = ReadPcd(dir.path() + "/b.pcd");
  ASSERT_TRUE(bin.ok()) << bin.status();
  EXPECT_EQ(bin->points[0], Eigen::Vector3f(1.5f, 1.5f, 1.5f));

  // LZF by hand: a 4-byte literal (control 3), then a back reference of 8 bytes at distance 4
  // (control (8 - 2) << 5, distance byte 4 - 1).
  std::string lzf = "\x03";
  lzf.append(reinterpret_cast<const char*>(xyz), 4);
  lzf += "\xC0\x03";
  std::string compressed = Header("binary_compressed", 1);
  const uint32_t sizes[2] = {static_cast<uint32_t>(lzf.size()), 12};
  compressed.append(reinterpret_cast<const char*>(sizes), 8);
  compressed += lzf;
  std::ofstream(dir.path() + "/c.pcd", std::ios::binary) << compressed;
  auto lz = ReadPcd(dir.path() + "/c.pcd");
  ASSERT_TRUE(lz.ok()) << lz.status();
  EXPECT_EQ(lz->points[0], Eigen::Vector3f(1.5f, 1.5f, 1.5f));
}

TEST(Pcd, MalformedFilesAreClearErrors) {
  testing::TempDir dir;
  std::ofstream(dir.path() + "/t.pcd", std::ios::binary) << Header("binary", 10) << "short";
  auto truncated = ReadPcd(dir.path() + "/t.pcd");
  ASSERT_FALSE(truncated.ok());
  EXPECT_THAT(std::string(truncated.status().message()), HasSubstr("truncated"));
  std::ofstream(dir.path() + "/n.pcd") << "VERSION 0.7\nFIELDS a b\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA ascii\n";
  EXPECT_FALSE(ReadPcd(dir.path() + "/n.pcd").ok());
  EXPECT_FALSE(ReadPointCloud(dir.path() + "/x.xyz").ok());
}

TEST(KittiBin, RoundTripAndSizeCheck) {
  testing::TempDir dir;
  const float data[8] = {1, 2, 3, 0.5f, -4, 5, -6, 0.25f};
  std::ofstream(dir.path() + "/000000.bin", std::ios::binary)
      .write(reinterpret_cast<const char*>(data), sizeof data);
  auto cloud = ReadPointCloud(dir.path() + "/000000.bin");
  ASSERT_TRUE(cloud.ok());
  ASSERT_EQ(cloud->points.size(), 2u);
  EXPECT_EQ(cloud->points[1], Eigen::Vector3f(-4, 5, -6));
  std::ofstream(dir.path() + "/000001.bin", std::ios::binary) << "123";
  EXPECT_FALSE(ReadKittiBin(dir.path() + "/000001.bin").ok());
  std::ofstream(dir.path() + "/notes.txt") << "x";
  auto scans = ListScans(dir.path());
  ASSERT_TRUE(scans.ok());
  ASSERT_EQ(scans->size(), 2u);
  EXPECT_THAT((*scans)[0], HasSubstr("000000.bin"));
}

TEST(Ply, WriteReadRoundTrip) {
  testing::TempDir dir;
  PointCloud cloud;
  cloud.stamp_ns = 123456789;
  cloud.points = {{1, 2, 3}, {4, 5, 6}};
  cloud.time_offsets_s = {0.0f, 0.05f};
  cloud.rings = {0, 15};
  ASSERT_TRUE(WritePly(dir.path() + "/s.ply", cloud).ok());
  auto back = ReadPointCloud(dir.path() + "/s.ply");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->stamp_ns, 123456789);
  EXPECT_EQ(back->points, cloud.points);
  EXPECT_EQ(back->time_offsets_s, cloud.time_offsets_s);
  EXPECT_EQ(back->rings, cloud.rings);
}

TEST(SharedData, PublicCloudsLoad) {
  REQUIRE_SHARED_DATA(data);
  auto binary = ReadPointCloud(data + "/clouds/fast_gicp/251370668.pcd");
  ASSERT_TRUE(binary.ok()) << binary.status();
  EXPECT_EQ(binary->points.size(), 69088u);
  auto ascii = ReadPointCloud(data + "/clouds/pcl_test/bun0.pcd");
  ASSERT_TRUE(ascii.ok()) << ascii.status();
  EXPECT_EQ(ascii->points.size(), 397u);
  auto compressed = ReadPointCloud(data + "/clouds/pcl_test/milk.pcd");
  ASSERT_TRUE(compressed.ok()) << compressed.status();
  EXPECT_GT(compressed->points.size(), 1000u);
  auto ply = ReadPointCloud(data + "/clouds/small_gicp/source.ply");
  ASSERT_TRUE(ply.ok()) << ply.status();
  EXPECT_EQ(ply->points.size(), 69792u);
}

}  // namespace
}  // namespace tether::io
