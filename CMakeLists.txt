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
option(ARMCAL_HOT_TEXT
       "Static programs: link the code a typical run executes first (cmake/hot_text.ld; fewer page faults at start-up)" ON)
option(ARMCAL_LINK_MAPS "Static programs: write a link map <program>.map (scripts/hot_text.sh)" OFF)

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
  src/io/yaml_document.cc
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

# The programs: with ARMCAL_STATIC_PROGRAMS, static position-independent
# executables (cmake/StaticPrograms.cmake says why); else linked against
# libarmcal and the shared libraries.
set(ARMCAL_PROGRAM_STATIC_ITEMS "")
if(ARMCAL_STATIC_PROGRAMS)
  include(cmake/StaticPrograms.cmake)
  set(ARMCAL_HOT_TEXT_SCRIPT "")
  if(ARMCAL_HOT_TEXT)
    set(ARMCAL_HOT_TEXT_SCRIPT "${CMAKE_CURRENT_SOURCE_DIR}/cmake/hot_text.ld")
  endif()
  armcal_static_programs_link(TARGETS Ceres::ceres gflags yaml-cpp Threads::Threads
                              ITEMS ARMCAL_PROGRAM_STATIC_ITEMS
                              OPTIONS ARMCAL_PROGRAM_LINK_OPTIONS
                              SOURCES ARMCAL_STATIC_RUNTIME_SOURCES
                              HOT_TEXT "${ARMCAL_HOT_TEXT_SCRIPT}")
endif()
if(ARMCAL_PROGRAM_STATIC_ITEMS)
  # libarmcal's objects, and apps/static_runtime/ (libunwind's and METIS's
  # replacements, the wrapped glibc functions) with the heap set-up, all
  # without usage requirements: those would link the shared libraries.
  add_library(armcal_program_archive STATIC $<TARGET_OBJECTS:armcal_objects>)
  # A section per function: cmake/hot_text.ld then moves single functions
  # of armcal's own code, not whole files.
  target_compile_options(armcal_objects PRIVATE -ffunction-sections)
  add_library(armcal_static_runtime OBJECT ${ARMCAL_STATIC_RUNTIME_SOURCES} apps/process_heap.cc)
endif()
set(ARMCAL_PROGRAM_SOURCES_armcal_calibrate apps/armcal_calibrate.cc apps/calibrate_job.cc)
set(ARMCAL_PROGRAM_SOURCES_armcal_simulate apps/armcal_simulate.cc)
set(ARMCAL_PROGRAM_SOURCES_armcal_apply apps/armcal_apply.cc)
foreach(app armcal_calibrate armcal_simulate armcal_apply)
  set(sources ${ARMCAL_PROGRAM_SOURCES_${app}} apps/app_common.cc)
  if(ARMCAL_PROGRAM_STATIC_ITEMS)
    # Compiled with the usage requirements of libarmcal and gflags, linked
    # from archives only.
    add_library(${app}_objects OBJECT ${sources})
    target_link_libraries(${app}_objects PRIVATE armcal::armcal gflags)
    add_executable(${app} $<TARGET_OBJECTS:${app}_objects>
                   $<TARGET_OBJECTS:armcal_static_runtime>)
    target_compile_options(${app}_objects PRIVATE -ffunction-sections)
    target_link_options(${app} PRIVATE ${ARMCAL_PROGRAM_LINK_OPTIONS})
    if(ARMCAL_HOT_TEXT_SCRIPT)
      set_property(TARGET ${app} APPEND PROPERTY LINK_DEPENDS "${ARMCAL_HOT_TEXT_SCRIPT}")
    endif()
    if(ARMCAL_LINK_MAPS)
      target_link_options(${app} PRIVATE "-Wl,-Map=$<TARGET_FILE:${app}>.map")
    endif()
    target_link_libraries(${app} PRIVATE armcal_program_archive ${ARMCAL_PROGRAM_STATIC_ITEMS})
    # No run path at all: nothing is loaded, and glibc's start-up code of a
    # static PIE asserts that it has none.
    set_target_properties(${app} PROPERTIES SKIP_BUILD_RPATH ON INSTALL_RPATH "")
  else()
    add_executable(${app} ${sources} apps/process_heap.cc)
    # libarmcal.so is beside the program in the build tree, in ../lib
    # installed. No empty run-path entries: CMake pads a build run path with
    # them, and the loader reads an empty entry as the current directory.
    set_target_properties(${app} PROPERTIES BUILD_WITH_INSTALL_RPATH ON
                          INSTALL_RPATH "$ORIGIN:$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
    target_link_libraries(${app} PRIVATE armcal::armcal gflags)
  endif()
endforeach()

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
