// API test of TLS and authorisation: both services with a certificate, a client CA and an
// access policy; the real `tether` CLI as clients with and without credentials.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>

#include "absl/strings/str_cat.h"
#include "client/pose_graph_client.h"
#include "common/io/file_io.h"
#include "tests/api/process.h"
#include "tests/test_util.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

// A CA, a server certificate for localhost / 127.0.0.1 and a client certificate for robot-b.
void MakePki(const std::string& dir) {
  const std::string ec = "-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes";
  std::string output;
  const auto run = [&](const std::string& command) {
    ASSERT_EQ(testing::RunCommand("cd " + dir + " && " + command, &output), 0) << command << "\n" << output;
  };
  run("openssl req -x509 " + ec + " -keyout ca.key -out ca.pem -days 2 -subj /CN=tether-test-ca");
  for (const auto& [name, san] : {std::pair<std::string, std::string>{"server", "DNS:localhost,IP:127.0.0.1"},
                                  {"client", "DNS:robot-b"}}) {
    run("openssl req " + ec + " -keyout " + name + ".key -out " + name + ".csr -subj /CN=" + name);
    run("printf 'subjectAltName=" + san + "' > " + name + ".ext");
    run("openssl x509 -req -in " + name + ".csr -CA ca.pem -CAkey ca.key -CAcreateserial -days 2 -out " + name +
        ".pem -extfile " + name + ".ext");
  }
}

constexpr const char* kPolicy = R"({
  "tokens": [
    {"identity": "ops", "token": "ops-token-0123456789"},
    {"identity": "robot-a", "token": "robot-a-token-0123456789"},
    {"identity": "viewer", "token": "viewer-token-0123456789"},
    {"identity": "frontend", "token": "frontend-token-0123456789"}
  ],
  "grants": [
    {"identity": "ops", "maps": "*", "role": "admin"},
    {"identity": "robot-a", "maps": "fleet-*", "role": "write"},
    {"identity": "viewer", "maps": "*", "role": "read"},
    {"identity": "frontend", "maps": "*", "role": "write"},
    {"identity": "cert:robot-b", "maps": "fleet-*", "role": "write"}
  ]
})";

class SecurityApi : public ::testing::Test {
 protected:
  void SetUp() override {
    MakePki(dir_.path());
    std::ofstream(dir_.path() + "/policy.json") << kPolicy;
    for (const char* who : {"ops", "robot-a", "viewer", "frontend"}) {
      std::ofstream(dir_.path() + "/" + who + ".token") << who << "-token-0123456789\n";
    }
  }
  std::vector<std::string> TlsServerFlags() const {
    return {"--tls-cert", dir_.path() + "/server.pem", "--tls-key", dir_.path() + "/server.key", "--tls-client-ca",
            dir_.path() + "/ca.pem", "--auth", dir_.path() + "/policy.json"};
  }
  // The CLI over TLS as `who` (a token name, "cert" for robot-b's certificate, "" for nobody).
  std::string As(const std::string& who, const std::string& address, const std::string& args) const {
    std::string c = absl::StrCat(TETHER_CLI_BINARY, " --server ", address, " --tls-ca ", dir_.path(), "/ca.pem");
    if (who == "cert") {
      absl::StrAppend(&c, " --tls-cert ", dir_.path(), "/client.pem --tls-key ", dir_.path(), "/client.key");
    } else if (!who.empty()) {
      absl::StrAppend(&c, " --token-file ", dir_.path(), "/", who, ".token");
    }
    return absl::StrCat(c, " ", args);
  }
  int Run(const std::string& command) { return testing::RunCommand(command, &output_); }

  testing::TempDir dir_;
  std::string output_;
};

