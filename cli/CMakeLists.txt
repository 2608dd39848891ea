# The `tether` command-line tool: embedded commands link the cores, remote ones the client.

add_library(tether_cli_common STATIC command_errors.cc reconstruct_command.cc sibling_tool.cc)
target_include_directories(tether_cli_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_cli_common PUBLIC tether_absl_status CLI11::CLI11 PRIVATE tether_absl_strings tether_absl_str_format)
tether_target_warnings(tether_cli_common)

# `tether`: the embedded commands, linking the cores only; it executes tether-remote for the
# commands that talk to services and tether-reconstruct for the TSDF (cli/sibling_tool.h).
add_executable(tether_cli tether_main.cc embedded_commands.cc eval_command.cc
               simulate_command.cc register_command.cc odometry_command.cc mapping_commands.cc)
# No gRPC in this process, so Abseil comes from its static archives: 20 fewer shared libraries to
# map at every start (cmake/TetherAbseil.cmake).
set_target_properties(tether_cli PROPERTIES OUTPUT_NAME tether TETHER_STATIC_ABSEIL ON)
target_link_libraries(tether_cli PRIVATE tether_cli_common tether_channel_options tether_scan_source tether_solver tether_eval tether_sim tether_registration tether_odometry tether_mapping tether_octree CLI11::CLI11
                                         nlohmann_json::nlohmann_json Ceres::ceres)
tether_target_warnings(tether_cli)

# tether-remote: map, graph, health, replay, loops and export over gRPC.
add_executable(tether_remote remote_main.cc remote_commands.cc replay_command.cc export_command.cc
               stream_command.cc)
set_target_properties(tether_remote PROPERTIES OUTPUT_NAME tether-remote)
target_link_libraries(tether_remote PRIVATE tether_cli_common tether_client tether_scan_packing tether_solver tether_eval tether_mapping CLI11::CLI11
                                            nlohmann_json::nlohmann_json Ceres::ceres)
tether_target_warnings(tether_remote)

# `tether reconstruct` runs this one (cli/reconstruct_command.h): the only tool on OpenVDB.
add_executable(tether_reconstruct reconstruct_main.cc)
set_target_properties(tether_reconstruct PROPERTIES OUTPUT_NAME tether-reconstruct)
target_link_libraries(tether_reconstruct PRIVATE tether_cli_common tether_tsdf tether_io
                                                 CLI11::CLI11 nlohmann_json::nlohmann_json tether_absl_strings)
tether_target_warnings(tether_reconstruct)
# Whoever builds tether gets the tools it executes.
add_dependencies(tether_cli tether_remote tether_reconstruct)
