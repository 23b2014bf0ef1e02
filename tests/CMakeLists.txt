find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(ccmpd_tests
  unit/test_expression.cpp
  unit/test_spec.cpp
  unit/test_sparse_solver.cpp
  unit/test_woodbury.cpp
  unit/test_block_row.cpp
  unit/test_repeated_block_rows.cpp
  unit/test_rank_split.cpp
  unit/test_state_based_laws.cpp
  verification/test_three_point_bending.cpp
  unit/test_resources.cpp
  unit/test_bar1d_laws.cpp
  verification/test_bar1d_patch.cpp
  regression/test_bar1d_tables.cpp
  unit/test_plate2d_laws.cpp
  verification/test_plate2d_patch.cpp
  regression/test_plate2d_tables.cpp
)
# Hex8, 3D state-based PD, brokenshire.
target_sources(ccmpd_tests PRIVATE unit/test_hex8.cpp verification/test_state_based_3d.cpp regression/test_brokenshire.cpp
  verification/test_brokenshire_small.cpp unit/test_pddo_3d.cpp)
# Adaptive switching (switching.scheme "e_r" and "d2") in 2D and 3D.
target_sources(ccmpd_tests PRIVATE verification/test_adaptive_switching.cpp)
# The result file (result.h5 + result.xdmf) and its CSV exports.
target_sources(ccmpd_tests PRIVATE unit/test_result_file.cpp)
target_link_libraries(ccmpd_tests PRIVATE ccmpd_solver ccmpd_cli_output GTest::gtest_main)
target_compile_definitions(ccmpd_tests PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_include_directories(ccmpd_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
gtest_discover_tests(ccmpd_tests DISCOVERY_TIMEOUT 60)

# solver.type "petsc": against the direct solver on one rank in-process (own main: PETSc and MPI
# end once), and under mpirun on 1, 2 and 4 ranks.
add_executable(ccmpd_petsc_tests verification/test_petsc_backend.cpp)
target_link_libraries(ccmpd_petsc_tests PRIVATE ccmpd_solver GTest::gtest)
target_compile_definitions(ccmpd_petsc_tests PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_include_directories(ccmpd_petsc_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
gtest_discover_tests(ccmpd_petsc_tests DISCOVERY_TIMEOUT 60)
add_test(NAME petsc_ranks COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/petsc_ranks.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})

# Command-line tests: every spec in jobs/ runs, every bad spec exits 2 naming its pointer.
add_test(NAME cli_jobs COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/run_jobs.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
add_test(NAME cli_bad_specs COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/bad_specs.sh $<TARGET_FILE:ccmpd> ${CMAKE_CURRENT_SOURCE_DIR}/specs/bad)
# The result file through other readers: h5dump and meshio's XDMF reader (ParaView's format).
add_test(NAME cli_result_readers COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/result_readers.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
set_tests_properties(cli_result_readers PROPERTIES SKIP_RETURN_CODE 77)

# Study service: unit tests of the store, sweeps, reports, workers, launcher, connection pool and HDF5
# files; HTTP integration tests on an ephemeral 127.0.0.1 port; the durability and README scripts.
add_executable(ccmpd_service_tests
  unit/test_store.cpp
  unit/test_answer_cache.cpp
  unit/test_connection_pool.cpp
  unit/test_sweep.cpp
  unit/test_report.cpp
  unit/test_trade_off.cpp
  unit/test_worker.cpp
  unit/test_launcher.cpp
  unit/test_h5_result.cpp
  service/test_http.cpp
  service/test_hardening.cpp
)
target_link_libraries(ccmpd_service_tests PRIVATE ccmpd_server ccmpd_solver PkgConfig::HTTPLIB GTest::gtest_main)
target_include_directories(ccmpd_service_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/service)
target_compile_definitions(ccmpd_service_tests PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}" CCMPD_BINARY="$<TARGET_FILE:ccmpd>")
add_dependencies(ccmpd_service_tests ccmpd)
gtest_discover_tests(ccmpd_service_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 180)
add_test(NAME service_kill9_recovery COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/service/kill9_recovery.sh $<TARGET_FILE:ccmpd>)
# kill -9 of job children at random moments in a 100-point study, then a full disk (a tmpfs) freed
# and --retry-failed: nothing lost, nothing run twice, results equal direct runs.
add_test(NAME service_kill9_children COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/service/kill9_children.py $<TARGET_FILE:ccmpd>)
set_tests_properties(service_kill9_children PROPERTIES TIMEOUT 900)
add_test(NAME service_readme_recipes COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/service/readme_recipes.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
add_test(NAME service_ranks_study COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/service/ranks_study.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
add_test(NAME service_study_table3 COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/service/study_table3.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
set_tests_properties(service_kill9_recovery service_readme_recipes service_study_table3 PROPERTIES TIMEOUT 300)
# A tiny switching study (scheme 1, "e_r" at two targets): the report's trade-off against each point's
# own stored history, the scheme 2 reference of the scheme 1 run, the CSV columns, old summaries.
add_test(NAME service_study_switching COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/service/study_switching.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
set_tests_properties(service_study_switching PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77)
# A three-point bending job through `ccmpd serve` keeps its snapshot fields: the field endpoints, the
# stored result.h5 (h5py) and its XDMF sidecar (issue 15).
add_test(NAME service_fields_e2e COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/service/fields_e2e.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
set_tests_properties(service_fields_e2e PROPERTIES TIMEOUT 900 SKIP_RETURN_CODE 77)
# docs/nginx/ccmpd.conf in front of ccmpd serve (TLS, deadlines, limits); exit 77 without nginx.
add_test(NAME service_nginx_proxy COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/service/nginx_proxy.py $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
set_tests_properties(service_nginx_proxy PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77)

# Comparisons against baselines and the Slurm executor (fake scheduler); the Slurm
# integration script (a one-node cluster on localhost; skipped, exit 77, only where Slurm cannot start).
add_executable(ccmpd_nightly_tests unit/test_compare.cpp unit/test_slurm_executor.cpp)
target_link_libraries(ccmpd_nightly_tests PRIVATE ccmpd_server ccmpd_solver GTest::gtest_main)
target_include_directories(ccmpd_nightly_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/server)
target_compile_definitions(ccmpd_nightly_tests PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
gtest_discover_tests(ccmpd_nightly_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)
add_test(NAME nightly_compare_cli COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/nightly/nightly_cli.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
add_test(NAME slurm_executor_integration COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm/run.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
set_tests_properties(nightly_compare_cli slurm_executor_integration PROPERTIES TIMEOUT 600)
# `ccmpd compare A.json B.json` of two snapshot files needs no data directory (issue 15).
add_test(NAME nightly_compare_files COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/nightly/compare_files.sh $<TARGET_FILE:ccmpd>)
set_tests_properties(nightly_compare_files PROPERTIES TIMEOUT 60)
set_tests_properties(slurm_executor_integration PROPERTIES SKIP_RETURN_CODE 77)

# Dashboard: its endpoints and the embedded files (C++), then web-static/ in headless
# chromium driven by playwright-core (tests/web/run.sh; 77 = skipped without chromium or node).
target_sources(ccmpd_service_tests PRIVATE service/test_web.cpp)
add_test(NAME web_dashboard COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/web/run.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR}
  ${CMAKE_CURRENT_BINARY_DIR}/web-screenshots)
set_tests_properties(web_dashboard PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77 RUN_SERIAL TRUE)

# Stiff and extreme cases (jobs/stability/), invariances, the resource guard, the numerics
# block; the CLI resource guard per scene (exit 3); >= 1000 generated malformed specs through the
# CLI and the HTTP API (tests/hostile/, about 1-2 minutes).
add_executable(ccmpd_stability_tests stability/test_stability.cpp)
target_link_libraries(ccmpd_stability_tests PRIVATE ccmpd_solver GTest::gtest_main)
target_compile_definitions(ccmpd_stability_tests PRIVATE CCMPD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_include_directories(ccmpd_stability_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
gtest_discover_tests(ccmpd_stability_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
add_test(NAME stability_resource_guard_cli COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/stability/resource_guard.sh $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR})
# Hostile HTTP requests against one server (bad UTF-8 and control bytes in paths, queries, headers and
# JSON strings, deep nesting, amplifying studies, wrong methods, slow-loris and idle connections).
add_test(NAME hostile_requests COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/hostile/requests.py $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR} 1000)
set_tests_properties(hostile_requests PROPERTIES TIMEOUT 300)
add_test(NAME hostile_input COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/hostile/run.py $<TARGET_FILE:ccmpd> ${CMAKE_SOURCE_DIR} 1000)
set_tests_properties(hostile_input PROPERTIES TIMEOUT 600)

# The engine's layers include only downwards (solver/CMakeLists.txt, docs/architecture.md).
add_test(NAME solver_layers COMMAND python3 ${CMAKE_SOURCE_DIR}/scripts/check_layers.py)
