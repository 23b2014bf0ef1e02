find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(ccmpd_tests
  unit/test_expression.cpp
  unit/test_spec.cpp
  unit/test_bar1d_laws.cpp
  verification/test_bar1d_patch.cpp
  regression/test_bar1d_tables.cpp
  unit/test_plate2d_laws.cpp
  verification/test_plate2d_patch.cpp
  regression/test_plate2d_tables.cpp
)
# Issue 7: Hex8, 3D state-based PD, brokenshire.
target_sources(ccmpd_tests PRIVATE unit/test_hex8.cpp verification/test_state_based_3d.cpp)
target_link_libraries(ccmpd_tests PRIVATE ccmpd_solver ccmpd_cli_output GTest::gtest_main)
target_compile_definitions(ccmpd_tests PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_include_directories(ccmpd_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
gtest_discover_tests(ccmpd_tests DISCOVERY_TIMEOUT 60)

# Command-line tests: every spec in jobs/ runs, every bad spec exits 2 naming its pointer.
add_test(NAME cli_jobs COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/run_jobs.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
add_test(NAME cli_bad_specs COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/bad_specs.sh $<TARGET_FILE:ccmpd> ${CMAKE_CURRENT_SOURCE_DIR}/specs/bad)
