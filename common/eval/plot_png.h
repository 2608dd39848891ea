#pragma once
// Top-view plots of trajectories as PNG: equal axis scale, a light grid at a round spacing
// (1, 2 or 5 times a power of ten metres, returned so that the caller can print it), and
// layers of polylines or separate segments drawn in order.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

namespace tether::eval {

struct PlotLayer {
  std::vector<std::vector<Eigen::Vector2d>> polylines;  // a two-point polyline is a segment
  uint8_t r = 0, g = 0, b = 0;
  int thickness_px = 1;
};

// Writes the plot; returns the grid spacing in metres.
absl::StatusOr<double> WriteTopViewPng(const std::string& path,
                                       const std::vector<PlotLayer>& layers, int width_px = 1200,
                                       int height_px = 900);

}  // namespace tether::eval
