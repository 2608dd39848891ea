// tether: command-line tool. `tether optimize` runs embedded; `tether --server HOST:PORT map|graph`
// talks to a tether-server. Exit code 0 on success, 1 on an error (one line on stderr), 2 on
// bad usage.

#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>
#include <glog/logging.h>

#include "absl/strings/str_cat.h"
#include "client/channel_security.h"
#include "client/commands.h"
#include "client/reconstruct_command.h"

int main(int argc, char** argv) {
  google::InitGoogleLogging(argv[0]);
  CLI::App app{"tether: pose-graph SLAM backend tools"};
  app.require_subcommand(1);
  std::string server = "127.0.0.1:50051";
  app.add_option("--server", server, "tether-server HOST:PORT, or the servers of map shards 0..N-1 as A,B,...")->envname("TETHER_SERVER");
  tether::client::ChannelSecurity security;  // for the server and frontends alike
  tether::client::AddChannelSecurityOptions(&app, &security);
  tether::cli::Action action;
  tether::cli::AddEmbeddedCommands(&app, &action);
  tether::cli::AddEvalCommand(&app, &action);
  tether::cli::AddSimulateCommand(&app, &action);
  tether::cli::AddRegisterCommand(&app, &action);
  tether::cli::AddOdometryCommand(&app, &action);
  tether::cli::AddReplayCommand(&app, &action);
  tether::cli::AddLoopsCommand(&app, &action);
  tether::cli::AddMappingCommands(&app, &action);
  tether::cli::AddReconstructCommand(&app, &action);
  tether::cli::AddExportCommand(&app, &action);
  tether::cli::AddRemoteCommands(&app, &server, &action);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }
  if (auto s = tether::client::SetChannelSecurity(security); !s.ok()) {
    tether::cli::FailStatus(s);
    return 2;
  }
  return action ? action() : 2;
}
