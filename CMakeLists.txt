cmake_minimum_required(VERSION 3.16)
project(posereg VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(POSEREG_NATIVE "Compile with -march=native (AVX-512 on the project machines)" ON)
option(POSEREG_BUILD_TESTS "Build the GoogleTest suites" ON)
option(POSEREG_BUILD_BENCH "Build the benchmarks in bench/" ON)

if(POSEREG_NATIVE)
  add_compile_options(-march=native)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)
# GCC before 12.3 warns "__Y [may be] used uninitialized" inside its own
# AVX-512 intrinsics header whenever Eigen's AVX-512 reductions are inlined
# (_mm512_undefined_pd's self-initialisation, GCC PR 105593, fixed in 12.3
# and 13): on a CPU where -march=native enables AVX-512 every Eigen user
# prints it. Only such builds lose -W[maybe-]uninitialized; a portable
# build (-DPOSEREG_NATIVE=OFF) keeps both.
if(POSEREG_NATIVE AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND
   CMAKE_CXX_COMPILER_VERSION VERSION_LESS 12.3)
  include(CheckCXXSourceCompiles)
  set(CMAKE_REQUIRED_FLAGS -march=native)
  check_cxx_source_compiles("
    #ifndef __AVX512F__
    #error no AVX-512
    #endif
    int main() { return 0; }" POSEREG_NATIVE_HAS_AVX512)
  unset(CMAKE_REQUIRED_FLAGS)
  if(POSEREG_NATIVE_HAS_AVX512)
    add_compile_options(-Wno-maybe-uninitialized -Wno-uninitialized)
  endif()
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Ceres 2.1 REQUIRED)
list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(FindPoseregOpenCV)
find_package(glog REQUIRED)
find_package(gflags REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json 3 REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)

