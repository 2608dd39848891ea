// Data dirs that fill up or turn read-only under a running service: the write that cannot be
// made durable is refused with a clear status (RESOURCE_EXHAUSTED for a full disk, UNAVAILABLE
// for a read-only one), nothing acknowledged before is lost, reads go on, and once the disk is
// usable again the same write (retried by id) succeeds. The data dirs are file systems mounted
// for the test: a small tmpfs that is shrunk and grown, and an ext4 image on a loop device that
// the kernel turns read-only on an error (errors=remount-ro, as a failing disk does), which no
// open file can prevent. Root only (CI runs as root), skipped otherwise; root ignores file
// permissions, so chmod could not make a data dir read-only here.

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/mount.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <set>
#include <thread>

#include "client/pose_graph_client.h"
#include "client/scan_packing.h"
#include "tests/api/process.h"
#include "tests/test_util.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

// A tmpfs of `size_kb` at `path` for the test's lifetime.
class TmpfsMount {
 public:
  TmpfsMount(const std::string& path, int size_kb) : path_(path) {
    std::filesystem::create_directories(path);
    const std::string options = "size=" + std::to_string(size_kb) + "k";
    if (::mount("tmpfs", path.c_str(), "tmpfs", 0, options.c_str()) != 0) error_ = std::strerror(errno);
  }
  ~TmpfsMount() {
    if (error_.empty()) ::umount2(path_.c_str(), MNT_DETACH);
  }
  // Empty when mounted, else why not.
  const std::string& error() const { return error_; }
  // Kilobytes in use now.
  int used_kb() const {
    struct statvfs fs {};
    if (::statvfs(path_.c_str(), &fs) != 0) return 0;
    return static_cast<int>((fs.f_blocks - fs.f_bfree) * fs.f_frsize / 1024);
  }
  bool Resize(int size_kb) {
    const std::string options = "size=" + std::to_string(size_kb) + "k";
    return ::mount("tmpfs", path_.c_str(), "tmpfs", MS_REMOUNT, options.c_str()) == 0;
  }

 private:
  std::string path_, error_;
};

class StorageFaults : public ::testing::Test {
 protected:
  void SetUp() override {
    if (::geteuid() != 0) GTEST_SKIP() << "mounting a small tmpfs as a data dir needs root";
    mount_ = std::make_unique<TmpfsMount>(dir_.path() + "/disk", 64 * 1024);
    if (!mount_->error().empty()) GTEST_SKIP() << "cannot mount a tmpfs here: " << mount_->error();
  }
  void TearDown() override {
    server_.reset();
    mount_.reset();
  }
  void StartServer() {
    server_ = std::make_unique<testing::ChildProcess>(std::vector<std::string>{
        TETHER_SERVER_BINARY, "--listen", address_.empty() ? "127.0.0.1:0" : address_, "--data-dir",
        data_dir_.empty() ? dir_.path() + "/disk/maps" : data_dir_});
    address_ = server_->WaitForLine("listening on ");
    ASSERT_FALSE(address_.empty());
    auto c = client::PoseGraphClient::Connect(address_);
    ASSERT_TRUE(c.ok()) << c.status();
    client_ = std::move(*c);
  }
  void CreateMap() {
    grpc::ClientContext ctx;
    v1::CreateMapRequest request;
    request.set_name("m");
    v1::CreateMapResponse response;
    ASSERT_TRUE(client_->stub().CreateMap(&ctx, request, &response).ok());
    grpc::ClientContext t;
    v1::AddTrajectoryRequest trajectory;
    trajectory.set_map("m");
    trajectory.set_name("robot");
    v1::AddTrajectoryResponse added;
    ASSERT_TRUE(client_->stub().AddTrajectory(&t, trajectory, &added).ok());
  }
  // Nodes first..first+count-1 in a chain, with their odometry edges, in one AddNodes.
  grpc::Status AddBatch(uint64_t first, uint64_t count) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    v1::AddNodesRequest request;
    request.set_map("m");
    for (uint64_t id = first; id < first + count; ++id) {
      v1::Node* n = request.add_nodes();
      n->set_id(id);
      n->set_trajectory("robot");
      n->mutable_t_map_node()->set_x(static_cast<double>(id));
      n->mutable_t_map_node()->set_qw(1.0);
      if (id == 0) continue;
      v1::Edge* e = request.add_edges();
      e->set_id(id);
      e->set_from_id(id - 1);
      e->set_to_id(id);
      e->set_kind(v1::EDGE_KIND_ODOMETRY);
      e->mutable_t_from_to()->set_x(1.0);
      e->mutable_t_from_to()->set_qw(1.0);
      for (int r = 0; r < 6; ++r)
        for (int c = 0; c < 6; ++c) e->mutable_information()->add_values(r == c ? 100.0 : 0.0);
    }
    v1::AddNodesResponse response;
    return client_->stub().AddNodes(&ctx, request, &response);
  }
  std::set<uint64_t> StoredNodes() {
    auto poses = client_->AllPoses("m");
    EXPECT_TRUE(poses.ok()) << poses.status();
    std::set<uint64_t> ids;
    if (poses.ok()) {
      for (const auto& p : *poses) ids.insert(p.id());
    }
    return ids;
  }
  void ExpectNodes(uint64_t count) {
    const std::set<uint64_t> ids = StoredNodes();
    EXPECT_EQ(ids.size(), count);
    if (!ids.empty()) {
      EXPECT_EQ(*ids.rbegin(), count - 1);
    }
  }

  testing::TempDir dir_;
  std::unique_ptr<TmpfsMount> mount_;
  std::unique_ptr<testing::ChildProcess> server_;
  std::string address_, data_dir_;
  std::unique_ptr<client::PoseGraphClient> client_;
};

