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

# API tests run the real binaries: BINARIES names which (server, frontend, dds, cli); each
# becomes a dependency and a TETHER_*_BINARY definition.
function(tether_api_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS;BINARIES" ${ARGN})
  tether_test(${name} SOURCES ${ARG_SOURCES} LIBS ${ARG_LIBS})
  set(targets_server tether_server)
  set(targets_frontend tether_frontend)
  set(targets_dds tether_dds_bridge)
  set(targets_cli tether_cli)
  foreach(binary ${ARG_BINARIES})
    string(TOUPPER ${binary} upper)
    add_dependencies(${name} ${targets_${binary}})
    target_compile_definitions(${name} PRIVATE TETHER_${upper}_BINARY="$<TARGET_FILE:${targets_${binary}}>")
  endforeach()
endfunction()

tether_test(graph_test
  SOURCES unit/g2o_io_test.cc unit/information_test.cc unit/geometry_test.cc
          unit/trajectory_error_test.cc
  LIBS tether_graph tether_eval)
tether_test(solver_test
  SOURCES unit/factors_test.cc unit/edge_prediction_test.cc unit/factor_density_test.cc unit/initialization_test.cc unit/optimizer_test.cc
          unit/merge_gate_test.cc
  LIBS tether_solver Ceres::ceres)
tether_test(maps_test
  SOURCES unit/sqlite_store_test.cc unit/map_manager_test.cc unit/live_estimate_test.cc
          unit/pose_watch_test.cc
  LIBS tether_maps)
tether_test(service_test
  SOURCES service/pose_graph_service_test.cc
  LIBS tether_service tether_client)
tether_api_test(api_test
  SOURCES api/server_api_test.cc
  LIBS tether_client tether_graph nlohmann_json::nlohmann_json
  BINARIES server cli)
tether_api_test(sharding_api_test
  SOURCES api/sharding_api_test.cc
  LIBS tether_routing tether_common
  BINARIES server frontend cli)
tether_api_test(storage_faults_api_test
  SOURCES api/storage_faults_api_test.cc
  LIBS tether_client tether_scan_packing
  BINARIES server frontend cli)
tether_test(eval_test
  SOURCES unit/trajectory_io_test.cc unit/trajectory_metrics_test.cc unit/point_cloud_io_test.cc
  LIBS tether_eval BZip2::BZip2)
tether_test(scan_source_test
  SOURCES unit/scan_source_test.cc
  LIBS tether_scan_source tether_sim tether_odometry)
tether_test(bag_test
  SOURCES unit/bag_test.cc
  LIBS tether_scan_source tether_bag tether_odometry tether_ros1 SQLite::SQLite3 PkgConfig::ZSTD ${TETHER_LZ4_LIBRARY})
tether_test(sim_test
  SOURCES unit/simulator_test.cc
  LIBS tether_sim nlohmann_json::nlohmann_json)
tether_test(registration_test
  SOURCES unit/registration_test.cc
  LIBS tether_registration tether_io)
tether_test(odometry_test
  SOURCES unit/keyframe_odometry_test.cc
  LIBS tether_odometry tether_sim tether_eval tether_scan_source)
tether_test(frontend_test
  SOURCES unit/frontend_engine_test.cc unit/scan_store_test.cc
  LIBS tether_frontend_engine tether_sim)
tether_api_test(bag_replay_api_test
  SOURCES api/bag_replay_api_test.cc
  LIBS tether_scan_source tether_ros_messages nlohmann_json::nlohmann_json SQLite::SQLite3 PkgConfig::ZSTD ${TETHER_LZ4_LIBRARY}
  BINARIES server frontend cli)
tether_api_test(frontend_api_test
  SOURCES api/frontend_api_test.cc
  LIBS tether_client tether_loops tether_io nlohmann_json::nlohmann_json PkgConfig::ZSTD
  BINARIES server frontend cli)
tether_test(loop_closer_test
  SOURCES unit/loop_closer_test.cc unit/place_recognition_test.cc unit/correlative_matcher_test.cc
  LIBS tether_loops tether_sim)
tether_test(frontend_decode_test
  SOURCES service/frontend_decode_test.cc
  LIBS tether_frontend_service PkgConfig::ZSTD)
tether_test(mapping_test
  SOURCES unit/mapping_test.cc
  LIBS tether_tsdf tether_octree tether_eval tether_sim)
tether_api_test(export_api_test
  SOURCES api/export_api_test.cc
  LIBS tether_io nlohmann_json::nlohmann_json
  BINARIES server frontend cli)
tether_api_test(merge_api_test
  SOURCES api/merge_api_test.cc
  LIBS tether_client tether_eval
  BINARIES server frontend cli)
tether_api_test(live_api_test
  SOURCES api/live_api_test.cc
  LIBS tether_client tether_solver
  BINARIES server frontend cli)
tether_api_test(dds_api_test
  SOURCES api/dds_api_test.cc
  LIBS tether_dds tether_scan_source tether_eval
  BINARIES server frontend dds cli)
tether_test(ros2_convert_test
  SOURCES unit/ros2_convert_test.cc
  LIBS tether_dds)
tether_api_test(security_api_test
  SOURCES api/security_api_test.cc
  LIBS tether_client tether_io
  BINARIES server frontend cli)
tether_test(access_policy_test
  SOURCES unit/access_policy_test.cc
  LIBS tether_auth)
tether_test(map_shards_test
  SOURCES unit/map_shards_test.cc
  LIBS tether_routing)

# The deployment files (Dockerfile, compose, Kubernetes) run the binaries with flags they accept,
# data dirs on volumes, health checks on the listen ports, shard counts matching replicas.
# Debian's python3 with python3-yaml (scripts/bootstrap), whatever else is first on PATH.
find_program(DEBIAN_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)
add_test(NAME Deployment.FilesRunTheBinariesWithFlagsTheyAccept
         COMMAND ${DEBIAN_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/check_deploy_files.py ${PROJECT_SOURCE_DIR}
                 $<TARGET_FILE:tether_server> $<TARGET_FILE:tether_frontend> $<TARGET_FILE:tether_cli>)

# The folders are layers (tests/layering/check_includes.py): an include against them fails, and
# the checker itself is checked on a tree of wrong includes.
add_test(NAME Layering.IncludesRunDownwardsOnly
         COMMAND ${DEBIAN_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_includes.py ${PROJECT_SOURCE_DIR})
add_test(NAME Layering.TheCheckerReportsEveryWrongInclude
         COMMAND ${DEBIAN_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_includes.py --self-test)

# The Python client (client/python) against a real tether-server, on Debian's python3 with its
# grpcio, protobuf and numpy (scripts/bootstrap).
find_program(TETHER_DEBIAN_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)
add_test(NAME PythonClient.AgainstARealServer
         COMMAND ${TETHER_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/python/test_client.py -v)
set_tests_properties(PythonClient.AgainstARealServer PROPERTIES
  ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;TETHER_SERVER_BINARY=$<TARGET_FILE:tether_server>;TETHER_FRONTEND_BINARY=$<TARGET_FILE:tether_frontend>"
  TIMEOUT 300)
add_test(NAME PythonClient.ExamplesRun
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/python/examples_test.sh ${CMAKE_BINARY_DIR} ${TETHER_DEBIAN_PYTHON})
set_tests_properties(PythonClient.ExamplesRun PROPERTIES TIMEOUT 300)

