// `tether reconstruct` forwards to tether-reconstruct (see reconstruct_command.h).

#include "cli/reconstruct_command.h"

#include <memory>
#include <utility>

#include "absl/strings/str_format.h"
#include "cli/sibling_tool.h"

namespace tether::cli {

void AddReconstructOptions(CLI::App* cmd, ReconstructArgs* args) {
  cmd->add_option("bundle", args->bundle, "bundle folder (poses.txt, scans/, meta.json)")->required();
  cmd->add_option("--voxel", args->voxel, "voxel edge, metres");
  cmd->add_option("--trunc", args->trunc, "truncation distance, metres");
  cmd->add_flag("--space-carving", args->space_carving, "update the whole ray, erasing what moved away");
  cmd->add_option("--tv", args->tv, "total-variation regularisation LAMBDA,ITERATIONS before meshing");
  cmd->add_option("--min-weight", args->min_weight, "observations a voxel needs to be meshed");
  cmd->add_option("--min-range", args->min_range, "ignore returns closer than this, metres");
  cmd->add_option("--max-range", args->max_range, "ignore returns farther than this, metres (0: all)");
  cmd->add_option("-o,--out", args->out, "mesh PLY to write")->required();
  cmd->add_option("--report", args->report, "JSON report: timings, points/s, voxels, memory");
}

std::vector<std::string> ReconstructArguments(const ReconstructArgs& args) {
  // %.17g keeps every double exactly; the bundle goes after "--" so that a folder named like
  // an option stays a folder.
  const auto number = [](double value) { return absl::StrFormat("%.17g", value); };
  std::vector<std::string> argv = {"--voxel",     number(args.voxel),     "--trunc",     number(args.trunc),
                                   "--min-weight", number(args.min_weight), "--min-range", number(args.min_range),
                                   "--max-range", number(args.max_range), "-o",          args.out};
  if (args.space_carving) argv.push_back("--space-carving");
  if (!args.tv.empty()) argv.insert(argv.end(), {"--tv", args.tv});
  if (!args.report.empty()) argv.insert(argv.end(), {"--report", args.report});
  argv.insert(argv.end(), {"--", args.bundle});
  return argv;
}

namespace {

int ExecuteReconstructTool(const ReconstructArgs& args) {
  std::vector<std::string> arguments = ReconstructArguments(args);
  arguments.insert(arguments.begin(), "tether-reconstruct");
  return ExecuteSiblingTool("tether-reconstruct", std::move(arguments));
}

}  // namespace

void AddReconstructCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<ReconstructArgs>();
  CLI::App* cmd = app->add_subcommand("reconstruct", "TSDF-integrate a bundle and write its marching-cubes mesh");
  AddReconstructOptions(cmd, args.get());
  cmd->callback([args, action] { *action = [args] { return ExecuteReconstructTool(*args); }; });
}

}  // namespace tether::cli
