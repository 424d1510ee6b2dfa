# Static programs (ARMCAL_STATIC_PROGRAMS): static position-independent
# executables (`-static-pie`) that load nothing at run time.
#
# Why: on the 2-core VMs every shared library costs start-up time — mapping,
# relocating, binding symbols, and the page faults of its data — and page
# faults are slow there. Linked against the shared libraries of Ceres's tree
# (28 objects) a 50-pose calibration spent more time loading than
# calibrating; with those from static archives but glibc, libunwind and
# libmetis still shared, the loader was still ~20% of the process. A static
# PIE keeps address-space randomisation (the programs read hostile files) and
# has no loader at all (docs/PERFORMANCE.md#start-up). The library libarmcal
# itself is unchanged.
#
# Two dependencies are served by apps/static_runtime/ instead of an archive:
# libunwind (glog's stack traces; Debian's libunwind.a is not
# position-independent) by unwind_backtrace.cc over the compiler's unwinder,
# and METIS (Debian ships no libmetis.a; CHOLMOD refers to it, the programs
# never reach it) by metis_identity.cc. glibc's password database and
# dlopen, which a static program should not use, are wrapped
# (no_system_lookups.cc), the relative relocations are packed (DT_RELR)
# when the tool chain can, and the code a typical run executes is linked
# together ahead of the rest (cmake/hot_text.ld, a GNU ld script made by
# scripts/hot_text.sh) when the linker takes the script.
#
# armcal_static_dependency_archives(TARGETS <targets> ARCHIVES <var>
#                                   RUNTIME <var> MISSING <var>)
#   walks the link interface of <targets> (imported targets, files, the
#   run-time dependencies of each shared library as `ldd` resolves them) and
#   returns the static archive of each library (next to it or in the
#   compiler's directories), the apps/static_runtime/ sources that replace
#   libraries, the libraries that have neither, and (INCLUDES, DEFINITIONS)
#   the targets' include directories and compile definitions.

# Left to the compiler driver: glibc and the C/C++ runtime.
set(_ARMCAL_SYSTEM_LIBRARIES "^(c|m|pthread|dl|rt|util|resolv|gcc|gcc_s|gcc_eh|stdc\\+\\+)$")
set(_ARMCAL_STATIC_RUNTIME_DIR "${CMAKE_CURRENT_LIST_DIR}/../apps/static_runtime")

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
    # What compiling against the target needs, for the probe program.
    get_target_property(includes "${item}" INTERFACE_INCLUDE_DIRECTORIES)
    if(includes)
      set_property(GLOBAL APPEND PROPERTY _ARMCAL_INCLUDES ${includes})
    endif()
    get_target_property(definitions "${item}" INTERFACE_COMPILE_DEFINITIONS)
    if(definitions)
      set_property(GLOBAL APPEND PROPERTY _ARMCAL_DEFINITIONS ${definitions})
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
  cmake_parse_arguments(ARG "" "ARCHIVES;RUNTIME;MISSING;INCLUDES;DEFINITIONS" "TARGETS"
                        ${ARGN})
  set_property(GLOBAL PROPERTY _ARMCAL_SEEN "")
  set_property(GLOBAL PROPERTY _ARMCAL_FILES "")
  set_property(GLOBAL PROPERTY _ARMCAL_INCLUDES "")
  set_property(GLOBAL PROPERTY _ARMCAL_DEFINITIONS "")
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
  set(runtime "")
  set(missing "")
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
    if(base STREQUAL "unwind")
      list(APPEND runtime "${_ARMCAL_STATIC_RUNTIME_DIR}/unwind_backtrace.cc")
      continue()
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
    elseif(base STREQUAL "metis")
      list(APPEND runtime "${_ARMCAL_STATIC_RUNTIME_DIR}/metis_identity.cc")
    else()
      list(APPEND missing "${file}")
    endif()
  endforeach()
  set(${ARG_ARCHIVES} "${archives}" PARENT_SCOPE)
  set(${ARG_RUNTIME} "${runtime}" PARENT_SCOPE)
  set(${ARG_MISSING} "${missing}" PARENT_SCOPE)
  if(ARG_INCLUDES)
    get_property(includes GLOBAL PROPERTY _ARMCAL_INCLUDES)
    list(REMOVE_DUPLICATES includes)
    set(${ARG_INCLUDES} "${includes}" PARENT_SCOPE)
  endif()
  if(ARG_DEFINITIONS)
    get_property(definitions GLOBAL PROPERTY _ARMCAL_DEFINITIONS)
    list(REMOVE_DUPLICATES definitions)
    set(${ARG_DEFINITIONS} "${definitions}" PARENT_SCOPE)
  endif()