# One library per source folder. The link lines below are the layers of
# docs/ARCHITECTURE.md (DESIGN.md's table, with the two amendments described
# there): a folder may use the folders it links, directly or through them, and
# nothing else. Two checks hold the code to these lines (see posereg_library):
# link_check_<library> links each library whole with its own link line only,
# so a call into a folder it does not link is an undefined symbol at build
# time; the test `layering` checks every #include "<folder>/..." of a folder
# against the same lines (header-only use, which no linker sees).
# Sources are globbed so that adding a file never needs an edit here.
option(POSEREG_LINK_CHECK "Build link_check_<library> for every library" ON)
function(posereg_library name)
  cmake_parse_arguments(ARG "" "" "DIRS;DEPS" ${ARGN})
  set(sources "")
  foreach(dir ${ARG_DIRS})
    file(GLOB dir_sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/${dir}/*.cc)
    list(APPEND sources ${dir_sources})
  endforeach()
  if(sources)
    add_library(${name} STATIC ${sources})
    target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name} PUBLIC ${ARG_DEPS})
    if(POSEREG_LINK_CHECK)
      # Every object of the archive must resolve against DEPS alone (without
      # --whole-archive the linker would drop the objects main() never uses).
      add_executable(link_check_${name} ${PROJECT_SOURCE_DIR}/cmake/link_check_main.cc)
      target_link_libraries(link_check_${name} PRIVATE
        "$<LINK_LIBRARY:WHOLE_ARCHIVE,${name}>")
    endif()
  else()
    add_library(${name} INTERFACE)
    target_include_directories(${name} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name} INTERFACE ${ARG_DEPS})
  endif()
  # For the layering test: the folders of this library and of the posereg
  # libraries it links (their own lists are complete, as they come first).
  set(allowed ${ARG_DIRS})
  foreach(dep ${ARG_DEPS})
    get_property(dep_dirs GLOBAL PROPERTY POSEREG_ALLOWED_DIRS_${dep})
    list(APPEND allowed ${dep_dirs})
  endforeach()
  list(REMOVE_DUPLICATES allowed)
  set_property(GLOBAL PROPERTY POSEREG_ALLOWED_DIRS_${name} ${allowed})
  string(REPLACE ";" "," allowed_text "${allowed}")
  foreach(dir ${ARG_DIRS})
    set_property(GLOBAL APPEND PROPERTY POSEREG_LAYERS "${dir}=${allowed_text}")
  endforeach()
endfunction()

posereg_library(posereg_so3 DIRS src/so3 DEPS Eigen3::Eigen)
posereg_library(posereg_util DIRS src/util
  DEPS Eigen3::Eigen glog::glog hdf5::hdf5 OpenMP::OpenMP_CXX nlohmann_json::nlohmann_json)
posereg_library(posereg_data DIRS src/data
  DEPS posereg_so3 posereg_util PkgConfig::MATIO)
posereg_library(posereg_render DIRS src/render
  DEPS posereg_data ${OpenCV_LIBS} PkgConfig::MATIO)
posereg_library(posereg_augment DIRS src/augment
  DEPS posereg_data ${OpenCV_LIBS})
posereg_library(posereg_eval DIRS src/eval
  DEPS posereg_data ${OpenCV_LIBS})
posereg_library(posereg_network DIRS network
  DEPS posereg_util Eigen3::Eigen ${OpenCV_LIBS})
posereg_library(posereg_ceres DIRS cost_functions
  DEPS posereg_so3 posereg_network Ceres::ceres)
posereg_library(posereg_features DIRS src/features
  DEPS posereg_augment posereg_network)
posereg_library(posereg_train DIRS src/train
  DEPS posereg_features posereg_ceres posereg_render posereg_eval)

file(GLOB app_sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/apps/*.cc)
add_executable(posereg ${app_sources})
target_link_libraries(posereg PRIVATE posereg_train)
target_compile_definitions(posereg PRIVATE
  POSEREG_VERSION="${PROJECT_VERSION}"
  POSEREG_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

if(POSEREG_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  # One test binary per folder of tests/ (tests/<folder>/*_test.cc); the
  # files they read are in tests/fixtures/, which has no tests.
  # Each group links only the library it tests (and what its tests build
  # their inputs with), so that a broken file elsewhere does not stop it
  # from building. tests/apps runs the posereg binary and so waits for it;
  # only the groups in cli_test_groups see POSEREG_BIN, so a test elsewhere
  # that runs the binary does not compile.
  set(test_libs_so3 posereg_so3 Ceres::ceres)  # Ceres for the Jet tests
  set(test_libs_util posereg_util)
  set(test_libs_data posereg_data)
  set(test_libs_render posereg_render)
  set(test_libs_augment posereg_augment posereg_render)  # renders test images
  set(test_libs_eval posereg_eval)
  set(test_libs_network posereg_network)
  set(test_libs_cost_functions posereg_ceres)
  set(test_libs_features posereg_features posereg_render)  # renders datasets
  set(test_libs_train posereg_train)
  set(test_libs_apps posereg_train)
  set(cli_test_groups apps)
  file(GLOB test_dirs LIST_DIRECTORIES true ${PROJECT_SOURCE_DIR}/tests/*)
  foreach(test_dir ${test_dirs})
    if(IS_DIRECTORY ${test_dir})
      get_filename_component(group ${test_dir} NAME)
      file(GLOB test_sources CONFIGURE_DEPENDS ${test_dir}/*_test.cc)
      if(test_sources)
        if(NOT DEFINED test_libs_${group})
          message(FATAL_ERROR "tests/${group}: no test_libs_${group} in CMakeLists.txt")
        endif()
        add_executable(test_${group} ${test_sources})
        target_link_libraries(test_${group} PRIVATE ${test_libs_${group}} gflags GTest::gtest GTest::gtest_main GTest::gmock)
        target_compile_definitions(test_${group} PRIVATE
          POSEREG_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
          POSEREG_BINARY_DIR="${PROJECT_BINARY_DIR}")
        if(group IN_LIST cli_test_groups)
          target_compile_definitions(test_${group} PRIVATE POSEREG_BIN="$<TARGET_FILE:posereg>")
          add_dependencies(test_${group} posereg)
        endif()
        gtest_discover_tests(test_${group}
          WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
          DISCOVERY_TIMEOUT 60
          PROPERTIES ENVIRONMENT "POSEREG_SHARED_DIR=${PROJECT_SOURCE_DIR}/../shared")
      endif()
    endif()
  endforeach()

  get_property(layers GLOBAL PROPERTY POSEREG_LAYERS)
  string(REPLACE ";" "\n" layers_text "${layers}")
  file(GENERATE OUTPUT ${PROJECT_BINARY_DIR}/layers.txt CONTENT "${layers_text}\n")
  add_test(NAME layering COMMAND ${CMAKE_COMMAND}
    -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DLAYERS=${PROJECT_BINARY_DIR}/layers.txt
    -P ${PROJECT_SOURCE_DIR}/cmake/CheckLayering.cmake)
endif()

if(POSEREG_BUILD_BENCH)
  find_package(benchmark QUIET)
  file(GLOB bench_sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/bench/*_bench.cc)
  foreach(src ${bench_sources})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE posereg_train gflags)
    if(benchmark_FOUND)
      target_link_libraries(${name} PRIVATE benchmark::benchmark)
    endif()
    target_compile_definitions(${name} PRIVATE POSEREG_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  endforeach()
endif()
