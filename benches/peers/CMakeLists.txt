# Builds the Ceres peer against Debian's libceres-dev (its CMake package config).
# Used by build.sh; not part of the cargo workspace.
cmake_minimum_required(VERSION 3.16)
project(sextant_peers CXX)
set(CMAKE_CXX_STANDARD 17)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)  # -O3 -DNDEBUG
endif()
find_package(Ceres 2.1 REQUIRED)
add_executable(ceres_runner ceres_runner.cc)
target_link_libraries(ceres_runner PRIVATE Ceres::ceres)
add_executable(ceres_ba_runner ceres_ba_runner.cc)
target_link_libraries(ceres_ba_runner PRIVATE Ceres::ceres)
