#pragma once
// The benches' command lines, read by CLI11 and ended as the binaries' are
// (ParseCommandLineOrExit, common/command_line.h: --help exits 0, a bad command line exits 2),
// with the checks their seeds and counts need.

#include <algorithm>
#include <cctype>
#include <string>

#include <CLI/CLI.hpp>

#include "common/command_line.h"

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

}  // namespace tether::bench
