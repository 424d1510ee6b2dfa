find_package(GTest REQUIRED)
find_package(Threads REQUIRED)
include(GoogleTest)

set(ARMCAL_TEST_DATA_DIR ${PROJECT_SOURCE_DIR})
function(armcal_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE armcal::armcal GTest::gtest_main GTest::gtest Threads::Threads)
  target_compile_definitions(${name} PRIVATE
    ARMCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    ARMCAL_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

armcal_test(kinematics_test kinematics/forward_kinematics_test.cc
            kinematics/batch_kinematics_test.cc kinematics/probe_covariance_test.cc)
armcal_test(io_test io/model_io_test.cc io/pose_csv_test.cc io/inputs_test.cc
            io/number_format_test.cc io/atomic_file_test.cc)
armcal_test(sim_test sim/simulator_test.cc)
armcal_test(calib_test calib/identifiability_test.cc calib/calibrator_test.cc
            calib/covariance_test.cc calib/robust_test.cc
            calib/seats_frames_test.cc calib/problem_test.cc calib/cost_functions_test.cc
            calib/prior_test.cc calib/conventions_test.cc)
# cost_functions_test tests the library's private cost functors.
target_include_directories(calib_test PRIVATE ${PROJECT_SOURCE_DIR}/src)
armcal_test(eval_test eval/error_statistics_test.cc eval/evaluation_test.cc)
armcal_test(plan_test plan/planner_test.cc)
armcal_test(report_test report/report_test.cc)
armcal_test(apps_test apps/apps_test.cc)
add_dependencies(apps_test armcal_calibrate armcal_simulate armcal_apply armcal_plan)
target_link_libraries(apps_test PRIVATE nlohmann_json::nlohmann_json)

find_package(ZLIB REQUIRED)
armcal_test(report_browser_test report/html_report_browser_test.cc)
target_link_libraries(report_browser_test PRIVATE ZLIB::ZLIB)
add_dependencies(report_browser_test armcal_calibrate)

add_test(NAME install.consumer
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install/install_test.sh
                 ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(install.consumer PROPERTIES TIMEOUT 300)

add_test(NAME style.clang_format
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/style/clang_format_test.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(style.clang_format PROPERTIES SKIP_RETURN_CODE 77)

