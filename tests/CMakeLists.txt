# One executable per area; gtest_discover_tests registers each case with CTest.
function(tether_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gmock GTest::gtest GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE TETHER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  tether_target_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

tether_test(graph_test
  SOURCES unit/g2o_io_test.cc unit/information_test.cc unit/geometry_test.cc
          unit/trajectory_error_test.cc
  LIBS tether_graph)
tether_test(solver_test
  SOURCES unit/factors_test.cc unit/initialization_test.cc unit/optimizer_test.cc
          unit/merge_gate_test.cc
  LIBS tether_solver Ceres::ceres)
tether_test(maps_test
  SOURCES unit/sqlite_store_test.cc unit/map_manager_test.cc unit/live_estimate_test.cc
          unit/pose_watch_test.cc
  LIBS tether_maps)
tether_test(service_test
  SOURCES service/pose_graph_service_test.cc
  LIBS tether_service tether_client)
tether_test(api_test
  SOURCES api/server_api_test.cc
  LIBS tether_client tether_graph nlohmann_json::nlohmann_json)
add_dependencies(api_test tether_server tether_cli)
target_compile_definitions(api_test PRIVATE
  TETHER_SERVER_BINARY="$<TARGET_FILE:tether_server>"
  TETHER_CLI_BINARY="$<TARGET_FILE:tether_cli>")
tether_test(eval_test
  SOURCES unit/trajectory_io_test.cc unit/trajectory_metrics_test.cc unit/point_cloud_io_test.cc
  LIBS tether_eval BZip2::BZip2)
tether_test(sim_test
  SOURCES unit/simulator_test.cc
  LIBS tether_sim nlohmann_json::nlohmann_json)
tether_test(registration_test
  SOURCES unit/registration_test.cc
  LIBS tether_registration tether_io)
tether_test(odometry_test
  SOURCES unit/keyframe_odometry_test.cc
  LIBS tether_odometry tether_sim tether_eval)
tether_test(frontend_test
  SOURCES unit/frontend_engine_test.cc
  LIBS tether_frontend_engine tether_sim)
tether_test(frontend_api_test
  SOURCES api/frontend_api_test.cc
  LIBS tether_client tether_loops tether_io nlohmann_json::nlohmann_json PkgConfig::ZSTD)
add_dependencies(frontend_api_test tether_server tether_frontend tether_cli)
target_compile_definitions(frontend_api_test PRIVATE
  TETHER_SERVER_BINARY="$<TARGET_FILE:tether_server>"
  TETHER_FRONTEND_BINARY="$<TARGET_FILE:tether_frontend>"
  TETHER_CLI_BINARY="$<TARGET_FILE:tether_cli>")
tether_test(loop_closer_test
  SOURCES unit/loop_closer_test.cc unit/place_recognition_test.cc
  LIBS tether_loops tether_sim)
tether_test(frontend_decode_test
  SOURCES service/frontend_decode_test.cc
  LIBS tether_frontend_service PkgConfig::ZSTD)
tether_test(mapping_test
  SOURCES unit/mapping_test.cc
  LIBS tether_mapping tether_octree tether_eval tether_sim)
tether_test(export_api_test
  SOURCES api/export_api_test.cc
  LIBS tether_io nlohmann_json::nlohmann_json)
add_dependencies(export_api_test tether_server tether_frontend tether_cli)
target_compile_definitions(export_api_test PRIVATE
  TETHER_SERVER_BINARY="$<TARGET_FILE:tether_server>"
  TETHER_FRONTEND_BINARY="$<TARGET_FILE:tether_frontend>"
  TETHER_CLI_BINARY="$<TARGET_FILE:tether_cli>")
tether_test(merge_api_test
  SOURCES api/merge_api_test.cc
  LIBS tether_client tether_eval)
add_dependencies(merge_api_test tether_server tether_frontend tether_cli)
target_compile_definitions(merge_api_test PRIVATE
  TETHER_SERVER_BINARY="$<TARGET_FILE:tether_server>"
  TETHER_FRONTEND_BINARY="$<TARGET_FILE:tether_frontend>"
  TETHER_CLI_BINARY="$<TARGET_FILE:tether_cli>")
tether_test(live_api_test
  SOURCES api/live_api_test.cc
  LIBS tether_client tether_solver)
add_dependencies(live_api_test tether_server tether_cli)
target_compile_definitions(live_api_test PRIVATE
  TETHER_SERVER_BINARY="$<TARGET_FILE:tether_server>"
  TETHER_CLI_BINARY="$<TARGET_FILE:tether_cli>")
tether_test(dds_api_test
  SOURCES api/dds_api_test.cc
  LIBS tether_dds tether_scan_source tether_eval)
add_dependencies(dds_api_test tether_server tether_frontend tether_dds_bridge tether_cli)
target_compile_definitions(dds_api_test PRIVATE
  TETHER_SERVER_BINARY="$<TARGET_FILE:tether_server>"
  TETHER_FRONTEND_BINARY="$<TARGET_FILE:tether_frontend>"
  TETHER_DDS_BINARY="$<TARGET_FILE:tether_dds_bridge>"
  TETHER_CLI_BINARY="$<TARGET_FILE:tether_cli>")
tether_test(ros2_convert_test
  SOURCES unit/ros2_convert_test.cc
  LIBS tether_dds)
tether_test(security_api_test
  SOURCES api/security_api_test.cc
  LIBS tether_client tether_io)
add_dependencies(security_api_test tether_server tether_frontend tether_cli)
target_compile_definitions(security_api_test PRIVATE
  TETHER_SERVER_BINARY="$<TARGET_FILE:tether_server>"
  TETHER_FRONTEND_BINARY="$<TARGET_FILE:tether_frontend>"
  TETHER_CLI_BINARY="$<TARGET_FILE:tether_cli>")
tether_test(access_policy_test
  SOURCES unit/access_policy_test.cc
  LIBS tether_auth)
