#pragma once
// `tether reconstruct`: TSDF integration of a reconstruction bundle. The TSDF lives on OpenVDB,
// whose shared library alone costs ~34 ms of dynamic relocation at every process start, so it
// runs in its own executable, tether-reconstruct, next to tether: `tether reconstruct` parses
// and checks the options, then executes tether-reconstruct with them. Every other command
// starts without OpenVDB.

#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "cli/commands.h"

namespace tether::cli {

struct ReconstructArgs {
  std::string bundle, out, report, tv;
  double voxel = 0.1, trunc = 0.3, min_range = 0.0, max_range = 0.0;
  float min_weight = 1.0f;
  bool space_carving = false;
};

// Registers the positional bundle and the options on `cmd` (the subcommand, or an app of its own).
void AddReconstructOptions(CLI::App* cmd, ReconstructArgs* args);
// The arguments that make tether-reconstruct do what `args` says (without argv[0]).
std::vector<std::string> ReconstructArguments(const ReconstructArgs& args);
// `reconstruct` on the tether tool: executes tether-reconstruct from tether's own folder.
void AddReconstructCommand(CLI::App* app, Action* action);

}  // namespace tether::cli
