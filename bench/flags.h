#pragma once
// The benches' command lines: pairs of --flag value.

#include <cstdio>
#include <cstdlib>
#include <functional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace tether::bench {

// What a flag's handler throws when the value is not one it takes; the message names why.
struct BadFlagValue : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// A whole value as a number (std::sto* alone read a prefix: "1e99" as an integer is 1).
inline double Real(const std::string& value) {
  size_t used = 0;
  const double number = std::stod(value, &used);
  if (used != value.size()) throw BadFlagValue("not a number");
  return number;
}
inline long long Integer(const std::string& value) {
  size_t used = 0;
  const long long number = std::stoll(value, &used);
  if (used != value.size()) throw BadFlagValue("not an integer");
  return number;
}
// A comma-separated list of numbers.
inline std::vector<double> Reals(const std::string& value) {
  std::vector<double> numbers;
  std::stringstream list(value);
  for (std::string item; std::getline(list, item, ',');) numbers.push_back(Real(item));
  return numbers;
}

// Hands each --flag value pair of argv to `take`, which returns false for a flag it does not
// know. A flag without a value, an unknown flag, or a value `take` cannot read (Real, Integer
// or std::sto* throw, or it throws BadFlagValue) ends the bench with one line on stderr and
// exit code 2.
inline void ParseFlags(const char* bench, int argc, char** argv,
                       const std::function<bool(const std::string& flag, const std::string& value)>& take) {
  for (int i = 1; i < argc; i += 2) {
    const std::string flag = argv[i];
    if (i + 1 >= argc) {
      std::fprintf(stderr, "%s: %s needs a value\n", bench, flag.c_str());
      std::exit(2);
    }
    const std::string value = argv[i + 1];
    bool known = false;
    try {
      known = take(flag, value);
    } catch (const BadFlagValue& e) {
      std::fprintf(stderr, "%s: %s %s: %s\n", bench, flag.c_str(), value.c_str(), e.what());
      std::exit(2);
    } catch (const std::logic_error&) {  // std::sto*: not a number, or out of range
      std::fprintf(stderr, "%s: %s takes a number, not %s\n", bench, flag.c_str(), value.c_str());
      std::exit(2);
    }
    if (!known) {
      std::fprintf(stderr, "%s: unknown argument %s\n", bench, flag.c_str());
      std::exit(2);
    }
  }
}

}  // namespace tether::bench
