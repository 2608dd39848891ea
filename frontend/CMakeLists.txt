find_package(nanoflann REQUIRED)

# Registration core: no gRPC, no PCL.
add_library(tether_registration STATIC registration/point_index.cc registration/registration.cc
            registration/worker_pool.cc)
target_link_libraries(tether_registration PUBLIC tether_common Threads::Threads
                                          PRIVATE nanoflann::nanoflann)
tether_target_warnings(tether_registration)

# Keyframe LiDAR odometry: registration against keyframes, nodes and edges for the backend.
add_library(tether_odometry STATIC odometry/keyframe_odometry.cc)
target_link_libraries(tether_odometry PUBLIC tether_registration tether_graph)
tether_target_warnings(tether_odometry)

# Durable scan, keyframe and outbox store.
add_library(tether_scan_store STATIC store/scan_store.cc)
target_link_libraries(tether_scan_store PUBLIC tether_odometry tether_sqlite tether_loops
                                        PRIVATE tether_edge_row tether_io)
tether_target_warnings(tether_scan_store)

# Frontend engine: workers per trajectory, delivery to the backend with retries. No gRPC.
add_library(tether_frontend_engine STATIC engine/frontend_engine.cc)
target_link_libraries(tether_frontend_engine PUBLIC tether_scan_store tether_loops Threads::Threads
                                             PRIVATE spdlog::spdlog)
tether_target_warnings(tether_frontend_engine)

# gRPC layer: tether.v1.Frontend handlers and the backend client.
# Scan decoding on its own: the service's and the fuzzer's.
add_library(tether_scan_decode STATIC service/scan_decode.cc)
target_link_libraries(tether_scan_decode PUBLIC tether_wire tether_proto PRIVATE tether_io tether_absl_strings)
tether_target_warnings(tether_scan_decode)

add_library(tether_frontend_service STATIC service/frontend_service.cc service/backend_client.cc)
target_link_libraries(tether_frontend_service PUBLIC tether_frontend_engine tether_scan_decode tether_client tether_serve tether_routing
                                              tether_wire)
tether_target_warnings(tether_frontend_service)

add_executable(tether_frontend main.cc)
set_target_properties(tether_frontend PROPERTIES OUTPUT_NAME tether-frontend)
target_link_libraries(tether_frontend PRIVATE tether_frontend_service tether_serve
                                              CLI11::CLI11 spdlog::spdlog)
tether_target_warnings(tether_frontend)

# Loop-closure candidates (S, E, O) and their verification by registration.
add_library(tether_loops STATIC loops/loop_closer.cc loops/place_recognition.cc loops/correlative_matcher.cc)
target_link_libraries(tether_loops PUBLIC tether_odometry PRIVATE tether_absl_str_format)
tether_target_warnings(tether_loops)
