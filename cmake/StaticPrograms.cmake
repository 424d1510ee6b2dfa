# Static dependencies for the programs (ARMCAL_STATIC_PROGRAMS).
#
# Why: on the 2-core VMs a program linked against the shared libraries of
# Ceres's dependency tree (SuiteSparse, LAPACK/ATLAS, gfortran, glog, gflags,
# yaml-cpp, libstdc++: about 28 objects) spends ~10 ms before main() mapping
# and relocating them, which is most of a 50-pose calibration
# (docs/PERFORMANCE.md#start-up). Debian ships the static archives of all of
# them, so the programs link those instead and load only glibc, libunwind and
# the libraries without an archive. The library libarmcal itself is unchanged.
#
# armcal_static_dependency_archives(<targets> ARCHIVES <var> SHARED <var>)
#   walks the link interface of <targets> (imported targets, files, the
#   run-time dependencies of each shared library as `ldd` resolves them) and
#   returns, for each library, its static archive when one exists next to it or
#   in the compiler's directories, else the shared library itself.

# Left to the compiler driver: glibc, and the C++ runtime (linked statically
# through -static-libstdc++ -static-libgcc).
set(_ARMCAL_SYSTEM_LIBRARIES "^(c|m|pthread|dl|rt|util|resolv|gcc_s|stdc\\+\\+)$")
# Kept shared: libunwind (glog's), whose archive defines _Unwind_* again and
# would replace the compiler's exception unwinder.
set(_ARMCAL_KEEP_SHARED "^unwind")

function(_armcal_collect_library_files item)
  string(REGEX REPLACE "^\\$<LINK_ONLY:(.*)>$" "\\1" item "${item}")
  get_property(seen GLOBAL PROPERTY _ARMCAL_SEEN)
  if(item STREQUAL "" OR item MATCHES "^-" OR "${item}" IN_LIST seen)
    return()
  endif()
  set_property(GLOBAL APPEND PROPERTY _ARMCAL_SEEN "${item}")
  if(TARGET "${item}")
    get_target_property(aliased "${item}" ALIASED_TARGET)
    if(aliased)
      _armcal_collect_library_files("${aliased}")
      return()
    endif()
    get_target_property(type "${item}" TYPE)
    if(NOT type STREQUAL "INTERFACE_LIBRARY")
      get_target_property(configurations "${item}" IMPORTED_CONFIGURATIONS)
      set(properties IMPORTED_LOCATION_RELEASE)
      foreach(configuration IN LISTS configurations)
        list(APPEND properties IMPORTED_LOCATION_${configuration})
      endforeach()
      foreach(property IN LISTS properties ITEMS IMPORTED_LOCATION)
        get_target_property(location "${item}" ${property})
        if(location)
          set_property(GLOBAL APPEND PROPERTY _ARMCAL_FILES "${location}")
          break()
        endif()
      endforeach()
    endif()
    get_target_property(interface "${item}" INTERFACE_LINK_LIBRARIES)
    if(interface)
      foreach(dependency IN LISTS interface)
        _armcal_collect_library_files("${dependency}")
      endforeach()
    endif()
  elseif(IS_ABSOLUTE "${item}" AND EXISTS "${item}")
    set_property(GLOBAL APPEND PROPERTY _ARMCAL_FILES "${item}")
  endif()
endfunction()

function(armcal_static_dependency_archives)
  cmake_parse_arguments(ARG "" "ARCHIVES;SHARED" "TARGETS" ${ARGN})
  set_property(GLOBAL PROPERTY _ARMCAL_SEEN "")
  set_property(GLOBAL PROPERTY _ARMCAL_FILES "")
  foreach(target IN LISTS ARG_TARGETS)
    _armcal_collect_library_files("${target}")
  endforeach()
  get_property(files GLOBAL PROPERTY _ARMCAL_FILES)
  # The shared libraries' own dependencies (e.g. LAPACK → gfortran → quadmath)
  # are in no CMake interface: ask the dynamic loader.
  set(all_files ${files})
  foreach(file IN LISTS files)
    if(file MATCHES "\\.so(\\.|$)")
      execute_process(COMMAND ldd "${file}" OUTPUT_VARIABLE ldd_output
                      ERROR_QUIET RESULT_VARIABLE ldd_status)
      if(ldd_status EQUAL 0)
        string(REGEX MATCHALL "=> (/[^ ]+)" resolved "${ldd_output}")
        foreach(entry IN LISTS resolved)
          string(REGEX REPLACE "^=> " "" path "${entry}")
          list(APPEND all_files "${path}")
        endforeach()
      endif()
    endif()
  endforeach()
  set(archives "")
  set(shared "")
  set(bases "")
  foreach(file IN LISTS all_files)
    get_filename_component(name "${file}" NAME)
    get_filename_component(directory "${file}" DIRECTORY)
    if(NOT name MATCHES "^lib(.+)\\.(a|so(\\..*)?)$")
      continue()
    endif()
    set(base "${CMAKE_MATCH_1}")
    if("${base}" IN_LIST bases OR base MATCHES "${_ARMCAL_SYSTEM_LIBRARIES}" OR
       base MATCHES "^ld-linux")
      continue()
    endif()
    list(APPEND bases "${base}")
    set(archive "")
    if(base MATCHES "${_ARMCAL_KEEP_SHARED}")
      # stays shared
    elseif(name MATCHES "\\.a$")
      set(archive "${file}")
    elseif(EXISTS "${directory}/lib${base}.a")
      set(archive "${directory}/lib${base}.a")
    else()
      execute_process(COMMAND ${CMAKE_CXX_COMPILER} -print-file-name=lib${base}.a
                      OUTPUT_VARIABLE compiler_archive OUTPUT_STRIP_TRAILING_WHITESPACE)
      if(IS_ABSOLUTE "${compiler_archive}" AND EXISTS "${compiler_archive}")
        set(archive "${compiler_archive}")
      endif()
    endif()
    if(archive)
      list(APPEND archives "${archive}")
    else()
      list(APPEND shared "${file}")
    endif()
  endforeach()
  set(${ARG_ARCHIVES} "${archives}" PARENT_SCOPE)
  set(${ARG_SHARED} "${shared}" PARENT_SCOPE)
