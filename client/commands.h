#pragma once
// Sub-commands of the `tether` tool. Each Add* registers its commands on the app and stores the
// action to run in *action; an action returns the process exit code.

#include <functional>
#include <string>

#include <CLI/CLI.hpp>

namespace tether::cli {

using Action = std::function<int()>;

// Prints "tether: MESSAGE" on stderr and returns exit code 1.
int Fail(const std::string& message);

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
// `bundle`, `reconstruct`: reconstruction bundles and TSDF meshes, embedded.
void AddMappingCommands(CLI::App* app, Action* action);
// Commands that talk to a tether-server at *server: map ..., graph ...
void AddRemoteCommands(CLI::App* app, const std::string* server, Action* action);

}  // namespace tether::cli
