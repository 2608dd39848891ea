add_library(tether_common STATIC geometry.cc)
target_include_directories(tether_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_common PUBLIC Eigen3::Eigen)
tether_target_warnings(tether_common)


# Dataset readers: TUM, KITTI, CARMEN (.clf/.clf.bz2), Freiburg relations.
add_library(tether_io STATIC io/trajectory_io.cc io/ply_io.cc io/mesh_io.cc io/point_cloud_io.cc
                             io/bundle.cc io/zstd_codec.cc io/file_io.cc)
target_link_libraries(tether_io PUBLIC tether_common tether_absl_status tether_absl_statusor tether_absl_strings
                                PRIVATE BZip2::BZip2 tether_absl_str_format nlohmann_json::nlohmann_json
                                        PkgConfig::ZSTD)
tether_target_warnings(tether_io)

# Access policies: tokens, identities, per-map grants (no gRPC).
add_library(tether_auth STATIC auth/access_policy.cc)
target_link_libraries(tether_auth PUBLIC tether_common tether_absl_status tether_absl_statusor
                                  PRIVATE tether_io tether_absl_strings nlohmann_json::nlohmann_json)
tether_target_warnings(tether_auth)

# SLAM metrics (ATE, KITTI RPE, Freiburg relations) and top-view plots.
add_library(tether_eval STATIC eval/trajectory_metrics.cc eval/mesh_metrics.cc
                               eval/plot_png.cc)
target_link_libraries(tether_eval PUBLIC tether_io tether_graph PRIVATE PNG::PNG)
tether_target_warnings(tether_eval)

# LiDAR simulator: procedural indoor worlds, ray casting, drifting odometry.
add_library(tether_sim STATIC sim/world.cc sim/scenario.cc sim/simulator.cc)
target_link_libraries(tether_sim PUBLIC tether_io tether_absl_str_format Threads::Threads)
tether_target_warnings(tether_sim)

# SQLite helpers for the services' durable stores.
add_library(tether_sqlite STATIC store/sqlite_db.cc)
target_link_libraries(tether_sqlite PUBLIC tether_common tether_absl_status tether_absl_statusor
                                    PRIVATE tether_absl_strings SQLite::SQLite3)
tether_target_warnings(tether_sqlite)

# Maps from optimised poses and scans: marching cubes, occupancy grids.
add_library(tether_mapping STATIC mapping/marching_cubes.cc mapping/occupancy_grid.cc)
target_link_libraries(tether_mapping PUBLIC tether_io PRIVATE tether_absl_str_format)
tether_target_warnings(tether_mapping)

# TSDF volumes on OpenVDB, apart: whatever links OpenVDB's shared library pays ~34 ms of
# relocations at every start, so only tether-reconstruct, its tests and benchmark link it.
# OpenVDB's headers stay in tsdf_volume.cc.
add_library(tether_tsdf STATIC mapping/tsdf_volume.cc)
target_link_libraries(tether_tsdf PUBLIC tether_mapping PRIVATE OpenVDB::openvdb tether_absl_str_format)
tether_target_warnings(tether_tsdf)

# 3D occupancy octrees with the OctoMap library (its headers stay in octree_map.cc).
add_library(tether_octree STATIC mapping/octree_map.cc)
target_link_libraries(tether_octree PUBLIC tether_mapping PRIVATE ${OCTOMAP_LIBRARIES})
target_include_directories(tether_octree SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS})
tether_target_warnings(tether_octree)

# Which server or frontend holds a map when there are several (no gRPC).
add_library(tether_routing STATIC routing/map_shards.cc)
target_include_directories(tether_routing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_routing PUBLIC tether_absl_status tether_absl_statusor PRIVATE tether_absl_strings)
tether_target_warnings(tether_routing)

# Pose-graph core: data model, g2o/TUM/KITTI I/O, information checks. No Ceres, no gRPC.
add_library(tether_graph STATIC
  graph/pose_graph.cc
  graph/information.cc
  graph/g2o_io.cc
  graph/synthetic_graph.cc)
target_link_libraries(tether_graph PUBLIC tether_common tether_absl_status tether_absl_statusor tether_absl_strings
                                          tether_absl_str_format PRIVATE tether_io)
tether_target_warnings(tether_graph)

# Edges as SQLite rows, for the backend's and the frontend's stores.
add_library(tether_edge_row STATIC store/edge_row.cc)
target_link_libraries(tether_edge_row PUBLIC tether_graph tether_sqlite PRIVATE tether_absl_strings)
tether_target_warnings(tether_edge_row)

# ROS messages as plain structs, their conversions to scans, and CDR (no ROS libraries).
add_library(tether_ros_messages STATIC io/ros_messages.cc io/cdr.cc)
target_link_libraries(tether_ros_messages PUBLIC tether_common tether_absl_statusor PRIVATE tether_absl_strings)
tether_target_warnings(tether_ros_messages)

# Bags: ROS 1 through rosbag_storage, rosbag2 sqlite3 and MCAP files of our own reading.
add_library(tether_bag STATIC io/bag_reader.cc io/ros1_bag.cc io/rosbag2_sqlite.cc io/mcap_reader.cc)
target_link_libraries(tether_bag PUBLIC tether_ros_messages PRIVATE tether_ros1 SQLite::SQLite3 PkgConfig::ZSTD
                                 ${TETHER_LZ4_LIBRARY} tether_io tether_absl_strings)
tether_target_warnings(tether_bag)

# Recorded and simulated runs, scan by scan, for the CLI, the benches and the tests.
add_library(tether_scan_source STATIC io/scan_source.cc io/bag_source.cc)
target_link_libraries(tether_scan_source PUBLIC tether_io tether_eval tether_absl_statusor
                                         PRIVATE tether_bag nlohmann_json::nlohmann_json tether_absl_strings
                                                 tether_absl_str_format)
tether_target_warnings(tether_scan_source)
