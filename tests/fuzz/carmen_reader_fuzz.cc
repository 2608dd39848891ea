// libFuzzer harness: the CARMEN log reader (laser logs users bring) and the other text
// trajectory readers.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "common/io/trajectory_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  (void)tether::io::ReadCarmen(text, "fuzz");
  (void)tether::io::ReadTum(text, "fuzz");
  (void)tether::io::ReadRelations(text, "fuzz");
  return 0;
}
