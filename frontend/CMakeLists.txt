find_package(nanoflann REQUIRED)

# Registration core: no gRPC, no PCL.
add_library(tether_registration STATIC registration/point_index.cc registration/registration.cc)
target_link_libraries(tether_registration PUBLIC tether_common Threads::Threads
                                          PRIVATE nanoflann::nanoflann)
tether_target_warnings(tether_registration)

# Keyframe LiDAR odometry: registration against keyframes, nodes and edges for the backend.
add_library(tether_odometry STATIC odometry/keyframe_odometry.cc)
target_link_libraries(tether_odometry PUBLIC tether_registration tether_graph)
tether_target_warnings(tether_odometry)
