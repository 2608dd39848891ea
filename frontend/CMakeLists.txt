find_package(nanoflann REQUIRED)

# Registration core: no gRPC, no PCL.
add_library(tether_registration STATIC registration/point_index.cc registration/registration.cc)
target_link_libraries(tether_registration PUBLIC tether_common Threads::Threads
                                          PRIVATE nanoflann::nanoflann)
tether_target_warnings(tether_registration)
