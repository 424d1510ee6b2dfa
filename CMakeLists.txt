cmake_minimum_required(VERSION 3.16)
project(armcal VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(ARMCAL_BUILD_TESTS "Build the unit tests" ON)
option(ARMCAL_SHARED "Build libarmcal as a shared library" ON)
option(ARMCAL_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(ARMCAL_STATIC_PROGRAMS
       "Link the programs against static archives of libarmcal and its dependencies (faster start-up; falls back to shared when they do not link)" ON)

find_package(Ceres 2.1 REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(gflags REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)

add_compile_options(-Wall -Wextra)

configure_file(include/armcal/version.h.in
               ${CMAKE_CURRENT_BINARY_DIR}/include/armcal/version.h @ONLY)

include(GNUInstallDirs)
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
if(ARMCAL_SHARED)
  set(ARMCAL_LIBRARY_TYPE SHARED)
else()
  set(ARMCAL_LIBRARY_TYPE STATIC)
endif()

# Compiled once (position-independent) for the library and the programs.
add_library(armcal_objects OBJECT
  src/kinematics/arm_model.cc
  src/kinematics/parameters.cc
  src/kinematics/batch_kinematics.cc
  src/kinematics/probe_covariance.cc
  src/io/input_error.cc
  src/io/text_table.cc
  src/io/model_io.cc
  src/io/artifacts.cc
  src/io/pose_csv.cc
  src/io/atomic_file.cc
  src/io/number_format.cc
  src/io/pose_stream.cc
  src/sim/random.cc
  src/sim/simulator.cc
  src/sim/inverse_kinematics.cc
  src/calib/problem_builder.cc
  src/calib/identifiability.cc
  src/calib/covariance.cc
  src/calib/frame_manifold.cc
  src/calib/distributions.cc
  src/calib/calibrator.cc
  src/eval/error_statistics.cc
  src/eval/point_uncertainty.cc
  src/eval/seat_statistics.cc
  src/report/json_report.cc
  src/report/console_report.cc
  src/report/html_report.cc
)
set_target_properties(armcal_objects PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(armcal_objects PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)  # private headers
add_library(armcal ${ARMCAL_LIBRARY_TYPE} $<TARGET_OBJECTS:armcal_objects>)
add_library(armcal::armcal ALIAS armcal)
function(armcal_usage_requirements target)
  target_include_directories(${target} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>
    $<INSTALL_INTERFACE:include>)
  target_link_libraries(${target}
    PUBLIC Ceres::ceres Eigen3::Eigen
    PRIVATE yaml-cpp nlohmann_json::nlohmann_json Threads::Threads)
endfunction()
armcal_usage_requirements(armcal_objects)
armcal_usage_requirements(armcal)
set_target_properties(armcal PROPERTIES VERSION ${PROJECT_VERSION}
                                        SOVERSION ${PROJECT_VERSION_MAJOR}
                                        EXPORT_NAME armcal)

# The programs: with ARMCAL_STATIC_PROGRAMS, libarmcal and the dependencies
# come from static archives (cmake/StaticPrograms.cmake says why), and the
# shared libraries the targets name are dropped by --as-needed.
set(ARMCAL_PROGRAM_LIBRARY armcal::armcal)
set(ARMCAL_PROGRAM_LINK_OPTIONS "")
set(ARMCAL_PROGRAM_STATIC_ITEMS "")
if(ARMCAL_STATIC_PROGRAMS)
  include(cmake/StaticPrograms.cmake)
  armcal_static_programs_link(ARMCAL_PROGRAM_STATIC_ITEMS
                              TARGETS Ceres::ceres gflags yaml-cpp Threads::Threads)
  if(ARMCAL_PROGRAM_STATIC_ITEMS)
    if(ARMCAL_SHARED)  # else libarmcal is the archive already
      add_library(armcal_static STATIC $<TARGET_OBJECTS:armcal_objects>)
      armcal_usage_requirements(armcal_static)
      set(ARMCAL_PROGRAM_LIBRARY armcal_static)
    endif()
    set(ARMCAL_PROGRAM_LINK_OPTIONS -static-libstdc++ -static-libgcc -Wl,--as-needed)
  endif()
endif()
foreach(app armcal_calibrate armcal_simulate armcal_apply)
  add_executable(${app} apps/${app}.cc apps/app_common.cc apps/process_heap.cc)
  target_link_options(${app} PRIVATE ${ARMCAL_PROGRAM_LINK_OPTIONS})
  # No empty run-path entries: CMake pads a build run path with them (room
  # for the install path), and the loader reads an empty entry as the current
  # directory, searching it for every library.
  if(ARMCAL_PROGRAM_STATIC_ITEMS)
    # Nothing of the project's is loaded at run time.
    set_target_properties(${app} PROPERTIES SKIP_BUILD_RPATH ON INSTALL_RPATH "")
  else()
    # libarmcal.so is beside the program in the build tree, in ../lib installed.
    set_target_properties(${app} PROPERTIES BUILD_WITH_INSTALL_RPATH ON
                          INSTALL_RPATH "$ORIGIN:$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
  endif()
  target_link_libraries(${app} PRIVATE ${ARMCAL_PROGRAM_LIBRARY}
                        ${ARMCAL_PROGRAM_STATIC_ITEMS} gflags)
endforeach()
target_sources(armcal_calibrate PRIVATE apps/calibrate_job.cc)

# Installation: headers, the versioned library, the programs, a CMake package
# (find_package(armcal) → armcal::armcal) and a pkg-config file.
include(CMakePackageConfigHelpers)
install(TARGETS armcal EXPORT armcalTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS armcal_calibrate armcal_simulate armcal_apply
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/armcal DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
        FILES_MATCHING PATTERN "*.h")
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/include/armcal/version.h
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/armcal)
install(EXPORT armcalTargets NAMESPACE armcal::
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/armcal)
if(ARMCAL_SHARED)
  set(ARMCAL_PRIVATE_DEPENDENCIES "")
else()
  set(ARMCAL_PRIVATE_DEPENDENCIES "find_dependency(yaml-cpp)\nfind_dependency(nlohmann_json 3)")
endif()
configure_package_config_file(cmake/armcalConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/armcalConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/armcal)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/armcalConfigVersion.cmake
  COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/armcalConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/armcalConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/armcal)
file(RELATIVE_PATH ARMCAL_PC_PREFIX_RELATIVE "/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/")
string(REGEX REPLACE "/$" "" ARMCAL_PC_PREFIX_RELATIVE "${ARMCAL_PC_PREFIX_RELATIVE}")
configure_file(cmake/armcal.pc.in ${CMAKE_CURRENT_BINARY_DIR}/armcal.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/armcal.pc
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

if(ARMCAL_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(ARMCAL_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
