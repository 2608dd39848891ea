// tether-remote: the `tether` commands that talk to a tether-server or tether-frontend over
// gRPC. `tether` executes it with its own command line (sibling_tool.h), so its usage reads
// as tether's. Exit code 0 on success, 1 on an error (one line on stderr), 2 on bad usage.

#include <glog/logging.h>

#include <CLI/CLI.hpp>
#include <string>

#include "cli/commands.h"
#include "client/channel_security.h"
#include "common/command_line.h"

int main(int argc, char** argv) {
  google::InitGoogleLogging(argv[0]);
  CLI::App app{"tether: pose-graph SLAM backend tools (commands that talk to the services)"};
  app.require_subcommand(1);
  // The security options serve the server and the frontends alike.
  std::string server;
  tether::client::ChannelSecurity security;
  tether::client::AddServerOptions(&app, &server, &security);
  tether::cli::Action action;
  tether::cli::AddReplayCommand(&app, &action);
  tether::cli::AddLoopsCommand(&app, &action);
  tether::cli::AddExportCommand(&app, &action);
  tether::cli::AddRemoteCommands(&app, &server, &action);
  tether::ParseCommandLineOrExit(app, argc, argv);
  if (auto s = tether::client::SetChannelSecurity(security); !s.ok()) {
    tether::cli::FailStatus(s);
    return 2;
  }
  return action ? action() : 2;
}
