#pragma once
// Whole-file reads and writes with errors that name the file.

#include <string>
#include <string_view>

#include "absl/status/statusor.h"

namespace tether::io {

// NotFound when the file cannot be opened, DataLoss when reading fails.
absl::StatusOr<std::string> ReadFile(const std::string& path);
// Replaces the file; PermissionDenied when it cannot be opened, DataLoss when writing fails.
absl::Status WriteFile(const std::string& path, std::string_view bytes);

}  // namespace tether::io
