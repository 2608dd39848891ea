// libFuzzer harness: the g2o reader (every import goes through it) with both information
// policies; whatever it accepts must be a graph the validators accept.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>
#include <cstdlib>
#include <string_view>

#include "common/graph/g2o_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  for (auto policy : {tether::graph::InformationPolicy::kRefuse, tether::graph::InformationPolicy::kRepair}) {
    tether::graph::G2oReadOptions options;
    options.information_policy = policy;
    auto parsed = tether::graph::ReadG2o(text, "fuzz", options);
    if (!parsed.ok()) continue;
    for (const auto& e : parsed->graph.edges) {
      if (auto s = tether::graph::ValidateEdgeContent(e); !s.ok()) {  // accepted what it must not
        std::fprintf(stderr, "accepted an invalid edge (policy %d): %s\n", static_cast<int>(policy),
                     std::string(s.message()).c_str());
        std::abort();
      }
    }
    (void)tether::graph::WriteG2o(parsed->graph);
  }
  return 0;
}
