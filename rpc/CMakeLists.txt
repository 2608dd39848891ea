# gRPC plumbing shared by the services and the client library (no domain logic).

# Status and pose conversions shared by the services and the client.
add_library(tether_wire STATIC wire.cc)
target_include_directories(tether_wire PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_wire PUBLIC tether_proto tether_common tether_graph tether_absl_status
                                         tether_absl_statusor PRIVATE tether_absl_strings tether_io)
tether_target_warnings(tether_wire)

# Start-up shared by the services: stop signals, listening, health and reflection.
add_library(tether_serve STATIC serve.cc auth.cc metrics.cc)
target_include_directories(tether_serve PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_serve PUBLIC gRPC::grpc++ tether_absl_status tether_absl_statusor tether_auth tether_routing CLI11::CLI11 tether_wire
                                   PRIVATE gRPC::grpc++_reflection tether_absl_strings tether_absl_str_format tether_io spdlog::spdlog)
tether_target_warnings(tether_serve)
