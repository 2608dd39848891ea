add_executable(posegraph_bench posegraph.cc)
set_target_properties(posegraph_bench PROPERTIES OUTPUT_NAME posegraph)
target_link_libraries(posegraph_bench PRIVATE tether_solver nlohmann_json::nlohmann_json)
tether_target_warnings(posegraph_bench)

add_executable(simulate_bench simulate.cc)
set_target_properties(simulate_bench PROPERTIES OUTPUT_NAME simulate)
target_link_libraries(simulate_bench PRIVATE tether_sim nlohmann_json::nlohmann_json)
tether_target_warnings(simulate_bench)

add_executable(registration_bench registration.cc)
set_target_properties(registration_bench PROPERTIES OUTPUT_NAME registration)
target_link_libraries(registration_bench PRIVATE tether_registration tether_io nlohmann_json::nlohmann_json)
tether_target_warnings(registration_bench)

# PCL baselines for the same run. PCL's CMake config loads VTK, whose VTK::mpi target needs
# MPI's C component (see BUILD-NOTES); PCL stays in this one translation unit.
option(TETHER_PCL_BASELINES "Run PCL's registrations side by side in bench/registration" ON)
if(TETHER_PCL_BASELINES)
  find_package(MPI COMPONENTS C)
  find_package(PCL 1.13 REQUIRED COMPONENTS common filters features registration search kdtree)
  add_library(tether_pcl_baselines STATIC pcl_baselines.cc)
  target_include_directories(tether_pcl_baselines PRIVATE ${PROJECT_SOURCE_DIR})
  target_include_directories(tether_pcl_baselines SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
  target_compile_definitions(tether_pcl_baselines PRIVATE ${PCL_DEFINITIONS})
  target_link_libraries(tether_pcl_baselines PUBLIC Eigen3::Eigen PRIVATE ${PCL_LIBRARIES})
  target_link_libraries(registration_bench PRIVATE tether_pcl_baselines)
  target_compile_definitions(registration_bench PRIVATE TETHER_WITH_PCL_BASELINES)
endif()

add_executable(loops_bench loops.cc)
set_target_properties(loops_bench PROPERTIES OUTPUT_NAME loops)
target_link_libraries(loops_bench PRIVATE tether_solver nlohmann_json::nlohmann_json)
tether_target_warnings(loops_bench)

add_executable(loop_recall_bench loop_recall.cc)
set_target_properties(loop_recall_bench PROPERTIES OUTPUT_NAME loop_recall)
target_link_libraries(loop_recall_bench PRIVATE tether_graph tether_io tether_loops tether_scan_source
                                        nlohmann_json::nlohmann_json)
tether_target_warnings(loop_recall_bench)

add_executable(reconstruct_bench reconstruct.cc)
set_target_properties(reconstruct_bench PROPERTIES OUTPUT_NAME reconstruct)
target_link_libraries(reconstruct_bench PRIVATE tether_tsdf tether_eval tether_sim
                                        nlohmann_json::nlohmann_json)
tether_target_warnings(reconstruct_bench)

add_executable(merge_bench merge.cc)
set_target_properties(merge_bench PROPERTIES OUTPUT_NAME merge)
target_link_libraries(merge_bench PRIVATE tether_solver nlohmann_json::nlohmann_json)
tether_target_warnings(merge_bench)

add_executable(inter_robot_links_bench inter_robot_links.cc)
set_target_properties(inter_robot_links_bench PROPERTIES OUTPUT_NAME inter_robot_links)
target_link_libraries(inter_robot_links_bench PRIVATE tether_frontend_engine tether_scan_source tether_io
                                              nlohmann_json::nlohmann_json)
tether_target_warnings(inter_robot_links_bench)

# Every bench reads its command line with CLI11 (bench/flags.h).
foreach(bench posegraph_bench simulate_bench registration_bench loops_bench loop_recall_bench
              reconstruct_bench merge_bench inter_robot_links_bench)
  target_link_libraries(${bench} PRIVATE CLI11::CLI11)
endforeach()

add_executable(load_bench load.cc)
set_target_properties(load_bench PROPERTIES OUTPUT_NAME load)
target_include_directories(load_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(load_bench PRIVATE tether_client tether_scan_packing CLI11::CLI11 nlohmann_json::nlohmann_json)
tether_target_warnings(load_bench)
if(TETHER_BUILD_TESTS)
  # The fault test: concurrent streaming writers, the server SIGKILLed twice; fails if any
  # acknowledged write is lost.
  add_test(NAME LoadAndFaults.NothingAcknowledgedIsLostWhenTheServerIsKilledUnderLoad
           COMMAND load_bench --server-binary $<TARGET_FILE:tether_server> --clients 4 --seconds 6 --kills 2)
  set_tests_properties(LoadAndFaults.NothingAcknowledgedIsLostWhenTheServerIsKilledUnderLoad PROPERTIES TIMEOUT 120)
  # The same with scans: clients streaming a simulated run through a tether-frontend while the
  # frontend is SIGKILLed twice and the server once.
  add_test(NAME LoadAndFaults.SimulateRun
           COMMAND tether_cli simulate --preset office --seed 2 --lidar 3d --max-scans 120
                   -o ${CMAKE_CURRENT_BINARY_DIR}/load_run)
  set_tests_properties(LoadAndFaults.SimulateRun PROPERTIES FIXTURES_SETUP load_run TIMEOUT 120)
  add_test(NAME LoadAndFaults.NothingAcknowledgedIsLostWhenTheFrontendIsKilledUnderLoad
           COMMAND load_bench --server-binary $<TARGET_FILE:tether_server>
                   --frontend-binary $<TARGET_FILE:tether_frontend>
                   --scans ${CMAKE_CURRENT_BINARY_DIR}/load_run/robot_0
                   --clients 2 --scan-clients 3 --seconds 8 --kills 1 --frontend-kills 2)
  set_tests_properties(LoadAndFaults.NothingAcknowledgedIsLostWhenTheFrontendIsKilledUnderLoad PROPERTIES
                       FIXTURES_REQUIRED load_run TIMEOUT 180)
endif()
