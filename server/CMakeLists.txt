# Pose-graph core: data model, g2o/TUM/KITTI I/O, information checks. No Ceres, no gRPC.
add_library(tether_graph STATIC
  graph/pose_graph.cc
  graph/information.cc
  graph/g2o_io.cc)
target_link_libraries(tether_graph PUBLIC tether_common absl::status absl::statusor absl::strings
                                          absl::str_format)
tether_target_warnings(tether_graph)

# Solver: Ceres factors, gauge, chordal and odometry initialisation, relaxation.
add_library(tether_solver STATIC
  solver/factors.cc
  solver/gauge.cc
  solver/initialization.cc
  solver/optimizer.cc)
target_link_libraries(tether_solver PUBLIC tether_graph PRIVATE Ceres::ceres)
tether_target_warnings(tether_solver)
