# Solver: Ceres factors, gauge, chordal and odometry initialisation, relaxation.
add_library(tether_solver STATIC
  solver/edge_prediction.cc
  solver/factor_density.cc
  solver/factors.cc
  solver/problem_blocks.cc
  solver/gauge.cc
  solver/initialization.cc
  solver/optimizer.cc
  solver/pairwise_consistency.cc
  solver/merge_gate.cc)
target_link_libraries(tether_solver PUBLIC tether_graph PRIVATE Ceres::ceres)
tether_target_warnings(tether_solver)

# Durable store: SQLite, WAL journal.
add_library(tether_store STATIC store/sqlite_store.cc)
target_link_libraries(tether_store PUBLIC tether_graph tether_sqlite PRIVATE tether_edge_row)
tether_target_warnings(tether_store)

# Domain layer: maps in memory, written through to the store, one solver thread per map.
add_library(tether_maps STATIC maps/map_manager.cc maps/write_checks.cc maps/pose_views.cc
                             maps/solve_records.cc maps/live_estimate.cc maps/pose_watch.cc)
target_link_libraries(tether_maps PUBLIC tether_store tether_solver Threads::Threads)
tether_target_warnings(tether_maps)

# gRPC service layer: conversions and handlers, thin.
add_library(tether_service STATIC service/proto_convert.cc service/pose_graph_service.cc)
target_link_libraries(tether_service PUBLIC tether_maps tether_wire tether_serve)
tether_target_warnings(tether_service)

add_executable(tether_server main.cc)
set_target_properties(tether_server PROPERTIES OUTPUT_NAME tether-server)
target_link_libraries(tether_server PRIVATE tether_service tether_serve CLI11::CLI11
                                            spdlog::spdlog Ceres::ceres)
tether_target_warnings(tether_server)
