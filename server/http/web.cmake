# Dashboard: web-static/ and the example specs of jobs/ are embedded into the binary, so
# that `ccmpd serve` serves them wherever it runs (CCMPD_WEB_STATIC=DIR serves a directory instead).
file(GLOB CCMPD_WEB_FILES LIST_DIRECTORIES false RELATIVE ${CMAKE_SOURCE_DIR}/web-static CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/web-static/*)
list(FILTER CCMPD_WEB_FILES EXCLUDE REGEX "(^|/)\\.")
file(GLOB_RECURSE CCMPD_EXAMPLE_FILES RELATIVE ${CMAKE_SOURCE_DIR} CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/jobs/*.json)
list(SORT CCMPD_EXAMPLE_FILES)

# Third-party browser libraries (the field view's plotly.js) come from npm, never from the repository:
# web-static/vendor/package.json + package-lock.json pin them, `npm ci` installs them into
# web-static/vendor/node_modules at configure time (when missing or older than the lock file), and
# they are embedded as vendor/<file>. Without npm (or offline) the build still succeeds: the
# dashboard then says on the job view that the field view is unavailable (docs/dashboard.md).
option(CCMPD_WEB_NPM "Run npm ci in web-static/vendor at configure time when its node_modules are missing or stale" ON)
set(_vendor_dir ${CMAKE_SOURCE_DIR}/web-static/vendor)
set(_vendor_lock ${_vendor_dir}/package-lock.json)
set(_vendor_stamp ${_vendor_dir}/node_modules/.package-lock.json)
set(CCMPD_WEB_VENDOR_FILES "vendor/plotly.min.js=${_vendor_dir}/node_modules/plotly.js-dist-min/plotly.min.js")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${_vendor_lock})
if(CCMPD_WEB_NPM AND EXISTS ${_vendor_lock} AND (NOT EXISTS ${_vendor_stamp} OR ${_vendor_lock} IS_NEWER_THAN ${_vendor_stamp}))
  find_program(CCMPD_NPM npm)
  if(CCMPD_NPM)
    message(STATUS "Dashboard: npm ci in web-static/vendor (plotly.js for the field view)")
    execute_process(COMMAND ${CCMPD_NPM} ci --no-audit --no-fund --loglevel=error
      WORKING_DIRECTORY ${_vendor_dir} RESULT_VARIABLE _npm_rc OUTPUT_VARIABLE _npm_out ERROR_VARIABLE _npm_out TIMEOUT 600)
    if(NOT _npm_rc EQUAL 0)
      message(WARNING "Dashboard: npm ci in web-static/vendor failed (${_npm_rc}): ${_npm_out}\nThe field view will say that its library is missing.")
    endif()
  else()
    message(WARNING "Dashboard: npm not found; the field view will say that its library is missing (scripts/setup.sh installs npm)")
  endif()
endif()
set(_incbin)
set(_vendor_deps)
foreach(entry IN LISTS CCMPD_WEB_VENDOR_FILES)
  string(REGEX REPLACE "^[^=]*=" "" _src "${entry}")
  if(EXISTS ${_src})
    list(APPEND _incbin "${entry}")
    list(APPEND _vendor_deps ${_src})
  else()
    message(STATUS "Dashboard: ${_src} missing: not embedded (the field view shows a notice instead)")
  endif()
endforeach()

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
  COMMAND ${CMAKE_COMMAND} -DROOT=${CMAKE_SOURCE_DIR}/web-static "-DFILES=${CCMPD_WEB_FILES}" "-DINCBIN=${_incbin}" -DNAME=web_files
          -DOUT=${_web_out} -P ${CMAKE_CURRENT_SOURCE_DIR}/http/embed_files.cmake
  DEPENDS ${_web_deps} ${_vendor_deps} ${CMAKE_CURRENT_SOURCE_DIR}/http/embed_files.cmake
  COMMENT "Embedding web-static/" VERBATIM)
add_custom_command(OUTPUT ${_examples_out}
  COMMAND ${CMAKE_COMMAND} -DROOT=${CMAKE_SOURCE_DIR} "-DFILES=${CCMPD_EXAMPLE_FILES}" -DNAME=example_files
          -DOUT=${_examples_out} -P ${CMAKE_CURRENT_SOURCE_DIR}/http/embed_files.cmake
  DEPENDS ${_example_deps} ${CMAKE_CURRENT_SOURCE_DIR}/http/embed_files.cmake
  COMMENT "Embedding the examples of jobs/" VERBATIM)
target_sources(ccmpd_http PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/http/web.cpp ${_web_out} ${_examples_out})
