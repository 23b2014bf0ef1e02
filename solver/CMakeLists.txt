# The engine library: no HTTP, no SQLite. Explicit source list.
add_library(ccmpd_solver STATIC
  error.cpp
  spec.cpp
  expression.cpp
  grid.cpp
  result.cpp
  run.cpp
  scenes.cpp
  bar1d.cpp
  partial_area.cpp
  plate2d.cpp
)
target_include_directories(ccmpd_solver PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(ccmpd_solver PUBLIC nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE muparser::muparser OpenSSL::Crypto)
if(OpenMP_CXX_FOUND)
  target_link_libraries(ccmpd_solver PUBLIC OpenMP::OpenMP_CXX)
endif()

# Issue 7: Hex8 FEM + 3D state-based PD, graded hex meshes, the brokenshire scene.
target_sources(ccmpd_solver PRIVATE mesh3d.cpp state_based_3d.cpp)
