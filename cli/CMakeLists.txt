add_library(ccmpd_cli_output STATIC output.cpp)
target_link_libraries(ccmpd_cli_output PUBLIC ccmpd_solver)
target_include_directories(ccmpd_cli_output PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

add_executable(ccmpd main.cpp)
target_link_libraries(ccmpd PRIVATE ccmpd_cli_output ccmpd_solver ccmpd_server CLI11::CLI11)
