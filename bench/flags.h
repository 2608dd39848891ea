#pragma once
// The benches' command lines, read by CLI11 as the project's binaries read theirs: --help lists
// the flags; a bad command line (an unknown flag, a flag without its value, a value that is not
// what the flag takes) prints what is wrong and exits with code 2.

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <string>

#include <CLI/CLI.hpp>

namespace tether::bench {

// Seeds and counts: digits only. CLI11 alone reads "-3" into an unsigned seed as 2^64 - 3.
inline CLI::Validator Whole() {
  return CLI::Validator(
      [](std::string& value) {
        const bool digits = !value.empty() && std::all_of(value.begin(), value.end(),
                                                          [](unsigned char c) { return std::isdigit(c); });
        return digits ? std::string() : "takes a whole number, not " + value;
      },
      "WHOLE");
}

// Counts that must be at least one (runs, threads, scans).
inline CLI::Validator Positive() {
  return CLI::Validator(
      [](std::string& value) {
        std::string why = Whole()(value);
        if (why.empty() && value.find_first_not_of('0') == std::string::npos) why = "takes at least 1, not " + value;
        return why;
      },
      "POSITIVE");
}

// Parses argv into `app`; --help prints the flags and exits 0, a bad command line exits 2.
inline void ParseOrExit(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    std::exit(code == 0 ? 0 : 2);
  }
}

}  // namespace tether::bench