TEST_F(SecurityApi, EveryCallNeedsAnIdentityWithTheRightRoleOverTls) {
  std::vector<std::string> argv = {TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir_.path() + "/data"};
  for (const std::string& f : TlsServerFlags()) argv.push_back(f);
  testing::ChildProcess server(argv);
  const std::string address = server.WaitForLine("listening on ");
  ASSERT_FALSE(address.empty());

  // Plain text to a TLS port gets nowhere; TLS without credentials is UNAUTHENTICATED.
  EXPECT_NE(Run(absl::StrCat(TETHER_CLI_BINARY, " --server ", address, " map list")), 0);
  EXPECT_NE(Run(As("", address, "map list")), 0);
  EXPECT_THAT(output_, HasSubstr("UNAUTHENTICATED"));
  // A token alone without TLS is refused by the client itself: it never travels in clear.
  EXPECT_EQ(Run(absl::StrCat(TETHER_CLI_BINARY, " --server ", address, " --token-file ", dir_.path(),
                             "/ops.token map list")),
            2);
  EXPECT_THAT(output_, HasSubstr("need TLS"));

  // Roles: viewer reads, robot-a writes fleet-* maps, ops administers.
  EXPECT_NE(Run(As("viewer", address, "map create fleet-1")), 0);
  EXPECT_THAT(output_, HasSubstr("PERMISSION_DENIED: 'viewer' may not write map 'fleet-1'"));
  ASSERT_EQ(Run(As("robot-a", address, "map create fleet-1")), 0) << output_;
  EXPECT_NE(Run(As("robot-a", address, "map create lab")), 0);
  EXPECT_THAT(output_, HasSubstr("PERMISSION_DENIED"));
  ASSERT_EQ(Run(absl::StrCat(TETHER_CLI_BINARY, " generate-graph --shape sphere --nodes 50 -o ", dir_.path(), "/g.g2o")),
            0)
      << output_;
  ASSERT_EQ(Run(As("robot-a", address, absl::StrCat("graph import fleet-1 ", dir_.path(), "/g.g2o --trajectory robot"))),
            0)
      << output_;
  ASSERT_EQ(Run(As("robot-a", address, "graph optimize fleet-1")), 0) << output_;
  ASSERT_EQ(Run(As("viewer", address, "graph poses fleet-1")), 0) << output_;
  EXPECT_NE(Run(As("viewer", address, "graph optimize fleet-1")), 0);
  EXPECT_THAT(output_, HasSubstr("PERMISSION_DENIED"));
  EXPECT_NE(Run(As("robot-a", address, "map delete fleet-1")), 0);
  EXPECT_THAT(output_, HasSubstr("may not admin map 'fleet-1'"));
  // The client certificate's name is an identity too.
  ASSERT_EQ(Run(As("cert", address, "map create fleet-2")), 0) << output_;
  EXPECT_NE(Run(As("cert", address, "map create lab")), 0);
  EXPECT_THAT(output_, HasSubstr("'cert:robot-b' may not write map 'lab'"));
  ASSERT_EQ(Run(As("ops", address, "map create lab")), 0) << output_;
  // Listing shows only what the caller may read.
  ASSERT_EQ(Run(As("robot-a", address, "map list")), 0) << output_;
  EXPECT_THAT(output_, HasSubstr("fleet-1"));
  EXPECT_THAT(output_, ::testing::Not(HasSubstr("lab")));
  ASSERT_EQ(Run(As("ops", address, "map delete fleet-1")), 0) << output_;

  // Every RPC of the API, called over TLS without credentials, is UNAUTHENTICATED.
  auto ca = io::ReadFile(dir_.path() + "/ca.pem");
  ASSERT_TRUE(ca.ok());
  grpc::SslCredentialsOptions ssl;
  ssl.pem_root_certs = *ca;
  auto stub = v1::PoseGraph::NewStub(grpc::CreateChannel(address, grpc::SslCredentials(ssl)));
  std::vector<std::pair<std::string, grpc::Status>> calls;
  const auto call = [&](const std::string& name, auto method, auto request, auto response) {
    grpc::ClientContext ctx;
    calls.emplace_back(name, ((*stub).*method)(&ctx, request, &response));
  };
  v1::CreateMapRequest create;
  create.set_name("fleet-9");
  call("CreateMap", &v1::PoseGraph::Stub::CreateMap, create, v1::CreateMapResponse());
  v1::GetMapRequest get;
  get.set_name("lab");
  call("GetMap", &v1::PoseGraph::Stub::GetMap, get, v1::MapInfo());
  call("ListMaps", &v1::PoseGraph::Stub::ListMaps, v1::ListMapsRequest(), v1::ListMapsResponse());
  v1::DeleteMapRequest remove;
  remove.set_name("lab");
  call("DeleteMap", &v1::PoseGraph::Stub::DeleteMap, remove, v1::DeleteMapResponse());
  v1::UpdateMapSettingsRequest settings;
  settings.set_map("lab");
  call("UpdateMapSettings", &v1::PoseGraph::Stub::UpdateMapSettings, settings, v1::MapInfo());
  v1::AddTrajectoryRequest trajectory;
  trajectory.set_map("lab");
  trajectory.set_name("t");
  call("AddTrajectory", &v1::PoseGraph::Stub::AddTrajectory, trajectory, v1::AddTrajectoryResponse());
  v1::AddNodesRequest nodes;
  nodes.set_map("lab");
  call("AddNodes", &v1::PoseGraph::Stub::AddNodes, nodes, v1::AddNodesResponse());
  v1::AddEdgesRequest edges;
  edges.set_map("lab");
  call("AddEdges", &v1::PoseGraph::Stub::AddEdges, edges, v1::AddEdgesResponse());
  v1::RemoveEdgesRequest remove_edges;
  remove_edges.set_map("lab");
  call("RemoveEdges", &v1::PoseGraph::Stub::RemoveEdges, remove_edges, v1::RemoveEdgesResponse());
  v1::OptimizeRequest optimize;
  optimize.set_map("lab");
  call("Optimize", &v1::PoseGraph::Stub::Optimize, optimize, v1::OptimizeResponse());
  v1::MergeMapsRequest merge;
  merge.set_target("lab");
  merge.set_source("fleet-2");
  call("MergeMaps", &v1::PoseGraph::Stub::MergeMaps, merge, v1::MergeMapsResponse());
  v1::GetPosesRequest poses;
  poses.set_map("lab");
  call("GetPoses", &v1::PoseGraph::Stub::GetPoses, poses, v1::GetPosesResponse());
  {
    grpc::ClientContext ctx;
    v1::WatchPosesRequest watch;
    watch.set_map("lab");
    auto reader = stub->WatchPoses(&ctx, watch);
    v1::PoseUpdate update;
    while (reader->Read(&update)) {
    }
    calls.emplace_back("WatchPoses", reader->Finish());
  }
  {
    grpc::ClientContext ctx;
    v1::ExportGraphRequest exported;
    exported.set_map("lab");
    auto reader = stub->ExportGraph(&ctx, exported);
    v1::ExportGraphResponse chunk;
    while (reader->Read(&chunk)) {
    }
    calls.emplace_back("ExportGraph", reader->Finish());
  }
  {
    grpc::ClientContext ctx;
    v1::ImportGraphResponse response;
    auto writer = stub->ImportGraph(&ctx, &response);
    v1::ImportGraphRequest options;
    options.mutable_options()->set_map("lab");
    writer->Write(options);
    writer->WritesDone();
    calls.emplace_back("ImportGraph", writer->Finish());
  }
  for (const auto& [name, status] : calls) {
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAUTHENTICATED) << name << ": " << status.error_message();
  }
  {
    // StreamWrites answers each write: this one with UNAUTHENTICATED.
    grpc::ClientContext ctx;
    auto stream = stub->StreamWrites(&ctx);
    v1::WriteRequest write;
    write.set_map("lab");
    stream->Write(write);
    stream->WritesDone();
    v1::WriteResponse response;
    ASSERT_TRUE(stream->Read(&response));
    EXPECT_EQ(response.code(), static_cast<int>(grpc::StatusCode::UNAUTHENTICATED));
    stream->Finish();
  }
}