constexpr uint64_t kBatch = 500;

TEST_F(StorageFaults, AFullDataDirRefusesTheWriteKeepsWhatWasAcknowledgedAndRecovers) {
  StartServer();
  CreateMap();
  // Shrink the disk to what is used now plus a little, then write until a batch is refused.
  ASSERT_TRUE(mount_->Resize(2 * 1024));
  uint64_t acknowledged = 0;
  grpc::Status refused;
  for (int batch = 0; batch < 200; ++batch) {
    refused = AddBatch(acknowledged, kBatch);
    if (!refused.ok()) break;
    acknowledged += kBatch;
  }
  ASSERT_FALSE(refused.ok()) << "2 MB never filled up";
  ASSERT_GT(acknowledged, 0u);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  EXPECT_THAT(refused.error_message(), HasSubstr("full"));
  // Reads go on and show exactly what was acknowledged: the refused batch left nothing behind.
  ExpectNodes(acknowledged);
  // Space again: the same batch, retried, goes through without a restart.
  ASSERT_TRUE(mount_->Resize(64 * 1024));
  const grpc::Status retried = AddBatch(acknowledged, kBatch);
  ASSERT_TRUE(retried.ok()) << retried.error_message();
  acknowledged += kBatch;
  // And all of it is durable.
  server_->Signal(SIGTERM);
  EXPECT_EQ(server_->Wait(30), 0);
  StartServer();
  ExpectNodes(acknowledged);
}

TEST_F(StorageFaults, ADataDirTheKernelTurnsReadOnlyRefusesWritesServesReadsAndRecovers) {
  std::string output;
  const std::string image = dir_.path() + "/ext4.img", disk = dir_.path() + "/disk/ext4";
  if (testing::RunCommand("command -v mkfs.ext4 e2fsck losetup", &output) != 0)
    GTEST_SKIP() << "needs e2fsprogs and util-linux: " << output;
  ASSERT_EQ(testing::RunCommand("truncate -s 32M " + image + " && mkfs.ext4 -q " + image + " && mkdir -p " + disk,
                                &output), 0) << output;
  if (testing::RunCommand("mount -o loop,errors=remount-ro " + image + " " + disk, &output) != 0)
    GTEST_SKIP() << "cannot mount a loop device here: " << output;
  const std::string umount = "umount " + disk;
  // Unmounted however the test ends (the loop device goes with it: mount -o loop autoclears).
  struct Unmount {
    std::string path;
    ~Unmount() { ::umount2(path.c_str(), MNT_DETACH); }
  } unmount_at_end{disk};
  ASSERT_EQ(testing::RunCommand("basename $(findmnt -n -o SOURCE " + disk + ")", &output), 0) << output;
  const std::string device = output.substr(0, output.find('\n'));
  data_dir_ = disk + "/maps";
  StartServer();
  CreateMap();
  ASSERT_TRUE(AddBatch(0, kBatch).ok());
  // A file-system error: the kernel remounts the disk read-only under the running server.
  ASSERT_EQ(testing::RunCommand("echo 1 > /sys/fs/ext4/" + device + "/trigger_fs_error", &output), 0) << output;
  // The journal aborts at once (the write fails with EIO); the kernel switches the mount to
  // read-only a moment later, from a work queue.
  grpc::Status refused = AddBatch(kBatch, kBatch);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::UNAVAILABLE) << refused.error_message();
  EXPECT_THAT(refused.error_message(), HasSubstr("the data dir"));
  // Read-only shows as "ro" or, on recent kernels, "emergency_ro" (the mount stays "rw").
  const auto read_only = [&] {
    testing::RunCommand("findmnt -n -o OPTIONS " + disk, &output);
    return output.rfind("ro,", 0) == 0 || output.find("emergency_ro") != std::string::npos;
  };
  for (int i = 0; i < 100 && !read_only(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_TRUE(read_only()) << "the disk did not turn read-only: " << output;
  refused = AddBatch(kBatch, kBatch);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::UNAVAILABLE) << refused.error_message();
  EXPECT_THAT(refused.error_message(), HasSubstr("read-only"));
  ExpectNodes(kBatch);  // reads go on
  // The operator's repair: stop, check the file system, mount it again, start.
  server_->Signal(SIGTERM);
  server_->Wait(30);
  ASSERT_EQ(testing::RunCommand(umount + " && (e2fsck -fy " + image + " >/dev/null; true) && mount -o loop " + image +
                                    " " + disk, &output), 0) << output;
  StartServer();
  ExpectNodes(kBatch);
  const grpc::Status retried = AddBatch(kBatch, kBatch);
  EXPECT_TRUE(retried.ok()) << retried.error_message();
  ExpectNodes(2 * kBatch);
  server_.reset();
  client_.reset();
}

