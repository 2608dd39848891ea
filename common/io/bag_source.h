#pragma once
// A bag as a scan source (scan_source.h). What it picks when not told:
//  - scans: the LaserScan topic, else the PointCloud2 topic, with the most messages (a tie is
//    an error naming them: --scan-topic or --points-topic chooses);
//  - wheel odometry: the nav_msgs/Odometry topic (/odom among several, else the busiest), else
//    the moving /tf link into the base frame; read at each scan's stamp between the bracketing
//    samples;
//  - base frame: the odometry's child frame, else base_link, else base_footprint, else the
//    sensor's own frame;
//  - extrinsic: the chain base -> sensor frame through /tf_static, and /tf links taken at the
//    first scan.
// Stamps are the messages' header stamps (the recorder's log time where a header has none).

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "common/io/scan_source.h"

namespace tether::io {

absl::StatusOr<std::unique_ptr<ScanSource>> OpenBagSource(const std::string& path, const ScanSourceOptions& options);

}  // namespace tether::io
