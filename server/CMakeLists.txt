# The study service (HTTP job server, SQLite queue, HDF5 results); see docs/service.md.
find_package(SQLite3 REQUIRED)
find_package(Threads REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)

# The OpenAPI document is embedded so that the binary serves it wherever it runs.
file(READ ${CMAKE_SOURCE_DIR}/schemas/openapi.json CCMPD_OPENAPI_TEXT)
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/server_generated.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/server_generated.hpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/schemas/openapi.json)

add_library(ccmpd_server STATIC
  store.cpp
  sweep.cpp
  report.cpp
  launcher.cpp
  h5_result.cpp
  worker.cpp
  service.cpp
  http.cpp
  commands.cpp
)
target_include_directories(ccmpd_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
  PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated ${HDF5_INCLUDE_DIRS})
target_link_libraries(ccmpd_server
  PUBLIC ccmpd_solver CLI11::CLI11
  PRIVATE SQLite::SQLite3 ${HDF5_C_LIBRARIES} PkgConfig::HTTPLIB OpenSSL::Crypto Threads::Threads)
include(${CMAKE_CURRENT_SOURCE_DIR}/web.cmake)

# Baselines, comparisons (JSON + HTML), the nightly suite, the Slurm executor.
target_sources(ccmpd_server PRIVATE compare.cpp baseline.cpp compare_routes.cpp slurm_executor.cpp nightly_commands.cpp)
