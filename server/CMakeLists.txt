# The study service (HTTP job server, SQLite queue, HDF5 results; docs/service.md): one static
# library per folder, each linking only the layers below it (scripts/check_layers.py checks the
# includes). Every layer may use the whole engine (ccmpd_solver); headers are included by their
# layer path from server/ ("store/store.hpp").
#
#   commands  ccmpd serve / study / nightly / slurm-task ... (CLI11)
#   http      the HTTP routes, problem+json answers, the dashboard files (cpp-httplib)
#   reports   baselines and comparisons (JSON + HTML)
#   jobs      the local worker pool and the Slurm executor, the child-process launcher
#   studies   sweeps, job and study submission, the study report
#   store     the SQLite job store, result HDF5 files, whole-file reads, the clock
find_package(SQLite3 REQUIRED)
find_package(Threads REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)

add_library(ccmpd_store STATIC store/store.cpp store/h5_result.cpp)
target_include_directories(ccmpd_store PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} PRIVATE ${HDF5_INCLUDE_DIRS})
target_link_libraries(ccmpd_store PUBLIC ccmpd_solver SQLite::SQLite3 PRIVATE ${HDF5_C_LIBRARIES})

add_library(ccmpd_studies STATIC studies/sweep.cpp studies/service.cpp studies/report.cpp studies/crack_figures.cpp)
target_link_libraries(ccmpd_studies PUBLIC ccmpd_store)

add_library(ccmpd_jobs STATIC jobs/launcher.cpp jobs/attempt.cpp jobs/worker.cpp jobs/slurm_executor.cpp)
target_link_libraries(ccmpd_jobs PUBLIC ccmpd_studies CLI11::CLI11 Threads::Threads)

add_library(ccmpd_reports STATIC reports/compare.cpp reports/baseline.cpp)
target_link_libraries(ccmpd_reports PUBLIC ccmpd_studies)

# The OpenAPI document and the dashboard are embedded so that the binary serves them wherever it runs.
file(READ ${CMAKE_SOURCE_DIR}/schemas/openapi.json CCMPD_OPENAPI_TEXT)
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/http/server_generated.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/server_generated.hpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/schemas/openapi.json)
add_library(ccmpd_http STATIC http/http.cpp http/answer_cache.cpp http/connection_pool.cpp http/compare_routes.cpp http/field_routes.cpp)
target_include_directories(ccmpd_http PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
find_package(ZLIB REQUIRED)  # field answers gzipped by the server (http/field_routes.cpp)
target_link_libraries(ccmpd_http PUBLIC ccmpd_jobs ccmpd_reports PkgConfig::HTTPLIB PRIVATE OpenSSL::Crypto ZLIB::ZLIB)
include(${CMAKE_CURRENT_SOURCE_DIR}/http/web.cmake)

add_library(ccmpd_commands STATIC commands/commands.cpp commands/nightly_commands.cpp)
# Both files keep their own file-local exit codes and helpers: never one unity translation unit.
set_source_files_properties(commands/nightly_commands.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
target_link_libraries(ccmpd_commands PUBLIC ccmpd_http CLI11::CLI11 Threads::Threads)

# What the CLI and the tests link: the whole service.
add_library(ccmpd_server INTERFACE)
target_link_libraries(ccmpd_server INTERFACE ccmpd_commands)
