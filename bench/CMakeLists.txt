# Benchmarks (not tests). Results are recorded in docs/benchmarks.md.
add_executable(ccmpd_bench_1d bench_operator_1d.cpp)
target_link_libraries(ccmpd_bench_1d PRIVATE ccmpd_solver)
add_executable(ccmpd_bench_plate2d bench_plate2d.cpp)
target_link_libraries(ccmpd_bench_plate2d PRIVATE ccmpd_solver)
target_compile_definitions(ccmpd_bench_plate2d PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_executable(ccmpd_bench_three_point_bending bench_three_point_bending.cpp)
target_link_libraries(ccmpd_bench_three_point_bending PRIVATE ccmpd_solver ccmpd_cli_output)
# Load on `ccmpd serve`: 50 pollers with and without keep-alive while a study runs (docs/benchmarks.md).
add_executable(ccmpd_bench_service_load bench_service_load.cpp)
target_link_libraries(ccmpd_bench_service_load PRIVATE PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
target_compile_definitions(ccmpd_bench_service_load PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}" CCMPD_BINARY="$<TARGET_FILE:ccmpd>")
add_dependencies(ccmpd_bench_service_load ccmpd)
