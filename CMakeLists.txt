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
if(ARMCAL_SHARED)
  set(ARMCAL_LIBRARY_TYPE SHARED)
else()
  set(ARMCAL_LIBRARY_TYPE STATIC)
endif()

add_library(armcal ${ARMCAL_LIBRARY_TYPE}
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
  src/io/yaml_document.cc
  src/io/pose_stream.cc
  src/sim/random.cc
  src/sim/simulator.cc
  src/sim/inverse_kinematics.cc
  src/calib/reference_point_cost.cc
  src/calib/framed_reference_point_cost.cc
  src/calib/seat_touch_cost.cc
  src/calib/calibration_problem.cc
  src/calib/identifiability.cc
  src/calib/covariance.cc
  src/calib/frame_manifold.cc
  src/calib/distributions.cc
  src/calib/calibrator.cc
  src/calib/data_warnings.cc
  src/calib/robust.cc
  src/calib/calibration_results.cc
  src/plan/planner.cc
  src/eval/error_statistics.cc
  src/eval/evaluation.cc
  src/eval/point_uncertainty.cc
  src/eval/seat_statistics.cc
  src/report/json_report.cc
  src/report/console_report.cc
  src/report/html_report.cc
  src/report/plan_report.cc
)
add_library(armcal::armcal ALIAS armcal)
target_include_directories(armcal
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
         $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>
         $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)  # private headers
target_link_libraries(armcal
  PUBLIC Ceres::ceres Eigen3::Eigen
  PRIVATE yaml-cpp nlohmann_json::nlohmann_json Threads::Threads)
set_target_properties(armcal PROPERTIES VERSION ${PROJECT_VERSION}
                                        SOVERSION ${PROJECT_VERSION_MAJOR}
                                        EXPORT_NAME armcal)

# The programs: thin gflags front ends linked against libarmcal. libarmcal.so
# is beside them in the build tree, in ../lib installed. One run path for
# both, set at link time: CMake pads a build run path with empty entries,
# which the loader reads as the current directory.
set(ARMCAL_PROGRAM_SOURCES_armcal_calibrate apps/armcal_calibrate.cc apps/calibrate_job.cc)
set(ARMCAL_PROGRAM_SOURCES_armcal_simulate apps/armcal_simulate.cc)
set(ARMCAL_PROGRAM_SOURCES_armcal_apply apps/armcal_apply.cc)
set(ARMCAL_PROGRAM_SOURCES_armcal_plan apps/armcal_plan.cc)
foreach(app armcal_calibrate armcal_simulate armcal_apply armcal_plan)
  add_executable(${app} ${ARMCAL_PROGRAM_SOURCES_${app}} apps/app_common.cc)
  target_link_libraries(${app} PRIVATE armcal::armcal gflags)
  set_target_properties(${app} PROPERTIES BUILD_WITH_INSTALL_RPATH ON
                        INSTALL_RPATH "$ORIGIN:$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
endforeach()

# Installation: headers, the versioned library, the programs, a CMake package
# (find_package(armcal) → armcal::armcal) and a pkg-config file.
include(CMakePackageConfigHelpers)
install(TARGETS armcal EXPORT armcalTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS armcal_calibrate armcal_simulate armcal_apply armcal_plan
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
