#pragma once
// ROS 2 messages as rosbag2 and MCAP store them: CDR (OMG DDS-XTypes' XCDR1, the plain
// encoding ROS 2 uses), a 4-byte encapsulation header (0x00 0x01: little-endian, 0x00 0x00:
// big-endian) and then the fields in order, each primitive aligned to its own size counted from
// after the header; strings as a uint32 length that includes the closing NUL, sequences as a
// uint32 count and the elements.

#include <cstddef>
#include <cstdint>
#include <string>

#include "absl/status/statusor.h"
#include "common/io/ros_messages.h"

namespace tether::io::ros {

// `type` by its ROS 1 or ROS 2 name (Ros1TypeName); DataLoss for a truncated or malformed
// message, Unimplemented for a type other than the four of ros_messages.h.
absl::StatusOr<Message> DecodeCdr(const std::string& type, const uint8_t* data, size_t size);

}  // namespace tether::io::ros
