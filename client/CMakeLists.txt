# Client library: talks tether.v1 over gRPC.
add_library(tether_client STATIC pose_graph_client.cc)
target_include_directories(tether_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_client PUBLIC tether_proto tether_wire absl::status absl::statusor)
tether_target_warnings(tether_client)

# The `tether` command-line tool: embedded commands link the cores, remote ones the client.
add_executable(tether_cli tether_main.cc embedded_commands.cc remote_commands.cc eval_command.cc
               simulate_command.cc register_command.cc
               odometry_command.cc scan_source.cc replay_command.cc mapping_commands.cc
               export_command.cc)
set_target_properties(tether_cli PROPERTIES OUTPUT_NAME tether)
target_link_libraries(tether_cli PRIVATE tether_client tether_solver tether_eval tether_sim tether_registration tether_odometry tether_mapping tether_octree CLI11::CLI11
                                         nlohmann_json::nlohmann_json Ceres::ceres)
tether_target_warnings(tether_cli)
