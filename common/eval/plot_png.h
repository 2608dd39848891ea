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

// A grey-level raster under the layers (an occupancy grid): pixel (column, row) covers
// origin + resolution * (column, height - 1 - row) and the resolution-sized square above it.
struct PlotRaster {
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();
  double resolution = 0.05;
  int width = 0, height = 0;
  std::vector<uint8_t> gray;  // row 0 is the top (largest y)
};

// Writes the plot; returns the grid spacing in metres. With a raster, the plot covers it too
// and the grid lines are left out.
absl::StatusOr<double> WriteTopViewPng(const std::string& path,
                                       const std::vector<PlotLayer>& layers, int width_px = 1200,
                                       int height_px = 900, const PlotRaster* raster = nullptr);

}  // namespace tether::eval
