find_package(benchmark REQUIRED)
add_executable(calibration_bench calibration_bench.cc)
target_link_libraries(calibration_bench PRIVATE armcal::armcal benchmark::benchmark)
target_compile_definitions(calibration_bench PRIVATE ARMCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
