// tether: command-line tool. The embedded commands (optimize, register, simulate, eval, ...) run
// here; the commands that talk to services (map, graph, health, replay, loops, export) run in
// tether-remote, which this executes with the same command line (sibling_tool.h says why).
// Exit code 0 on success, 1 on an error (one line on stderr), 2 on bad usage.

#include <glog/logging.h>

#include <CLI/CLI.hpp>
#include <string>

#include "cli/commands.h"
#include "cli/reconstruct_command.h"
#include "cli/sibling_tool.h"
#include "client/channel_options.h"
#include "common/command_line.h"

int main(int argc, char** argv) {
  google::InitGoogleLogging(argv[0]);
  CLI::App app{"tether: pose-graph SLAM backend tools"};
  app.require_subcommand(1);
  // Accepted here so that they may precede any command; tether-remote reads them.
  std::string server;
  tether::client::ChannelSecurity security;
  tether::client::AddServerOptions(&app, &server, &security);
  tether::cli::Action action;
  tether::cli::AddEmbeddedCommands(&app, &action);
  tether::cli::AddEvalCommand(&app, &action);
  tether::cli::AddSimulateCommand(&app, &action);
  tether::cli::AddRegisterCommand(&app, &action);
  tether::cli::AddOdometryCommand(&app, &action);
  tether::cli::AddMappingCommands(&app, &action);
  tether::cli::AddReconstructCommand(&app, &action);
  tether::cli::AddForwardedRemoteCommands(&app, argc, argv, &action);
  tether::ParseCommandLineOrExit(app, argc, argv);
  return action ? action() : 2;
}