TEST_F(SecurityApi, TheFrontendAuthorisesEachScanAndReachesTheBackendWithItsOwnToken) {
  std::vector<std::string> backend_argv = {TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir",
                                           dir_.path() + "/backend"};
  for (const std::string& f : TlsServerFlags()) backend_argv.push_back(f);
  testing::ChildProcess backend(backend_argv);
  const std::string backend_address = backend.WaitForLine("listening on ");
  ASSERT_FALSE(backend_address.empty());
  std::vector<std::string> frontend_argv = {TETHER_FRONTEND_BINARY, "--listen", "127.0.0.1:0", "--backend",
                                            backend_address, "--data-dir", dir_.path() + "/frontend",
                                            "--backend-tls-ca", dir_.path() + "/ca.pem", "--backend-token-file",
                                            dir_.path() + "/frontend.token"};
  for (const std::string& f : TlsServerFlags()) frontend_argv.push_back(f);
  testing::ChildProcess frontend(frontend_argv);
  const std::string frontend_address = frontend.WaitForLine("listening on ");
  ASSERT_FALSE(frontend_address.empty());
  const std::string run = dir_.path() + "/run";
  ASSERT_EQ(Run(absl::StrCat(TETHER_CLI_BINARY, " simulate --preset office --seed 2 --lidar 2d --max-scans 60 -o ", run)),
            0)
      << output_;
  const std::string replay = absl::StrCat("replay ", run, "/robot_0 --frontend ", frontend_address);
  EXPECT_NE(Run(As("", backend_address, replay + " --map fleet-5")), 0);
  EXPECT_THAT(output_, HasSubstr("no credentials: send a bearer token or a client certificate"));
  EXPECT_NE(Run(As("robot-a", backend_address, replay + " --map lab")), 0);
  EXPECT_THAT(output_, HasSubstr("'robot-a' may not write map 'lab'"));
  ASSERT_EQ(Run(As("robot-a", backend_address, replay + " --map fleet-5")), 0) << output_;
  // The keyframes reached the backend through the frontend's own credentials.
  ASSERT_EQ(Run(As("viewer", backend_address, "map show fleet-5")), 0) << output_;
  EXPECT_THAT(output_, HasSubstr("trajectory=robot_0(planar,"));
  // Without TLS a service listens on loopback only, unless told otherwise (--insecure).
  testing::ChildProcess refused({TETHER_FRONTEND_BINARY, "--listen", "0.0.0.0:0", "--backend", backend_address,
                                 "--data-dir", dir_.path() + "/frontend2"});
  EXPECT_EQ(refused.Wait(20), 1) << "listening without TLS on a non-loopback address needs --insecure";
}

}  // namespace
}  // namespace tether
