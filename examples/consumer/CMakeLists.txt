# An out-of-tree program that uses an installed armcal:
#   cmake -S examples/consumer -B build-consumer -DCMAKE_PREFIX_PATH=<prefix>
cmake_minimum_required(VERSION 3.16)
project(armcal_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(armcal 0.1 REQUIRED)
add_executable(armcal_consumer main.cc)
target_link_libraries(armcal_consumer PRIVATE armcal::armcal)
