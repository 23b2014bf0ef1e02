# Benchmarks (not tests). Results are recorded in docs/benchmarks.md.
add_executable(ccmpd_bench_1d bench_operator_1d.cpp)
target_link_libraries(ccmpd_bench_1d PRIVATE ccmpd_solver)
add_executable(ccmpd_bench_plate2d bench_plate2d.cpp)
target_link_libraries(ccmpd_bench_plate2d PRIVATE ccmpd_solver)
target_compile_definitions(ccmpd_bench_plate2d PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
# The result file's storage choices on table 9's largest case (docs/benchmarks.md, "result.h5").
add_executable(ccmpd_bench_result_file bench_result_file.cpp)
target_link_libraries(ccmpd_bench_result_file PRIVATE ccmpd_solver)
target_compile_definitions(ccmpd_bench_result_file PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_executable(ccmpd_bench_three_point_bending bench_three_point_bending.cpp)
target_link_libraries(ccmpd_bench_three_point_bending PRIVATE ccmpd_solver ccmpd_cli_output)
# Load on `ccmpd serve`: 50 pollers with and without keep-alive while a study runs (docs/benchmarks.md).
add_executable(ccmpd_bench_service_load bench_service_load.cpp)
target_link_libraries(ccmpd_bench_service_load PRIVATE PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
target_compile_definitions(ccmpd_bench_service_load PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}" CCMPD_BINARY="$<TARGET_FILE:ccmpd>")
add_dependencies(ccmpd_bench_service_load ccmpd)
# Large studies: the stages of a 10,000-point submit, and 10,000/100,000-point studies over HTTP (docs/benchmarks.md).
add_executable(ccmpd_bench_study_scale bench_study_scale.cpp)
target_link_libraries(ccmpd_bench_study_scale PRIVATE ccmpd_studies PkgConfig::HTTPLIB)
target_compile_definitions(ccmpd_bench_study_scale PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}" CCMPD_BINARY="$<TARGET_FILE:ccmpd>")
add_dependencies(ccmpd_bench_study_scale ccmpd)
# The memory bandwidth the cores share: the ceiling of a bandwidth-bound solve's strong scaling (docs/benchmarks.md).
add_executable(ccmpd_bench_memory_bandwidth bench_memory_bandwidth.cpp)
# The scipy reference of bench/plate2d_out.sh is the same operator (skipped, 77, without scipy).
if(CCMPD_TESTS)
  add_test(NAME scipy_reference_plate2d COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/scipy_reference_check.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
  set_tests_properties(scipy_reference_plate2d PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)
endif()
