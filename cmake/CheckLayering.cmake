# The `layering` test (CMakeLists.txt): every #include "<folder>/..." in a
# library folder must name that folder or one of the folders its library
# links, directly or through them. The linker checks calls (link_check_*);
# this catches what it cannot see, the use of a header-only part (templates,
# inline functions, types) of a folder that is not linked.
#
# Usage: cmake -DSOURCE_DIR=<repo> -DLAYERS=<file> -P CheckLayering.cmake
# LAYERS holds one line per folder, "<folder>=<allowed>,<allowed>,...".
if(NOT SOURCE_DIR OR NOT LAYERS)
  message(FATAL_ERROR "usage: cmake -DSOURCE_DIR=DIR -DLAYERS=FILE -P CheckLayering.cmake")
endif()
file(STRINGS ${LAYERS} layer_lines)
set(library_dirs "")
foreach(line ${layer_lines})
  string(FIND "${line}" "=" equals)
  string(SUBSTRING "${line}" 0 ${equals} dir)
  list(APPEND library_dirs ${dir})
endforeach()

set(violations 0)
set(checked 0)
foreach(line ${layer_lines})
  string(FIND "${line}" "=" equals)
  string(SUBSTRING "${line}" 0 ${equals} dir)
  math(EXPR start "${equals} + 1")
  string(SUBSTRING "${line}" ${start} -1 allowed)
  string(REPLACE "," ";" allowed "${allowed}")
  file(GLOB files ${SOURCE_DIR}/${dir}/*.h ${SOURCE_DIR}/${dir}/*.cc)
  foreach(file ${files})
    math(EXPR checked "${checked} + 1")
    file(STRINGS ${file} includes REGEX "^[ \t]*#[ \t]*include[ \t]+\"")
    foreach(include ${includes})
      string(REGEX REPLACE "^[ \t]*#[ \t]*include[ \t]+\"([^\"]*)\".*" "\\1" path "${include}")
      # The folder of the included file: src/<name> for the core library,
      # else the top-level folder (network, cost_functions, apps, tests...).
      if(path MATCHES "^src/[^/]+/")
        string(REGEX REPLACE "^(src/[^/]+)/.*" "\\1" target_dir "${path}")
      elseif(path MATCHES "^[^/]+/")
        string(REGEX REPLACE "^([^/]+)/.*" "\\1" target_dir "${path}")
      else()
        continue()  # a file beside it, by relative name
      endif()
      if(NOT IS_DIRECTORY ${SOURCE_DIR}/${target_dir})
        continue()  # a third-party header such as "ceres/jet.h"
      endif()
      list(FIND allowed ${target_dir} allowed_index)
      list(FIND library_dirs ${target_dir} library_index)
      if(allowed_index EQUAL -1)
        file(RELATIVE_PATH relative ${SOURCE_DIR} ${file})
        if(library_index EQUAL -1)
          message(SEND_ERROR "${relative}: includes \"${path}\", outside every library folder")
        else()
          message(SEND_ERROR "${relative}: includes \"${path}\", but ${dir} does not link ${target_dir} (it may use: ${line})")
        endif()
        math(EXPR violations "${violations} + 1")
      endif()
    endforeach()
  endforeach()
endforeach()
if(violations GREATER 0)
  message(FATAL_ERROR "${violations} include(s) against the layers of docs/ARCHITECTURE.md")
endif()
list(LENGTH library_dirs folders)
message(STATUS "layering: ${checked} files in ${folders} folders keep to the link lines")
