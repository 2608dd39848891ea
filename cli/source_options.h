#pragma once
// How the commands that read recordings (replay, odometry) open one: the layout by name
// ("auto" recognises it from the path), wheel odometry on or off, the laser's no-return range.

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "common/io/scan_source.h"

namespace tether::cli {

inline absl::StatusOr<std::unique_ptr<io::ScanSource>> OpenRecording(const std::string& path,
                                                                     const std::string& format,
                                                                     bool use_wheel_odometry,
                                                                     double max_range_m) {
  io::ScanSourceOptions options;
  options.use_wheel_odometry = use_wheel_odometry;
  options.max_range_m = max_range_m;
  auto parsed = io::ParseSourceFormat(format);
  if (!parsed.ok()) return absl::InvalidArgumentError(absl::StrCat("--format: ", parsed.status().message()));
  options.format = *parsed;
  return io::ScanSource::Open(path, options);
}

}  // namespace tether::cli
