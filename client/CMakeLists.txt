# The C++ client library: talks tether.v1 over gRPC.

# How a process's clients reach the services (TLS files, a bearer token) as command-line
# options, without gRPC, so that the `tether` tool can accept them (cli/sibling_tool.h).
add_library(tether_channel_options STATIC channel_options.cc)
target_include_directories(tether_channel_options PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_channel_options PUBLIC CLI11::CLI11)
tether_target_warnings(tether_channel_options)

add_library(tether_client STATIC pose_graph_client.cc channel_security.cc pose_watcher.cc
            health_check.cc)
target_include_directories(tether_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_client PUBLIC tether_channel_options tether_proto tether_wire tether_absl_status
                                           tether_absl_statusor CLI11::CLI11
                                    PRIVATE tether_io tether_routing tether_absl_strings)
tether_target_warnings(tether_client)

# Scans of a ScanSource as tether.v1 messages, for the clients that stream them to a frontend.
add_library(tether_scan_packing STATIC scan_packing.cc)
target_link_libraries(tether_scan_packing PUBLIC tether_scan_source tether_proto tether_absl_status PRIVATE tether_wire)
tether_target_warnings(tether_scan_packing)
add_subdirectory(python)
