cmake_minimum_required(VERSION 3.25)
project(tether VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

option(TETHER_BUILD_TESTS "Build the test suite" ON)
option(TETHER_BUILD_BENCH "Build the benchmarks" ON)
# libFuzzer harnesses (tests/fuzz): configure a separate tree with clang and this on
# (scripts/fuzz does); every target is then built with coverage, ASan and UBSan.
option(TETHER_FUZZ "Build the libFuzzer harnesses (clang only)" OFF)
if(TETHER_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "TETHER_FUZZ needs clang (CMAKE_CXX_COMPILER=clang++)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -g)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(TetherHelpers)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
# BLAS is whatever sits behind libblas.so.3 (OpenBLAS, see scripts/bootstrap). Where ATLAS is
# installed too, FindBLAS (run by Ceres' FindSuiteSparse) and Debian's Ceres export both add
# ATLAS's libf77blas and libatlas; linked into an executable they win the symbol lookup for
# dgemm_/dsyrk_/dtrsm_, and CHOLMOD's supernodal factorisation ran on ATLAS's generic kernels
# (city10000: 0.60 s -> 0.47 s whole process with OpenBLAS).
set(BLA_VENDOR Generic)
find_package(Ceres REQUIRED)
get_target_property(_ceres_link_libraries Ceres::ceres INTERFACE_LINK_LIBRARIES)
list(FILTER _ceres_link_libraries EXCLUDE REGEX "lib(f77blas|atlas)\\.so")
set_target_properties(Ceres::ceres PROPERTIES INTERFACE_LINK_LIBRARIES "${_ceres_link_libraries}")
# Start-up: OpenBLAS exports ~13000 symbols and binds its own calls through the global scope,
# so every one is looked up in each library loaded before it (it came 30th of 57 in `tether`'s
# search order): 5-6 ms of the dynamic loader's work in every process, half of `tether --help`.
# Named first among the executables' needed libraries (with libstdc++, the next most looked-up),
# the search stops after the executable itself: `tether --help` 11.3 -> 6.7 ms, `tether optimize`
# on CSAIL 23.9 -> 19.2 ms (perf stat -r 30). Found by its soname, which libblas.so.3 needs anyway.
find_library(TETHER_OPENBLAS_RUNTIME NAMES libopenblas.so.0)
if(TETHER_OPENBLAS_RUNTIME AND NOT TETHER_FUZZ)
  add_link_options("LINKER:--push-state,--no-as-needed" ${TETHER_OPENBLAS_RUNTIME} -lstdc++
                   "LINKER:--pop-state")
endif()
find_package(absl CONFIG REQUIRED)
include(TetherAbseil)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
find_package(BZip2 REQUIRED)
find_package(PNG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET GLOBAL libzstd)
# Debian's libopenvdb-dev installs its find module (and TBB's, Blosc's) under the library dir.
find_path(OPENVDB_FIND_MODULE_DIR FindOpenVDB.cmake
          PATHS /usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/cmake/OpenVDB /usr/lib/cmake/OpenVDB
          REQUIRED NO_DEFAULT_PATH)
list(APPEND CMAKE_MODULE_PATH ${OPENVDB_FIND_MODULE_DIR})
find_package(OpenVDB REQUIRED)
find_package(octomap REQUIRED)
find_package(CycloneDDS REQUIRED)
# ROS 1 bags: Debian's rosbag_storage and message libraries. Their catkin CMake files and
# pkg-config entries do not resolve outside a ROS workspace (pluginlib's ROS 2 layout), so the
# libraries are found one by one; bag.h reaches pluginlib, class_loader and rcutils headers.
set(TETHER_ROS1_LIBRARIES)
foreach(lib rosbag_storage roslz4 rostime cpp_common roscpp_serialization console_bridge boost_filesystem)
  find_library(TETHER_ROS1_${lib} NAMES ${lib} REQUIRED)
  list(APPEND TETHER_ROS1_LIBRARIES ${TETHER_ROS1_${lib}})
endforeach()
find_path(TETHER_ROS1_BAG_INCLUDE rosbag/bag.h REQUIRED)
find_path(TETHER_ROS1_MSGS_INCLUDE sensor_msgs/PointCloud2.h REQUIRED)
find_path(TETHER_ROS1_TF2_MSGS_INCLUDE tf2_msgs/TFMessage.h REQUIRED)
find_path(TETHER_ROS1_NAV_MSGS_INCLUDE nav_msgs/Odometry.h REQUIRED)
set(TETHER_ROS1_HEADER_DIRS)
foreach(dir pluginlib class_loader rcutils rcpputils ament_index_cpp)
  find_path(TETHER_ROS1_${dir}_DIR ${dir}/ PATH_SUFFIXES ${dir} NO_CMAKE_PATH REQUIRED)
  list(APPEND TETHER_ROS1_HEADER_DIRS ${TETHER_ROS1_${dir}_DIR})
endforeach()
add_library(tether_ros1 INTERFACE)
target_include_directories(tether_ros1 SYSTEM INTERFACE ${TETHER_ROS1_HEADER_DIRS})
target_link_libraries(tether_ros1 INTERFACE ${TETHER_ROS1_LIBRARIES})
find_library(TETHER_LZ4_LIBRARY NAMES lz4 REQUIRED)

# Bottom to top: nothing includes a folder listed after its own (tests/layering).
add_subdirectory(common)
add_subdirectory(proto)
add_subdirectory(rpc)
add_subdirectory(client)
add_subdirectory(server)
add_subdirectory(frontend)
add_subdirectory(cli)
add_subdirectory(bridges/ros2)

if(TETHER_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  add_subdirectory(tests)
endif()
if(TETHER_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(TETHER_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
