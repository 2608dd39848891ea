#pragma once
// The `tether` tool starts in ~8 ms because it links only the cores. What needs heavier
// libraries runs in executables of its own, installed next to it, which `tether` executes in
// its place: tether-remote (every command that talks to a service: gRPC, protobuf and OpenSSL
// add ~10 ms of dynamic linking to each start) and tether-reconstruct (OpenVDB, ~34 ms).

#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "cli/commands.h"

namespace tether::cli {

// Replaces this process by the executable `name` from this executable's own folder, with
// `arguments` as its argv (arguments[0] is the argv[0] it sees). Returns only on failure: one
// line on stderr and exit code 1.
int ExecuteSiblingTool(const std::string& name, std::vector<std::string> arguments);

// The commands that talk to services (map, graph, health, replay, loops, export), one line
// each for the help.
struct RemoteCommandName {
  const char* name;
  const char* description;
};
const std::vector<RemoteCommandName>& RemoteCommandNames();
const char* RemoteCommandDescription(const std::string& name);

// Registers each remote command on `app` as a pass-through: when chosen, the whole command line
// (argc, argv) goes unchanged to tether-remote, which parses it, --help included.
void AddForwardedRemoteCommands(CLI::App* app, int argc, char** argv, Action* action);

}  // namespace tether::cli
