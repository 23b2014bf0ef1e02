# The engine: one static library per layer, each linking only the layers below it (no HTTP, no
# SQLite anywhere here). Headers are included by their layer path from solver/ ("linalg/woodbury.hpp").
#
#   scenes    bar1d, plate2d, three_point_bending, brokenshire; the scene table; run()
#   fracture  the sequentially linear crack driver, its unit-load operator and solver backends
#   io        the result file (HDF5 + XDMF sidecar) and its CSV exports
#   models    2D and 3D state-based PD coupled to FEM (K, rows, reactions from the laws), PDDO
#   spec      the spec parser (JSON Schema + semantic rules, scenes through a registry), Result
#   linalg    UMFPACK LU, Woodbury row updates, constraints, block rows, repeated block rows
#   laws      bond and element laws, the coupling rule (header-only, pure functions)
#   mesh      uniform grids, graded hex meshes, partial areas
#   core      errors, progress, timing, expressions, numerics blocks, JSON Pointer tokens, atomic file writes
# Explicit source lists.

find_library(CCMPD_UMFPACK_LIB umfpack REQUIRED)
find_path(CCMPD_SUITESPARSE_INCLUDE umfpack.h PATH_SUFFIXES suitesparse REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)

add_library(ccmpd_core STATIC core/error.cpp core/expression.cpp core/stability.cpp core/atomic_file.cpp)
target_include_directories(ccmpd_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ccmpd_core PUBLIC nlohmann_json::nlohmann_json PRIVATE muparser::muparser)

add_library(ccmpd_mesh STATIC mesh/grid.cpp mesh/mesh3d.cpp mesh/partial_area.cpp)
target_link_libraries(ccmpd_mesh PUBLIC ccmpd_core)

add_library(ccmpd_laws INTERFACE)
target_link_libraries(ccmpd_laws INTERFACE ccmpd_mesh Eigen3::Eigen)

# UMFPACK (64-bit, SuiteSparse 5.12; BLAS through the libblas.so.3 alternative = OpenBLAS here,
# checked at run time by blas_in_use()).
add_library(ccmpd_linalg STATIC linalg/sparse_solver.cpp linalg/woodbury.cpp linalg/constraints.cpp linalg/repeated_block_rows.cpp)
target_include_directories(ccmpd_linalg PRIVATE ${CCMPD_SUITESPARSE_INCLUDE})
target_link_libraries(ccmpd_linalg PUBLIC ccmpd_mesh Eigen3::Eigen PRIVATE ${CCMPD_UMFPACK_LIB} ${CMAKE_DL_LIBS})

add_library(ccmpd_models STATIC models/state_based.cpp models/state_based_3d.cpp models/pddo.cpp models/bond_based_2d.cpp)
target_link_libraries(ccmpd_models PUBLIC ccmpd_laws ccmpd_linalg)

add_library(ccmpd_spec STATIC spec/spec.cpp spec/result.cpp spec/resources.cpp)
target_include_directories(ccmpd_spec PUBLIC ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(ccmpd_spec PUBLIC ccmpd_core PRIVATE OpenSSL::Crypto)

add_library(ccmpd_io STATIC io/result_file.cpp io/csv_text.cpp io/hdf5_read.cpp)
target_include_directories(ccmpd_io PRIVATE ${HDF5_INCLUDE_DIRS})
find_package(ZLIB REQUIRED)  # the result file's chunks are deflated on all threads (io/result_file.cpp)
target_link_libraries(ccmpd_io PUBLIC ccmpd_spec PRIVATE ${HDF5_C_LIBRARIES} ZLIB::ZLIB)

# PETSc 3.18 (Debian petsc-dev: OpenMPI, hypre, MUMPS, 32-bit indices) for solver.type "petsc".
# Only petsc_backend.cpp sees PETSc and MPI; the rest of the engine sees system_solver.hpp.
find_package(MPI REQUIRED COMPONENTS C)
pkg_check_modules(PETSC REQUIRED IMPORTED_TARGET PETSc>=3.18)
add_library(ccmpd_fracture STATIC fracture/params.cpp fracture/reduced_solver.cpp fracture/petsc_backend.cpp)
target_link_libraries(ccmpd_fracture PUBLIC ccmpd_models ccmpd_spec PRIVATE PkgConfig::PETSC MPI::MPI_C)

add_library(ccmpd_scenes STATIC
  scenes/bar1d.cpp
  scenes/plate2d.cpp
  scenes/plate2d_interfaces.cpp
  scenes/three_point_bending.cpp
  scenes/brokenshire.cpp
  scenes/builtin_scenes.cpp
  scenes/run.cpp
)
target_link_libraries(ccmpd_scenes PUBLIC ccmpd_fracture ccmpd_models ccmpd_spec)

if(OpenMP_CXX_FOUND)
  foreach(lib ccmpd_linalg ccmpd_models ccmpd_scenes ccmpd_io)
    target_link_libraries(${lib} PUBLIC OpenMP::OpenMP_CXX)
  endforeach()
endif()

# What the CLI, the service, the tests and the benchmarks link: the whole engine.
add_library(ccmpd_solver INTERFACE)
target_link_libraries(ccmpd_solver INTERFACE ccmpd_scenes ccmpd_io)