// The frontend's keyframe store fills up mid-stream: the stream ends RESOURCE_EXHAUSTED, every
// scan acknowledged before is kept, and once there is space the client resends from the first
// unacknowledged scan and the whole run goes through.
TEST_F(StorageFaults, AFullFrontendStoreEndsTheStreamKeepsAcknowledgedScansAndRecovers) {
  std::string output;
  ASSERT_EQ(testing::RunCommand(std::string(TETHER_CLI_BINARY) + " simulate --preset office --seed 4 --lidar 3d "
                                    "--max-scans 80 -o " + dir_.path() + "/run", &output), 0) << output;
  auto source = io::ScanSource::Open(dir_.path() + "/run/robot_0", io::ScanSourceOptions{});
  ASSERT_TRUE(source.ok()) << source.status();
  std::vector<v1::Scan> scans;
  for (size_t k = 0; k < (*source)->size(); ++k) {
    auto scan = (*source)->Read(k);
    ASSERT_TRUE(scan.ok()) << scan.status();
    v1::Scan message;
    ASSERT_TRUE(client::PackScan(**source, k, *scan, false, &message).ok());
    message.set_map("m");
    message.set_trajectory("robot");
    scans.push_back(std::move(message));
  }
  testing::ChildProcess backend({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir_.path() + "/maps"});
  const std::string backend_address = backend.WaitForLine("listening on ");
  ASSERT_FALSE(backend_address.empty());
  testing::ChildProcess frontend({TETHER_FRONTEND_BINARY, "--listen", "127.0.0.1:0", "--backend", backend_address,
                                  "--data-dir", dir_.path() + "/disk/keyframes"});
  const std::string frontend_address = frontend.WaitForLine("listening on ");
  ASSERT_FALSE(frontend_address.empty());
  auto stub = client::ConnectFrontend(frontend_address);
  ASSERT_TRUE(stub);
  // Room for a few keyframes beyond the empty store.
  ASSERT_TRUE(mount_->Resize(mount_->used_kb() + 1024));

  // Streams scans from `first` on; returns how many were acknowledged and the stream's status.
  const auto stream_from = [&](size_t first, size_t* acknowledged) {
    grpc::ClientContext ctx;
    auto stream = stub->StreamScans(&ctx);
    std::thread writer([&] {
      for (size_t k = first; k < scans.size(); ++k) {
        if (!stream->Write(scans[k])) break;
      }
      stream->WritesDone();
    });
    v1::ScanResult result;
    while (stream->Read(&result)) *acknowledged = std::max(*acknowledged, static_cast<size_t>(result.scan_id()) + 1);
    writer.join();
    return stream->Finish();
  };
  size_t acknowledged = 0;
  const grpc::Status refused = stream_from(0, &acknowledged);
  ASSERT_FALSE(refused.ok()) << "1 MB held all " << scans.size() << " scans";
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  EXPECT_THAT(refused.error_message(), HasSubstr("full"));
  ASSERT_GT(acknowledged, 0u);
  ASSERT_LT(acknowledged, scans.size());

  ASSERT_TRUE(mount_->Resize(64 * 1024));
  const grpc::Status resumed = stream_from(acknowledged, &acknowledged);
  ASSERT_TRUE(resumed.ok()) << resumed.error_message();
  EXPECT_EQ(acknowledged, scans.size());
  grpc::ClientContext ctx;
  v1::GetScanPosesRequest request;
  request.set_map("m");
  request.set_trajectory("robot");
  v1::GetScanPosesResponse poses;
  ASSERT_TRUE(stub->GetScanPoses(&ctx, request, &poses).ok());
  EXPECT_EQ(static_cast<size_t>(poses.poses_size()), scans.size());
}

}  // namespace
}  // namespace tether
