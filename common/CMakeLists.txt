add_library(tether_common STATIC geometry.cc)
target_include_directories(tether_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_common PUBLIC Eigen3::Eigen)
tether_target_warnings(tether_common)
