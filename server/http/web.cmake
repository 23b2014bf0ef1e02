# Dashboard: web-static/ and the example specs of jobs/ are embedded into the binary, so
# that `ccmpd serve` serves them wherever it runs (CCMPD_WEB_STATIC=DIR serves a directory instead).
file(GLOB CCMPD_WEB_FILES RELATIVE ${CMAKE_SOURCE_DIR}/web-static CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/web-static/*)
list(FILTER CCMPD_WEB_FILES EXCLUDE REGEX "(^|/)\\.")
file(GLOB_RECURSE CCMPD_EXAMPLE_FILES RELATIVE ${CMAKE_SOURCE_DIR} CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/jobs/*.json)
list(SORT CCMPD_EXAMPLE_FILES)
set(_web_out ${CMAKE_CURRENT_BINARY_DIR}/generated/web_files.cpp)
set(_examples_out ${CMAKE_CURRENT_BINARY_DIR}/generated/example_files.cpp)
set(_web_deps)
foreach(f IN LISTS CCMPD_WEB_FILES)
  list(APPEND _web_deps ${CMAKE_SOURCE_DIR}/web-static/${f})
endforeach()
set(_example_deps)
foreach(f IN LISTS CCMPD_EXAMPLE_FILES)
  list(APPEND _example_deps ${CMAKE_SOURCE_DIR}/${f})
endforeach()
add_custom_command(OUTPUT ${_web_out}
  COMMAND ${CMAKE_COMMAND} -DROOT=${CMAKE_SOURCE_DIR}/web-static "-DFILES=${CCMPD_WEB_FILES}" -DNAME=web_files
          -DOUT=${_web_out} -P ${CMAKE_CURRENT_SOURCE_DIR}/http/embed_files.cmake
  DEPENDS ${_web_deps} ${CMAKE_CURRENT_SOURCE_DIR}/http/embed_files.cmake
  COMMENT "Embedding web-static/" VERBATIM)
add_custom_command(OUTPUT ${_examples_out}
  COMMAND ${CMAKE_COMMAND} -DROOT=${CMAKE_SOURCE_DIR} "-DFILES=${CCMPD_EXAMPLE_FILES}" -DNAME=example_files
          -DOUT=${_examples_out} -P ${CMAKE_CURRENT_SOURCE_DIR}/http/embed_files.cmake
  DEPENDS ${_example_deps} ${CMAKE_CURRENT_SOURCE_DIR}/http/embed_files.cmake
  COMMENT "Embedding the examples of jobs/" VERBATIM)
target_sources(ccmpd_http PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/http/web.cpp ${_web_out} ${_examples_out})
