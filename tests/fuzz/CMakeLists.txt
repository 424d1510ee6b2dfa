# libFuzzer harnesses for armcal's readers, built with clang and ASan+UBSan.
#   CXX=clang++ cmake -S tests/fuzz -B build-fuzz && cmake --build build-fuzz
# (scripts/fuzz.sh does this and runs them.)
cmake_minimum_required(VERSION 3.16)
project(armcal_fuzz VERSION 0.1.0 LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
set(ROOT ${CMAKE_CURRENT_SOURCE_DIR}/../..)
file(STRINGS ${ROOT}/CMakeLists.txt version_line REGEX "project\\(armcal VERSION")
string(REGEX MATCH "[0-9]+\\.[0-9]+\\.[0-9]+" PROJECT_VERSION "${version_line}")
configure_file(${ROOT}/include/armcal/version.h.in
               ${CMAKE_CURRENT_BINARY_DIR}/include/armcal/version.h @ONLY)
set(SANITIZE -fsanitize=address,undefined -fno-sanitize-recover=undefined
             -fno-omit-frame-pointer -g -O1)
add_library(armcal_readers STATIC
  ${ROOT}/src/io/input_error.cc ${ROOT}/src/io/text_table.cc ${ROOT}/src/io/number_format.cc
  ${ROOT}/src/io/model_io.cc ${ROOT}/src/io/pose_csv.cc ${ROOT}/src/io/artifacts.cc
  ${ROOT}/src/io/atomic_file.cc ${ROOT}/src/io/yaml_document.cc
  ${ROOT}/src/kinematics/arm_model.cc ${ROOT}/src/kinematics/parameters.cc)
target_include_directories(armcal_readers PUBLIC ${ROOT}/include ${CMAKE_CURRENT_BINARY_DIR}/include)
target_include_directories(armcal_readers PRIVATE ${ROOT}/src)  # the library's private headers
target_link_libraries(armcal_readers PUBLIC Eigen3::Eigen yaml-cpp)
target_compile_options(armcal_readers PUBLIC ${SANITIZE} -fsanitize=fuzzer-no-link)
target_link_options(armcal_readers PUBLIC -fsanitize=address,undefined)
foreach(name csv model artifacts)
  add_executable(${name}_fuzzer ${name}_fuzzer.cc)
  target_link_libraries(${name}_fuzzer PRIVATE armcal_readers)
  target_link_options(${name}_fuzzer PRIVATE -fsanitize=fuzzer)
endforeach()
