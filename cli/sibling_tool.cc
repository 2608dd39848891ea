#include "cli/sibling_tool.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <system_error>

#include "absl/strings/str_cat.h"

namespace tether::cli {

int ExecuteSiblingTool(const std::string& name, std::vector<std::string> arguments) {
  std::error_code error;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", error);
  if (error) return Fail(absl::StrCat("cannot find tether's own folder: ", error.message()));
  const std::filesystem::path tool = self.parent_path() / name;
  if (arguments.empty()) arguments.push_back(tool.string());
  std::vector<char*> argv;
  for (std::string& a : arguments) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::fflush(stdout);
  std::fflush(stderr);
  execv(tool.c_str(), argv.data());
  // execv returns only on failure.
  return Fail(absl::StrCat("cannot run ", tool.string(), " (installed next to tether?): ", std::strerror(errno)));
}

const std::vector<RemoteCommandName>& RemoteCommandNames() {
  static const std::vector<RemoteCommandName> names = {
      {"map", "create, list, show or delete maps"},
      {"graph", "import, optimise, read and export graphs"},
      {"health", "ask --server (a tether-server or tether-frontend) whether it is serving; exit 0 if so"},
      {"replay", "stream a run folder or CARMEN log through a tether-frontend, then optimise"},
      {"loops", "a map's loop closures, from a tether-frontend"},
      {"export", "a map's graph or trajectories (from --backend), scan poses or a reconstruction bundle (from --frontend)"},
  };
  return names;
}

const char* RemoteCommandDescription(const std::string& name) {
  for (const RemoteCommandName& command : RemoteCommandNames()) {
    if (name == command.name) return command.description;
  }
  return "";
}

void AddForwardedRemoteCommands(CLI::App* app, int argc, char** argv, Action* action) {
  const std::vector<std::string> arguments(argv, argv + argc);
  for (const RemoteCommandName& command : RemoteCommandNames()) {
    CLI::App* cmd = app->add_subcommand(command.name, command.description);
    cmd->set_help_flag();  // tether-remote prints the command's own help
    cmd->allow_extras();
    cmd->prefix_command();
    cmd->callback([arguments, action] {
      *action = [arguments] { return ExecuteSiblingTool("tether-remote", arguments); };
    });
  }
}

}  // namespace tether::cli
