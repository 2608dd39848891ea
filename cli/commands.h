#pragma once
// Sub-commands of the `tether` tool. Each Add* registers its commands on the app and stores the
// action to run in *action; an action returns the process exit code.

#include <functional>
#include <string>

#include <CLI/CLI.hpp>

#include "absl/status/status.h"

namespace tether::cli {

using Action = std::function<int()>;

// Prints "tether: MESSAGE" on stderr and returns exit code 1.
int Fail(const std::string& message);
// The same with the status code's name first.
int FailStatus(const absl::Status& status);

// Commands that link the cores and need no server: optimize.
void AddEmbeddedCommands(CLI::App* app, Action* action);
// `odometry`: LiDAR keyframe odometry over a run folder, embedded.
void AddOdometryCommand(CLI::App* app, Action* action);
// `register`: point-cloud registration, embedded.
void AddRegisterCommand(CLI::App* app, Action* action);
// `simulate`: seeded LiDAR runs with ground truth.
void AddSimulateCommand(CLI::App* app, Action* action);
// `replay`: streams a run through a tether-frontend and writes every scan's optimised pose.
void AddReplayCommand(CLI::App* app, Action* action);
// `loops`: a map's loop-closure candidates and verdicts, from a tether-frontend.
void AddLoopsCommand(CLI::App* app, Action* action);
// `eval`: trajectory accuracy metrics and plots.
void AddEvalCommand(CLI::App* app, Action* action);
// `bundle`, `occupancy`, `mesh-eval`, `render`: reconstruction bundles and maps, embedded.
// (`reconstruct`: reconstruct_command.h.)
void AddMappingCommands(CLI::App* app, Action* action);
// `export`: graphs and trajectories from a tether-server, scan poses and reconstruction
// bundles from a tether-frontend.
void AddExportCommand(CLI::App* app, Action* action);
// Writes a map's graph (g2o, open3d) or a trajectory (tum, kitti) from the server to `output`.
int RunBackendExport(const std::string& server, const std::string& map, const std::string& format,
                     const std::string& trajectory, const std::string& output);
// Commands that talk to a tether-server at *server: map ..., graph ...
void AddRemoteCommands(CLI::App* app, const std::string* server, Action* action);
// `graph stream`: a g2o graph streamed node by node into a live map, with its latencies.
void AddStreamCommand(CLI::App* graph_cmd, const std::string* server, Action* action);

}  // namespace tether::cli