endfunction()

# armcal_static_programs_link(<result-var> TARGETS <targets>): the link items
# that give a program its dependencies statically, or "" (with a status
# message) when the archives are missing or a probe program using Ceres's
# solver, glog, gflags and yaml-cpp does not link and run with them.
function(armcal_static_programs_link result)
  cmake_parse_arguments(ARG "" "" "TARGETS" ${ARGN})
  armcal_static_dependency_archives(TARGETS ${ARG_TARGETS}
                                    ARCHIVES archives SHARED shared)
  set(${result} "" PARENT_SCOPE)
  if(NOT archives)
    message(STATUS "armcal: no static archives of the dependencies; programs link shared")
    return()
  endif()
  set(items -Wl,--start-group ${archives} -Wl,--end-group ${shared})
  # The probe (a few seconds) runs again only when the libraries change.
  if(DEFINED ARMCAL_STATIC_PROBE_ITEMS AND ARMCAL_STATIC_PROBE_ITEMS STREQUAL "${items}")
    if(ARMCAL_STATIC_PROBE_OK)
      list(LENGTH archives num_archives)
      message(STATUS "armcal: programs link ${num_archives} static archives (probed before)")
      set(${result} "${items}" PARENT_SCOPE)
    else()
      message(STATUS "armcal: programs link shared (the static probe failed before)")
    endif()
    return()
  endif()
  set(probe_dir "${CMAKE_BINARY_DIR}/CMakeFiles/armcal_static_probe")
  file(WRITE "${probe_dir}/probe.cc" [=[
#include <ceres/ceres.h>
#include <gflags/gflags.h>
#include <glog/logging.h>
#include <yaml-cpp/yaml.h>
struct Residual {
  template <typename T> bool operator()(const T* x, T* r) const { r[0] = x[0] - 3.0; return true; }
};
int main(int argc, char** argv) {
  google::InitGoogleLogging(argv[0]);
  gflags::ParseCommandLineFlags(&argc, &argv, true);
  double x = YAML::Load("x: 1.0")["x"].as<double>();
  ceres::Problem problem;
  problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Residual, 1, 1>(new Residual), nullptr, &x);
  ceres::Solver::Options options;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  return std::abs(x - 3.0) < 1e-6 ? 0 : 1;
}
]=])
  try_run(probe_ran probe_linked "${probe_dir}/build" "${probe_dir}/probe.cc"
          CMAKE_FLAGS -DCMAKE_CXX_STANDARD=17
          LINK_OPTIONS -static-libstdc++ -static-libgcc -Wl,--as-needed
          LINK_LIBRARIES ${items} ${ARG_TARGETS}
          COMPILE_OUTPUT_VARIABLE probe_output)
  set(ARMCAL_STATIC_PROBE_ITEMS "${items}" CACHE INTERNAL "libraries the probe linked")
  if(NOT probe_linked OR NOT probe_ran EQUAL 0)
    message(STATUS "armcal: a program does not link or run with the static archives; "
                   "programs link shared (see ${probe_dir})")
    file(WRITE "${probe_dir}/output.txt" "${probe_output}")
    set(ARMCAL_STATIC_PROBE_OK FALSE CACHE INTERNAL "the static probe linked and ran")
    return()
  endif()
  set(ARMCAL_STATIC_PROBE_OK TRUE CACHE INTERNAL "the static probe linked and ran")
  list(LENGTH archives num_archives)
  message(STATUS "armcal: programs link ${num_archives} static archives; shared: ${shared}")
  set(${result} "${items}" PARENT_SCOPE)
endfunction()
