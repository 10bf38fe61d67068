# The compiled part of the raess host package: the planning search core (raess.planning._grid_search).
# Built by scikit-build-core (host/pyproject.toml); nanobind and Eigen (Debian's libeigen3-dev).
cmake_minimum_required(VERSION 3.18...3.31)
project(raess_host LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(nanobind CONFIG REQUIRED)
find_package(Eigen3 3.4 CONFIG REQUIRED)

# NOMINSIZE: nanobind would otherwise build with -Os (an Eigen loop ran 4.4x slower with it)
nanobind_add_module(_grid_search NOMINSIZE cpp/bindings.cpp)
target_link_libraries(_grid_search PRIVATE Eigen3::Eigen)
target_compile_options(_grid_search PRIVATE -Wall -Wextra)
install(TARGETS _grid_search LIBRARY DESTINATION raess/planning)