endfunction()

# glibc's threads functions that libstdc++, libgcc and libgfortran refer to
# weakly (gthr-posix.h). In a static link a weak reference pulls nothing from
# libc.a and stays null: libgfortran's exit handler then calls
# pthread_mutex_destroy at address 0. Each is made a strong reference (-u).
set(_ARMCAL_GTHREAD_FUNCTIONS
    pthread_once pthread_getspecific pthread_setspecific pthread_create pthread_join
    pthread_equal pthread_self pthread_detach pthread_cancel sched_yield
    pthread_mutex_lock pthread_mutex_trylock pthread_mutex_timedlock pthread_mutex_unlock
    pthread_mutex_init pthread_mutex_destroy pthread_cond_init pthread_cond_broadcast
    pthread_cond_signal pthread_cond_wait pthread_cond_timedwait pthread_cond_destroy
    pthread_key_create pthread_key_delete pthread_mutexattr_init pthread_mutexattr_settype
    pthread_mutexattr_destroy)

# armcal_static_programs_link(TARGETS <targets> ITEMS <var> OPTIONS <var>
#                             SOURCES <var> [HOT_TEXT <ld script>]): the
# link items, link options and apps/static_runtime/ sources of a static
# program, or three empty lists (with a status message) when an archive is
# missing or a probe program using Ceres's solver, glog, gflags, yaml-cpp,
# threads and exceptions does not link and run that way. HOT_TEXT is tried
# first (-Wl,-T,<script>, a script that INSERTs an output section), then
# DT_RELR alone, then neither.
function(armcal_static_programs_link)
  cmake_parse_arguments(ARG "" "ITEMS;OPTIONS;SOURCES;HOT_TEXT" "TARGETS" ${ARGN})
  set(${ARG_ITEMS} "" PARENT_SCOPE)
  set(${ARG_OPTIONS} "" PARENT_SCOPE)
  set(${ARG_SOURCES} "" PARENT_SCOPE)
  armcal_static_dependency_archives(TARGETS ${ARG_TARGETS}
                                    ARCHIVES archives RUNTIME runtime MISSING missing
                                    INCLUDES includes DEFINITIONS definitions)
  if(NOT archives OR missing)
    message(STATUS "armcal: programs link shared (no static archive of: ${missing})")
    return()
  endif()
  set(items -Wl,--start-group ${archives} -Wl,--end-group)
  # glibc's password database and dynamic loading stay out of the programs
  # (apps/static_runtime/no_system_lookups.cc says why).
  list(APPEND runtime "${_ARMCAL_STATIC_RUNTIME_DIR}/no_system_lookups.cc")
  set(options -static-pie -Wl,--wrap=getpwuid_r -Wl,--wrap=dlopen)
  foreach(function IN LISTS _ARMCAL_GTHREAD_FUNCTIONS)
    list(APPEND options "-Wl,-u,${function}")
  endforeach()
  list(LENGTH archives num_archives)
  # The probe (a few seconds) runs again only when the libraries change.
  # 3: the probe also tries DT_RELR (2) and the hot-code script (3).
  set(probe_key "3;${items};${options};${runtime};${ARG_HOT_TEXT}")
  if(DEFINED ARMCAL_STATIC_PROBE_KEY AND ARMCAL_STATIC_PROBE_KEY STREQUAL "${probe_key}")
    if(ARMCAL_STATIC_PROBE_OK)
      message(STATUS "armcal: programs are static PIEs of ${num_archives} archives (probed before)")
      set(${ARG_ITEMS} "${items}" PARENT_SCOPE)
      set(${ARG_OPTIONS} "${ARMCAL_STATIC_PROBE_OPTIONS}" PARENT_SCOPE)
      set(${ARG_SOURCES} "${runtime}" PARENT_SCOPE)
    else()
      message(STATUS "armcal: programs link shared (the static probe failed before)")
    endif()
    return()
  endif()
  set(probe_dir "${CMAKE_BINARY_DIR}/CMakeFiles/armcal_static_probe")
  set(definition_flags "")
  foreach(definition IN LISTS definitions)
    list(APPEND definition_flags "-D${definition}")
  endforeach()
  set(runtime_includes "")
  foreach(source IN LISTS runtime)
    string(APPEND runtime_includes "#include \"${source}\"\n")
  endforeach()
  file(WRITE "${probe_dir}/probe.cc" "${runtime_includes}" [=[
#include <ceres/ceres.h>
#include <gflags/gflags.h>
#include <glog/logging.h>
#include <yaml-cpp/yaml.h>
#include <stdexcept>
#include <thread>
struct Residual {
  template <typename T> bool operator()(const T* x, T* r) const { r[0] = x[0] - 3.0; return true; }
};
int main(int argc, char** argv) {
  google::InitGoogleLogging(argv[0]);
  gflags::ParseCommandLineFlags(&argc, &argv, true);
  double x = YAML::Load("x: 1.0")["x"].as<double>();
  bool caught = false;
  try { YAML::Load("[1, 2")["x"].as<double>(); } catch (const YAML::Exception&) { caught = true; }
  ceres::Problem problem;
  problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Residual, 1, 1>(new Residual), nullptr, &x);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.num_threads = 2;
  ceres::Solver::Summary summary;
  std::thread solver([&] { ceres::Solve(options, &problem, &summary); });
  solver.join();
  return caught && std::abs(x - 3.0) < 1e-6 ? 0 : 1;  // and exit cleanly (libgfortran's handler)
}
]=])
  # Relative relocations packed (DT_RELR, glibc 2.36): the start-up code
  # reads ~1 KB instead of ~180 KB of relocation entries. The hot code first:
  # half the page faults on code. Each is dropped when the tool chain cannot.
  set(attempts RELR PLAIN)
  if(ARG_HOT_TEXT)
    set(attempts HOT RELR PLAIN)
  endif()
  foreach(attempt IN LISTS attempts)
    set(attempt_options ${options})
    if(attempt STREQUAL "HOT")
      list(APPEND attempt_options -Wl,-z,pack-relative-relocs "-Wl,-T,${ARG_HOT_TEXT}")
    elseif(attempt STREQUAL "RELR")
      list(APPEND attempt_options -Wl,-z,pack-relative-relocs)
    endif()
    try_run(probe_ran probe_linked "${probe_dir}/build" "${probe_dir}/probe.cc"
            CMAKE_FLAGS -DCMAKE_CXX_STANDARD=17 "-DINCLUDE_DIRECTORIES=${includes}"
            LINK_OPTIONS ${attempt_options}
            LINK_LIBRARIES ${items}
            COMPILE_DEFINITIONS ${definition_flags}
            COMPILE_OUTPUT_VARIABLE probe_output)
    if(probe_linked AND probe_ran EQUAL 0)
      set(options ${attempt_options})
      break()
    endif()
  endforeach()
  set(ARMCAL_STATIC_PROBE_KEY "${probe_key}" CACHE INTERNAL "what the static probe linked")
  if(NOT probe_linked OR NOT probe_ran EQUAL 0)
    message(STATUS "armcal: a static program does not link or run; programs link shared "
                   "(see ${probe_dir}/output.txt)")
    file(WRITE "${probe_dir}/output.txt" "${probe_output}")
    set(ARMCAL_STATIC_PROBE_OK FALSE CACHE INTERNAL "the static probe linked and ran")
    return()
  endif()
  set(ARMCAL_STATIC_PROBE_OPTIONS "${options}" CACHE INTERNAL "the options the probe linked with")
  set(ARMCAL_STATIC_PROBE_OK TRUE CACHE INTERNAL "the static probe linked and ran")
  message(STATUS "armcal: programs are static PIEs of ${num_archives} archives")
  set(${ARG_ITEMS} "${items}" PARENT_SCOPE)
  set(${ARG_OPTIONS} "${options}" PARENT_SCOPE)
  set(${ARG_SOURCES} "${runtime}" PARENT_SCOPE)
endfunction()
