#pragma once
// One way for every binary and bench that reads its command line with CLI11 to end on it:
// --help prints the options and exits 0; a bad command line (an unknown option, a missing or
// unreadable value) prints what is wrong and exits with code 2. Include it in mains only: it
// brings in CLI11.

#include <cstdlib>

#include <CLI/CLI.hpp>

namespace tether {

inline void ParseCommandLineOrExit(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    std::exit(code == 0 ? 0 : 2);
  }
}

}  // namespace tether
