# Builds the Ceres peer against Debian's libceres-dev (its CMake package config), and, when
# G2O_SOURCE_DIR is given, the g2o source-build peer against a g2o build tree outside the
# repository. Used by build.sh (Ceres) and build_g2o.sh (g2o); not part of the cargo workspace.
cmake_minimum_required(VERSION 3.16)
project(sextant_peers CXX)
set(CMAKE_CXX_STANDARD 17)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)  # -O3 -DNDEBUG
endif()

option(PEERS_CERES "Build the Ceres runner" ON)
set(G2O_SOURCE_DIR "" CACHE PATH "A g2o checkout (build_g2o.sh); empty: no g2o runner")
set(G2O_BUILD_DIR "" CACHE PATH "Its build tree (default: G2O_SOURCE_DIR/build)")

if(PEERS_CERES)
  find_package(Ceres 2.1 REQUIRED)
  add_executable(ceres_runner ceres_runner.cc)
  target_link_libraries(ceres_runner PRIVATE Ceres::ceres)
  add_executable(ceres_ba_runner ceres_ba_runner.cc)
  target_link_libraries(ceres_ba_runner PRIVATE Ceres::ceres)
endif()

if(G2O_SOURCE_DIR)
  if(NOT G2O_BUILD_DIR)
    set(G2O_BUILD_DIR "${G2O_SOURCE_DIR}/build")
  endif()
  find_package(Eigen3 REQUIRED NO_MODULE)
  set(g2o_libs)
  foreach(lib core stuff types_slam2d types_slam3d solver_eigen solver_cholmod)
    find_library(G2O_LIB_${lib} g2o_${lib} PATHS "${G2O_BUILD_DIR}/lib" NO_DEFAULT_PATH)
    if(G2O_LIB_${lib})
      list(APPEND g2o_libs "${G2O_LIB_${lib}}")
    elseif(NOT lib STREQUAL "solver_cholmod")
      message(FATAL_ERROR "libg2o_${lib} not found in ${G2O_BUILD_DIR}/lib (build_g2o.sh)")
    endif()
  endforeach()
  execute_process(COMMAND git -C "${G2O_SOURCE_DIR}" rev-parse --short HEAD
                  OUTPUT_VARIABLE g2o_commit OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  add_executable(g2o_runner g2o_runner.cc)
  target_include_directories(g2o_runner PRIVATE "${G2O_SOURCE_DIR}" "${G2O_BUILD_DIR}"
                             /usr/include/suitesparse)
  target_compile_definitions(g2o_runner PRIVATE G2O_SOURCE_COMMIT="source ${g2o_commit}")
  target_link_libraries(g2o_runner PRIVATE ${g2o_libs} Eigen3::Eigen)
  set_target_properties(g2o_runner PROPERTIES BUILD_RPATH "${G2O_BUILD_DIR}/lib")
endif()
