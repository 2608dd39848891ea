// libFuzzer harness: bags users bring. An input that starts with MCAP's magic is written to a
// file and opened as a bag, every topic listed and every message read; any other input is one
// CDR message, its type chosen by the first byte. Errors are fine; crashes, reads out of
// bounds and unbounded allocations are not.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>

#include "common/io/bag_reader.h"
#include "common/io/cdr.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace tether::io;
  static const char* const kTypes[] = {"nav_msgs/msg/Odometry", "sensor_msgs/msg/LaserScan", "tf2_msgs/msg/TFMessage",
                                       "sensor_msgs/msg/PointCloud2"};
  if (size >= 5 && std::memcmp(data, "\x89MCAP", 5) == 0) {
    static const std::string path = "/tmp/tether-bag-fuzz-" + std::to_string(getpid()) + ".mcap";
    FILE* f = std::fopen(path.c_str(), "wb");
    if (f == nullptr) return 0;
    std::fwrite(data, 1, size, f);
    std::fclose(f);
    auto bag = BagReader::Open(path);
    if (bag.ok()) {
      for (const BagTopic& topic : (*bag)->topics()) {
        auto refs = (*bag)->List(topic.name);
        if (!refs.ok()) continue;
        for (const BagMessageRef& ref : *refs) (void)(*bag)->Read(topic, ref);
      }
    }
    std::remove(path.c_str());
    return 0;
  }
  if (size == 0) return 0;
  auto message = ros::DecodeCdr(kTypes[data[0] % 4], data + 1, size - 1);
  if (message.ok()) {
    if (const auto* cloud = std::get_if<ros::PointCloud2>(&*message)) (void)ros::PointsFromCloud(*cloud);
  }
  return 0;
}
