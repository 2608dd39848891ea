// The one-line error report every command of the tether tools ends with.

#include <cstdio>
#include <string>

#include "absl/strings/str_cat.h"
#include "cli/commands.h"

namespace tether::cli {

int Fail(const std::string& message) {
  std::fprintf(stderr, "tether: %s\n", message.c_str());
  return 1;
}

int FailStatus(const absl::Status& status) {
  return Fail(absl::StrCat(absl::StatusCodeToString(status.code()), ": ", status.message()));
}

}  // namespace tether::cli
