#pragma once
// The .g2o benchmarks of a folder (or the one named `only`), sorted, each read with its
// information matrices repaired to the nearest positive definite ones where needed.

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include "common/graph/g2o_io.h"

namespace tether::bench {

inline std::vector<std::filesystem::path> G2oFiles(const std::string& dir, const std::string& only) {
  std::vector<std::filesystem::path> files;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec)) {
    if (entry.path().extension() == ".g2o" && (only.empty() || entry.path().stem() == only)) {
      files.push_back(entry.path());
    }
  }
  std::sort(files.begin(), files.end());
  return files;
}

inline absl::StatusOr<graph::G2oGraph> ReadBenchmark(const std::filesystem::path& file) {
  graph::G2oReadOptions options;
  options.information_policy = graph::InformationPolicy::kRepair;
  return graph::ReadG2oFile(file.string(), options);
}

}  // namespace tether::bench
