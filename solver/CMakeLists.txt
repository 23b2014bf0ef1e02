# The engine library: no HTTP, no SQLite. Explicit source list.
add_library(ccmpd_solver STATIC
  error.cpp
  spec.cpp
  expression.cpp
  grid.cpp
  result.cpp
  run.cpp
  resources.cpp
  scenes.cpp
  bar1d.cpp
  partial_area.cpp
  plate2d.cpp
  sparse_solver.cpp
  woodbury.cpp
  constraints.cpp
  state_based.cpp
  pddo.cpp
  three_point_bending.cpp
  hdf5_output.cpp
)
target_include_directories(ccmpd_solver PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(ccmpd_solver PUBLIC nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE muparser::muparser OpenSSL::Crypto)
if(OpenMP_CXX_FOUND)
  target_link_libraries(ccmpd_solver PUBLIC OpenMP::OpenMP_CXX)
endif()

# Issue 4: UMFPACK (64-bit, SuiteSparse 5.12; BLAS through the libblas.so.3 alternative =
# OpenBLAS here, checked at run time by blas_in_use()) and the HDF5 C API for run files.
find_library(CCMPD_UMFPACK_LIB umfpack REQUIRED)
find_path(CCMPD_SUITESPARSE_INCLUDE umfpack.h PATH_SUFFIXES suitesparse REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
target_include_directories(ccmpd_solver PRIVATE ${CCMPD_SUITESPARSE_INCLUDE} ${HDF5_INCLUDE_DIRS})
target_link_libraries(ccmpd_solver PRIVATE ${CCMPD_UMFPACK_LIB} ${HDF5_C_LIBRARIES} ${CMAKE_DL_LIBS})

# Issue 7: Hex8 FEM + 3D state-based PD, graded hex meshes, the brokenshire scene.
target_sources(ccmpd_solver PRIVATE mesh3d.cpp state_based_3d.cpp brokenshire.cpp)

# Issue 9: the numerics block of results (rounding floor of e_r; rcond, residual, refinements).
target_sources(ccmpd_solver PRIVATE stability.cpp)
