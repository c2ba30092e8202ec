cmake_minimum_required(VERSION 3.18)
project(airalign VERSION 0.1.0 LANGUAGES CXX)

# ---- options -------------------------------------------------------------------------------------------------
option(AIRALIGN_WITH_OPENCV "Image decoding/encoding through OpenCV (JPEG, PNG, WebP)" ON)
option(AIRALIGN_BUILD_TESTS "Build the GoogleTest suite (CTest)" ON)
option(AIRALIGN_BUILD_BENCH "Build the benchmarks in bench/" ON)
option(AIRALIGN_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(AIRALIGN_FUZZ "Build the libFuzzer targets in tests/fuzz/ (clang; implies AIRALIGN_SANITIZE)" OFF)
set(AIRALIGN_FUZZ_SECONDS 10 CACHE STRING "Seconds per fuzz target in the CTest run (scripts/fuzz.sh runs longer)")
option(AIRALIGN_USE_TCMALLOC "Link tcmalloc (big speed-up for attention on these VMs)" ON)
option(AIRALIGN_UNITY "Unity build: a handful of source files per translation unit (halves the build on 2 cores)" ON)
option(AIRALIGN_PCH "Precompiled headers: libtorch's, nlohmann-json's and spdlog's headers parsed once per build" ON)
option(AIRALIGN_BUILD_PYTHON "Build the Python module (python/airalign; `pip install .` turns it on)" OFF)
option(AIRALIGN_REQUIRE_CUDA "Fail at configure time unless the libtorch found has CUDA (scripts/build-cuda.sh)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# Most of a TU's compile time is libtorch's, CLI11's and nlohmann-json's headers and the templates they instantiate;
# a unity build pays for them once per batch instead of once per file. Sources keep unity-safe names (no clashing
# file-local helpers in one target). -DAIRALIGN_UNITY=OFF builds file by file.
set(CMAKE_UNITY_BUILD ${AIRALIGN_UNITY})
set(CMAKE_UNITY_BUILD_BATCH_SIZE 6)
# ccache (the build scripts use it when installed): paths relative to the source tree, so that a second clone of the
# same commit hits the cache of the first; and the two settings ccache needs to cache TUs built on a precompiled header.
if(CMAKE_CXX_COMPILER_LAUNCHER MATCHES "(^|/)ccache$")
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env CCACHE_BASEDIR=${CMAKE_SOURCE_DIR}
    CCACHE_SLOPPINESS=pch_defines,time_macros ${CMAKE_CXX_COMPILER_LAUNCHER})
endif()
if(AIRALIGN_PCH)
  # A precompiled header that does not fit a TU's flags is ignored silently by GCC: say so instead.
  add_compile_options(-Winvalid-pch)
endif()

# ---- dependencies ----------------------------------------------------------------------------------------------
# The core (safetensors, pi3, the `pi3`/`inspect` commands on tensor input, training, eval) needs only libtorch and
# header-only libraries, so that it builds on a GPU machine that has a CUDA libtorch and nothing else.
# Folders searched first for every dependency (scripts/gpu-check.sh points it at its unpacked package bundle).
set(AIRALIGN_EXTRA_PREFIX_PATH "" CACHE STRING "Prefixes searched first for dependencies (;-separated)")
if(AIRALIGN_EXTRA_PREFIX_PATH)
  list(PREPEND CMAKE_PREFIX_PATH ${AIRALIGN_EXTRA_PREFIX_PATH})
endif()
# The Python module builds against the torch of the Python it is built for (one libtorch per process): without a
# Torch_DIR, that torch's CMake config is found through the interpreter (python/find_torch.py).
if(AIRALIGN_BUILD_PYTHON)
  find_package(Python 3.8 REQUIRED COMPONENTS Interpreter Development.Module)
  if(NOT Torch_DIR)
    execute_process(COMMAND ${Python_EXECUTABLE} ${CMAKE_SOURCE_DIR}/python/find_torch.py
      OUTPUT_VARIABLE airalign_py_torch OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE airalign_rc)
    if(NOT airalign_rc EQUAL 0 OR NOT airalign_py_torch)
      message(FATAL_ERROR "airalign: no torch 2.x found for ${Python_EXECUTABLE}: install torch into that environment first")
    endif()
    list(PREPEND CMAKE_PREFIX_PATH ${airalign_py_torch})
    set(Torch_DIR ${airalign_py_torch}/share/cmake/Torch CACHE PATH "" FORCE)
    set(Caffe2_DIR ${airalign_py_torch}/share/cmake/Caffe2 CACHE PATH "" FORCE)
  endif()
  if(NOT CMAKE_CUDA_COMPILER AND EXISTS /usr/local/cuda/bin/nvcc)
    set(CMAKE_CUDA_COMPILER /usr/local/cuda/bin/nvcc)
  endif()
  if(NOT DEFINED ENV{TORCH_CUDA_ARCH_LIST})
    set(ENV{TORCH_CUDA_ARCH_LIST} "8.0;9.0")
  endif()
endif()
find_package(Torch REQUIRED)
# PyTorch's libtorch (2.x) is what the Python module links: its trees compile position-independent code, so that
# `pip install .` can reuse a build-cuda/ tree (scripts/test-python.sh does) and only compile the module. -fPIC on
# every translation unit, executables included (not the POSITION_INDEPENDENT_CODE property, which gives executables
# -fPIE): one setting for all, so the precompiled headers stay valid across targets.
if(Torch_VERSION VERSION_GREATER_EQUAL 2 OR AIRALIGN_BUILD_PYTHON)
  add_compile_options(-fPIC)
endif()
find_package(nlohmann_json 3.9 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(Threads REQUIRED)

# PyTorch's own libtorch ships a fmt (12.x) in its include folder for its internals; our code and spdlog use the
# system's (Debian 12: fmt 9). libtorch's include folder comes first on the command line, so a folder holding only a
# link to the system's fmt goes before it: every #include <fmt/...> then finds the fmt that spdlog was built with.
if(EXISTS "${TORCH_INSTALL_PREFIX}/include/fmt")
  get_target_property(airalign_fmt_inc fmt::fmt INTERFACE_INCLUDE_DIRECTORIES)
  list(GET airalign_fmt_inc 0 airalign_fmt_inc)
  if(NOT EXISTS "${airalign_fmt_inc}/fmt/format.h")
    message(FATAL_ERROR "fmt headers not found at ${airalign_fmt_inc} (libfmt-dev)")
  endif()
  set(AIRALIGN_FMT_SHIM ${CMAKE_BINARY_DIR}/fmt-shim)
  file(MAKE_DIRECTORY ${AIRALIGN_FMT_SHIM})
  file(CREATE_LINK "${airalign_fmt_inc}/fmt" "${AIRALIGN_FMT_SHIM}/fmt" SYMBOLIC)
  include_directories(BEFORE SYSTEM ${AIRALIGN_FMT_SHIM})
endif()

# PyTorch's libraries are built with a newer GCC (a devtoolset) and export their own copies of parts of libstdc++
# (std::filesystem among them). Resolved first, those copies crash our code (std::filesystem::remove_all jumps to
# null). Naming libstdc++ first among an executable's libraries makes the dynamic linker take the system's.
if(Torch_VERSION VERSION_GREATER_EQUAL 2 AND NOT AIRALIGN_SANITIZE)
  add_link_options("LINKER:--push-state,--no-as-needed,-lstdc++,--pop-state")
endif()

# Torch's flags carry the C++ ABI choice (_GLIBCXX_USE_CXX11_ABI): every TU must agree with libtorch.
set(CMAKE_CXX_FLAGS "${CMAKE_CXX_FLAGS} ${TORCH_CXX_FLAGS}")
# A CUDA libtorch (PyTorch's own, 2.x) defines the torch_cuda target; Debian's libtorch-dev is CPU-only.
set(AIRALIGN_HAVE_CUDA 0)
if(TARGET torch_cuda)
  set(AIRALIGN_HAVE_CUDA 1)
endif()
if(AIRALIGN_REQUIRE_CUDA AND NOT AIRALIGN_HAVE_CUDA)
  message(FATAL_ERROR "AIRALIGN_REQUIRE_CUDA: the libtorch at ${Torch_DIR} has no CUDA (no torch_cuda target)")
endif()
message(STATUS "airalign: libtorch ${Torch_VERSION} at ${Torch_DIR}, CUDA ${AIRALIGN_HAVE_CUDA}")

if(AIRALIGN_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "AIRALIGN_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  set(AIRALIGN_SANITIZE ON)
  # Coverage instrumentation for every TU (the fuzz targets link libFuzzer itself); the ASan runtime gives the
  # instrumented test binaries no-op coverage hooks, so one build tree serves the sanitized suite and the fuzzers.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
set(AIRALIGN_SANITIZED 0)
if(AIRALIGN_SANITIZE)
  set(AIRALIGN_SANITIZED 1)
  # -O1 and line tables only: readable reports at a fraction of the compile time of -O3 -g with torch's headers.
  # Every UB report is an error (no recovery), so a UBSan finding fails its test.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -O1)
  if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    add_compile_options(-gline-tables-only)
  else()
    add_compile_options(-g1)
  endif()
  add_link_options(-fsanitize=address,undefined)
  set(AIRALIGN_USE_TCMALLOC OFF)
endif()

set(AIRALIGN_OPENCV_LIBS "")
if(AIRALIGN_WITH_OPENCV)
  find_package(OpenCV QUIET COMPONENTS core imgproc imgcodecs)
  if(OpenCV_FOUND)
    set(AIRALIGN_OPENCV_INCLUDE ${OpenCV_INCLUDE_DIRS})
    set(AIRALIGN_OPENCV_LIBS ${OpenCV_LIBS})
  else()
    # Debian ships OpenCVConfig.cmake only in the heavy libopencv-dev meta package; the three -dev packages we
    # install have headers and libraries but no config file, so look them up directly.
    find_path(AIRALIGN_OPENCV_INCLUDE opencv2/core.hpp PATH_SUFFIXES opencv4)
    foreach(m core imgproc imgcodecs)
      find_library(AIRALIGN_OPENCV_${m} opencv_${m})
      if(NOT AIRALIGN_OPENCV_${m})
        message(FATAL_ERROR "OpenCV ${m} not found: run scripts/setup.sh or pass -DAIRALIGN_WITH_OPENCV=OFF")
      endif()
      list(APPEND AIRALIGN_OPENCV_LIBS ${AIRALIGN_OPENCV_${m}})
    endforeach()
    if(NOT AIRALIGN_OPENCV_INCLUDE)
      message(FATAL_ERROR "OpenCV headers not found: run scripts/setup.sh or pass -DAIRALIGN_WITH_OPENCV=OFF")
    endif()
  endif()
endif()

# OpenCV's video I/O (follow's video, camera and stream inputs; synth's approach video) is optional: without it
# those inputs are refused with a message and image folders still work.
set(AIRALIGN_HAVE_VIDEOIO 0)
if(AIRALIGN_WITH_OPENCV)
  find_path(AIRALIGN_OPENCV_VIDEOIO_INCLUDE opencv2/videoio.hpp HINTS ${AIRALIGN_OPENCV_INCLUDE} PATH_SUFFIXES opencv4)
  find_library(AIRALIGN_OPENCV_videoio opencv_videoio)
  if(AIRALIGN_OPENCV_VIDEOIO_INCLUDE AND AIRALIGN_OPENCV_videoio)
    set(AIRALIGN_HAVE_VIDEOIO 1)
    list(APPEND AIRALIGN_OPENCV_LIBS ${AIRALIGN_OPENCV_videoio})
  else()
    message(STATUS "OpenCV video I/O not found (libopencv-videoio-dev): follow reads image folders and stdin only")
  endif()
endif()

find_package(OpenSSL QUIET COMPONENTS Crypto)
# libzip's CMake config on Debian 12 references tools (zipcmp, ...) from other packages: find the library directly.
find_path(AIRALIGN_LIBZIP_INCLUDE zip.h)
find_library(AIRALIGN_LIBZIP_LIB zip)
set(libzip_FOUND OFF)
if(AIRALIGN_LIBZIP_INCLUDE AND AIRALIGN_LIBZIP_LIB)
  set(libzip_FOUND ON)
endif()

set(AIRALIGN_TCMALLOC "")
if(AIRALIGN_USE_TCMALLOC)
  find_library(AIRALIGN_TCMALLOC_LIB NAMES tcmalloc_minimal libtcmalloc_minimal.so.4)
  if(AIRALIGN_TCMALLOC_LIB)
    set(AIRALIGN_TCMALLOC "-Wl,--no-as-needed" ${AIRALIGN_TCMALLOC_LIB} "-Wl,--as-needed")
  else()
    message(WARNING "tcmalloc not found: attention will be several times slower (scripts/setup.sh installs it)")
  endif()
endif()

# ---- the libraries -------------------------------------------------------------------------------------------
# Two libraries: airalign_core, everything that only reads and writes files (safetensors reader, PairUAV labels and
# index, the feature-store reader, eval and the metric, pi3 configs and layouts, inspect). It links no libtorch, so
# the front binary built from it starts at once. airalign_lib: the rest (π³, extraction, training, images), on
# libtorch.
# Each folder of src/airalign/ says which of its sources are which, in its own CMakeLists.txt, as one or two source
# targets named for it: airalign_<folder>_core (torch-free, compiled into airalign_core) and
# airalign_<folder>_torch (compiled into airalign_lib). They are INTERFACE targets that only carry sources, so each
# library still compiles its sources together (one set of unity batches and one precompiled header per library).
# Sources with a build variant come in twins: NAME_<tag>.cpp (built when `enabled`) and NAME_no<tag>.cpp (else).
# _cv / _nocv: image decoding through OpenCV, or clear errors without it. _cuda / _nocuda: the CUDA runtime API
# (device properties), only in builds against a CUDA libtorch.
function(airalign_pick_variant list_var tag enabled)
  set(all ${${list_var}})
  set(with ${all})
  list(FILTER with INCLUDE REGEX "_${tag}\\.cpp$")
  set(without ${all})
  list(FILTER without INCLUDE REGEX "_no${tag}\\.cpp$")
  list(FILTER all EXCLUDE REGEX "_(no)?${tag}\\.cpp$")
  if(enabled)
    list(APPEND all ${with})
  else()
    list(APPEND all ${without})
  endif()
  set(${list_var} ${all} PARENT_SCOPE)
endfunction()
# airalign_folder(NAME [TORCH_FREE file.cpp ... | ALL_TORCH_FREE]), called from src/airalign/NAME/CMakeLists.txt:
# the files after TORCH_FREE (or all of them) go to airalign_NAME_core, the folder's other .cpp files to
# airalign_NAME_torch.
set(AIRALIGN_CORE_FOLDERS "")
set(AIRALIGN_TORCH_FOLDERS "")
function(airalign_folder name)
  cmake_parse_arguments(PARSE_ARGV 1 arg "ALL_TORCH_FREE" "" "TORCH_FREE")
  file(GLOB all CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
  set(core "")
  if(arg_ALL_TORCH_FREE)
    set(core ${all})
  endif()
  foreach(f ${arg_TORCH_FREE})
    if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${f})
      message(FATAL_ERROR "src/airalign/${name}/CMakeLists.txt: ${f} does not exist")
    endif()
    list(APPEND core ${CMAKE_CURRENT_SOURCE_DIR}/${f})
  endforeach()
  set(torch ${all})
  foreach(f ${core})
    list(REMOVE_ITEM torch ${f})
  endforeach()
  airalign_pick_variant(torch cv ${AIRALIGN_WITH_OPENCV})
  airalign_pick_variant(torch cuda ${AIRALIGN_HAVE_CUDA})
  if(core)
    add_library(airalign_${name}_core INTERFACE)
    target_sources(airalign_${name}_core INTERFACE ${core})
    set_property(GLOBAL APPEND PROPERTY AIRALIGN_CORE_FOLDERS ${name})
  endif()
  if(torch)
    add_library(airalign_${name}_torch INTERFACE)
    target_sources(airalign_${name}_torch INTERFACE ${torch})
    set_property(GLOBAL APPEND PROPERTY AIRALIGN_TORCH_FOLDERS ${name})
  endif()
endfunction()
# In layer order (docs/architecture.md §1).
foreach(folder common io data pi3 features eval align pipeline)
  add_subdirectory(src/airalign/${folder})
endforeach()
get_property(AIRALIGN_CORE_FOLDERS GLOBAL PROPERTY AIRALIGN_CORE_FOLDERS)
get_property(AIRALIGN_TORCH_FOLDERS GLOBAL PROPERTY AIRALIGN_TORCH_FOLDERS)

# Build switches go through a generated header, not -D flags, so that every target can share one precompiled header.
set(AIRALIGN_HAVE_OPENCV 0)
set(AIRALIGN_HAVE_OPENSSL 0)
set(AIRALIGN_HAVE_LIBZIP 0)
if(AIRALIGN_WITH_OPENCV)
  set(AIRALIGN_HAVE_OPENCV 1)
endif()
if(OpenSSL_FOUND)
  set(AIRALIGN_HAVE_OPENSSL 1)
endif()
if(libzip_FOUND)
  set(AIRALIGN_HAVE_LIBZIP 1)
endif()
configure_file(src/airalign/config.h.in ${CMAKE_BINARY_DIR}/generated/airalign/config.h @ONLY)
# The public API's version header (include/airalign/airalign.h includes it); installed with the public headers.
configure_file(include/airalign/version.h.in ${CMAKE_BINARY_DIR}/generated-public/airalign/version.h @ONLY)

add_library(airalign_core STATIC)
foreach(folder ${AIRALIGN_CORE_FOLDERS})
  target_link_libraries(airalign_core PRIVATE $<BUILD_INTERFACE:airalign_${folder}_core>)
endforeach()
# include/ is the public API (installed); src/ and generated/ are private to this build tree, but every target of
# the tree reaches them through airalign_core.
target_include_directories(airalign_core PUBLIC $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/include>
  $<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/generated-public> $<INSTALL_INTERFACE:include>)
target_include_directories(airalign_core PUBLIC $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/src>
  $<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/generated>)
target_compile_options(airalign_core PRIVATE -Wall -Wextra)
# The public headers are C++17 (std::optional, std::filesystem): a consumer's targets get that standard at least.
target_compile_features(airalign_core PUBLIC cxx_std_17)
# spdlog as Debian builds it (libspdlog.so): its header-only form compiles the whole logger into every TU (~14 s each).
target_link_libraries(airalign_core PUBLIC nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)
if(OpenSSL_FOUND)
  target_link_libraries(airalign_core PUBLIC OpenSSL::Crypto)
endif()
if(libzip_FOUND)
  target_include_directories(airalign_core SYSTEM PRIVATE ${AIRALIGN_LIBZIP_INCLUDE})
  target_link_libraries(airalign_core PUBLIC ${AIRALIGN_LIBZIP_LIB})
endif()

add_library(airalign_lib STATIC)
foreach(folder ${AIRALIGN_TORCH_FOLDERS})
  target_link_libraries(airalign_lib PRIVATE $<BUILD_INTERFACE:airalign_${folder}_torch>)
endforeach()
target_compile_options(airalign_lib PRIVATE -Wall -Wextra)
# The installed package links libtorch as its consumer finds it (cmake/airalignConfig.cmake.in checks it is the
# same one): the build's own list holds absolute library paths (libc10.so) that would add a second libtorch.
target_link_libraries(airalign_lib PUBLIC airalign_core "$<BUILD_INTERFACE:${TORCH_LIBRARIES}>")
if(AIRALIGN_WITH_OPENCV)
  target_include_directories(airalign_lib SYSTEM PRIVATE ${AIRALIGN_OPENCV_INCLUDE})
  target_link_libraries(airalign_lib PUBLIC ${AIRALIGN_OPENCV_LIBS})
endif()

# Precompiled headers (AIRALIGN_PCH): parsing libtorch's headers costs 12-25 s per TU (1.13: ATen 12 s, torch/nn
# 25 s; 2.11 more), far more than most of our code. airalign_core gets the torch-free set, airalign_lib the set with
# libtorch; the executables reuse one with GoogleTest added (the tests), or one with CLI11 added (the CLI and the
# benchmarks; the CLI alone reuses airalign_lib's).
# All targets share compile flags and definitions (build switches live in the generated config.h), as reuse needs.
if(AIRALIGN_PCH)
  set(AIRALIGN_PCH_CORE <algorithm> <array> <atomic> <chrono> <cstdint> <filesystem> <fstream> <functional> <map>
    <memory> <mutex> <optional> <set> <sstream> <string> <thread> <unordered_map> <utility> <vector>
    <nlohmann/json.hpp> <spdlog/spdlog.h> <fmt/format.h>)
  set(AIRALIGN_PCH_TORCH ${AIRALIGN_PCH_CORE} <ATen/ATen.h> <torch/nn/module.h> <torch/nn/pimpl.h>
    <torch/nn/modules/activation.h> <torch/nn/modules/container/modulelist.h> <torch/optim/adamw.h>)
  target_precompile_headers(airalign_core PRIVATE ${AIRALIGN_PCH_CORE})
  target_precompile_headers(airalign_lib PRIVATE ${AIRALIGN_PCH_TORCH})
endif()
function(airalign_use_pch target from)
  if(AIRALIGN_PCH)
    target_precompile_headers(${target} REUSE_FROM ${from})
  endif()
endfunction()

# ---- the CLI: build/airalign (front, no libtorch) and build/airalign-torch (every command) -------------------
# cli/<name>_cmd.cpp files listed here only read files and are linked into both binaries; see cli/app.h.
set(AIRALIGN_FRONT_COMMANDS src/airalign/cli/inspect_cmd.cpp src/airalign/cli/eval_cmd.cpp)
file(GLOB AIRALIGN_CLI_SOURCES CONFIGURE_DEPENDS src/airalign/cli/*.cpp)
list(REMOVE_ITEM AIRALIGN_CLI_SOURCES ${CMAKE_SOURCE_DIR}/src/airalign/cli/main_front.cpp)
add_executable(airalign-torch ${AIRALIGN_CLI_SOURCES})
target_compile_options(airalign-torch PRIVATE -Wall -Wextra)
target_link_libraries(airalign-torch PRIVATE airalign_lib CLI11::CLI11 ${AIRALIGN_TCMALLOC})
# CLI11 in a precompiled header pays off only when the benchmarks reuse it (3 CLI TUs save ~30 s of CLI11 parsing,
# the header costs ~47 s to build); without them the CLI reuses airalign_lib's (the demo's build).
if(AIRALIGN_PCH AND AIRALIGN_BUILD_BENCH)
  target_precompile_headers(airalign-torch PRIVATE ${AIRALIGN_PCH_TORCH} <CLI/CLI.hpp>)
else()
  airalign_use_pch(airalign-torch airalign_lib)
endif()
# The front's objects are a target of their own, so that they compile beside airalign-torch's: a dependency of the
# executable on airalign-torch (`build/airalign` alone is no CLI without its torch half) then only delays its link.
add_library(airalign_front OBJECT src/airalign/cli/main_front.cpp src/airalign/cli/app.cpp ${AIRALIGN_FRONT_COMMANDS})
target_compile_options(airalign_front PRIVATE -Wall -Wextra)
target_link_libraries(airalign_front PRIVATE airalign_core CLI11::CLI11)
airalign_use_pch(airalign_front airalign_core)
add_executable(airalign $<TARGET_OBJECTS:airalign_front>)
target_link_libraries(airalign PRIVATE airalign_core CLI11::CLI11)
add_dependencies(airalign airalign-torch)
set_target_properties(airalign airalign-torch PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# Sanitizer settings for every test (and the CLI runs they spawn): stop at the first report, with a stack; short
# allocation stacks and a smaller quarantine make the allocation-heavy torch tests ~30% faster under ASan;
# tests/sanitizers/lsan.supp lists the leaks of the uninstrumented libraries (libtorch, OpenMP) at exit.
set(AIRALIGN_SANITIZER_ENV "")
if(AIRALIGN_SANITIZE)
  set(AIRALIGN_SANITIZER_ENV
    "ASAN_OPTIONS=detect_leaks=1:strict_string_checks=1:malloc_context_size=6:quarantine_size_mb=64"
    "UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1"
    "LSAN_OPTIONS=suppressions=${CMAKE_SOURCE_DIR}/tests/sanitizers/lsan.supp:print_suppressions=0")
endif()

# ---- tests -------------------------------------------------------------------------------------------------------
if(AIRALIGN_BUILD_TESTS)
  enable_testing()
  set(AIRALIGN_TEST_DATA_DIR ${CMAKE_SOURCE_DIR}/tests/data)
  set(AIRALIGN_CLI_PATH ${CMAKE_BINARY_DIR}/airalign)
  configure_file(tests/test_paths.h.in ${CMAKE_BINARY_DIR}/generated/test_paths.h @ONLY)
  find_package(GTest REQUIRED)
  # The helpers every test binary shares (tests/test_util.*), compiled once.
  add_library(airalign_testlib STATIC tests/test_util.cpp)
  target_include_directories(airalign_testlib PUBLIC tests)
  target_compile_options(airalign_testlib PRIVATE -Wall -Wextra)
  target_link_libraries(airalign_testlib PUBLIC airalign_lib GTest::gtest)
  if(AIRALIGN_PCH)
    target_precompile_headers(airalign_testlib PRIVATE ${AIRALIGN_PCH_TORCH} <gtest/gtest.h>)
  endif()
  # Seconds each suite took on a 2-core AMD EPYC (Debian build), for the order in which ctest -j starts them.
  set(AIRALIGN_TEST_COST_pi3 320)
  set(AIRALIGN_TEST_COST_align 100)
  set(AIRALIGN_TEST_COST_cli 80)
  set(AIRALIGN_TEST_COST_matrix 50)
  set(AIRALIGN_TEST_COST_features 40)
  # One test binary per module (tests/<module>/*.cpp), so a change in one module relinks one binary.
  file(GLOB AIRALIGN_TEST_DIRS LIST_DIRECTORIES true RELATIVE ${CMAKE_SOURCE_DIR}/tests ${CMAKE_SOURCE_DIR}/tests/*)
  foreach(dir ${AIRALIGN_TEST_DIRS})
    file(GLOB test_sources CONFIGURE_DEPENDS tests/${dir}/*_test.cpp)
    if(test_sources)
      add_executable(test_${dir} ${test_sources})
      target_include_directories(test_${dir} PRIVATE tests)
      if(AIRALIGN_WITH_OPENCV)  # tests that encode their own images (JPEG forms, float TIFFs)
        target_include_directories(test_${dir} SYSTEM PRIVATE ${AIRALIGN_OPENCV_INCLUDE})
      endif()
      target_compile_options(test_${dir} PRIVATE -Wall -Wextra)
      target_link_libraries(test_${dir} PRIVATE airalign_testlib GTest::gtest_main ${AIRALIGN_TCMALLOC})
      airalign_use_pch(test_${dir} airalign_testlib)
      add_dependencies(test_${dir} airalign)
      # One CTest test per binary (not per case): suites share expensive set-ups (the demo run, a trained
      # reference run) that a process per case would repeat.
      add_test(NAME ${dir} COMMAND test_${dir} --gtest_color=no)
      # ctest -j runs binaries side by side on few cores: one thread each avoids OpenMP spin-waiting against a
      # descheduled sibling (several times slower for the small test models).
      # The checkpoint-hash cache of the tests' commands is the build tree's, not the user's (common/hash_cache.h).
      set(test_env AIRALIGN_THREADS=1 AIRALIGN_HASH_CACHE=${CMAKE_BINARY_DIR}/test-checkpoint-sha256.json
        ${AIRALIGN_SANITIZER_ENV})
      # Under the sanitizers the full-size bf16 precision test is left out: minutes of libtorch's own kernels on
      # 959M random weights (the longest test of the job), whose numbers both other builds check; the π³ code it
      # runs is the tiny π³'s of the other pi3 tests, which do run instrumented.
      if(AIRALIGN_SANITIZE AND dir STREQUAL "pi3")
        list(APPEND test_env "GTEST_FILTER=-Pi3Precision.*")
      endif()
      set_tests_properties(${dir} PROPERTIES LABELS ${dir} TIMEOUT 1800 ENVIRONMENT "${test_env}")
      # The longest suites start first under ctest -j (a fresh build tree has no timings of its own yet): pi3's
      # full-size precision test alone is about as long as all the others together on 2 cores.
      if(DEFINED AIRALIGN_TEST_COST_${dir})
        set_tests_properties(${dir} PROPERTIES COST ${AIRALIGN_TEST_COST_${dir}})
      endif()
    endif()
  endforeach()
endif()

# ---- fuzz targets: tests/fuzz/fuzz_<name>.cpp with its seed corpus in tests/fuzz/<name>/ ----------------------
if(AIRALIGN_FUZZ)
  file(GLOB AIRALIGN_FUZZ_SOURCES CONFIGURE_DEPENDS tests/fuzz/fuzz_*.cpp)
  foreach(src ${AIRALIGN_FUZZ_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    string(REGEX REPLACE "^fuzz_" "" corpus ${name})
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE airalign_lib)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
    target_compile_options(${name} PRIVATE -Wall -Wextra)  # the flags of the precompiled header it reuses
    airalign_use_pch(${name} airalign_lib)
    set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
    if(AIRALIGN_BUILD_TESTS)
      # CI's bounded run: the seed corpus (read-only) plus a scratch corpus in the build tree for new inputs.
      set(scratch ${CMAKE_BINARY_DIR}/fuzz/corpus/${corpus})
      file(MAKE_DIRECTORY ${scratch})
      set(dict "")
      if(EXISTS ${CMAKE_SOURCE_DIR}/tests/fuzz/${corpus}.dict)
        set(dict -dict=${CMAKE_SOURCE_DIR}/tests/fuzz/${corpus}.dict)
      endif()
      add_test(NAME ${name} COMMAND ${name} -max_total_time=${AIRALIGN_FUZZ_SECONDS} -timeout=10 -rss_limit_mb=2048
        -print_final_stats=1 -artifact_prefix=${CMAKE_BINARY_DIR}/fuzz/ ${dict} ${scratch}
        ${CMAKE_SOURCE_DIR}/tests/fuzz/${corpus})
      set_tests_properties(${name} PROPERTIES LABELS fuzz TIMEOUT 600 ENVIRONMENT "${AIRALIGN_SANITIZER_ENV}")
    endif()
  endforeach()
endif()

# ---- benchmarks ----------------------------------------------------------------------------------------------
if(AIRALIGN_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB AIRALIGN_BENCH_SOURCES CONFIGURE_DEPENDS bench/bench_*.cpp)
  foreach(src ${AIRALIGN_BENCH_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE airalign_lib CLI11::CLI11 ${AIRALIGN_TCMALLOC})
    if(benchmark_FOUND)
      target_link_libraries(${name} PRIVATE benchmark::benchmark)
    endif()
    set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
    airalign_use_pch(${name} airalign-torch)
  endforeach()
endif()

# ---- install: the public headers, both libraries, the CLI and a CMake package (docs/architecture.md §5) ----------
# cmake --install BUILD --prefix PREFIX; a program then finds it with find_package(airalign) (examples/align_pair,
# built against an install by scripts/test-install.sh).
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
set_target_properties(airalign_core PROPERTIES EXPORT_NAME core)
set_target_properties(airalign_lib PROPERTIES EXPORT_NAME airalign)
# A program linking PyTorch's libtorch needs the system's libstdc++ first, as our executables do (see above).
if(Torch_VERSION VERSION_GREATER_EQUAL 2 AND NOT AIRALIGN_SANITIZE)
  target_link_options(airalign_lib INTERFACE "$<INSTALL_INTERFACE:LINKER:--push-state,--no-as-needed,-lstdc++,--pop-state>")
endif()
set(AIRALIGN_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/airalign)
install(TARGETS airalign_core airalign_lib EXPORT airalignTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
# The installed CLI finds its libtorch where the build found it.
set_target_properties(airalign-torch PROPERTIES INSTALL_RPATH_USE_LINK_PATH TRUE)
install(TARGETS airalign airalign-torch RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/airalign DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
install(FILES ${CMAKE_BINARY_DIR}/generated-public/airalign/version.h
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/airalign)
install(EXPORT airalignTargets NAMESPACE airalign:: DESTINATION ${AIRALIGN_CMAKE_DIR})
configure_package_config_file(cmake/airalignConfig.cmake.in ${CMAKE_BINARY_DIR}/airalignConfig.cmake
  INSTALL_DESTINATION ${AIRALIGN_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/airalignConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/airalignConfig.cmake ${CMAKE_BINARY_DIR}/airalignConfigVersion.cmake
  DESTINATION ${AIRALIGN_CMAKE_DIR})

# ---- the Python module (python/; docs/python.md) ---------------------------------------------------------------
if(AIRALIGN_BUILD_PYTHON)
  if(Torch_VERSION VERSION_LESS 2)
    message(FATAL_ERROR "airalign: the Python module needs PyTorch's torch 2.x (found libtorch ${Torch_VERSION} at ${Torch_DIR})")
  endif()
  execute_process(COMMAND ${Python_EXECUTABLE} -m nanobind --cmake_dir OUTPUT_VARIABLE nanobind_ROOT
    OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE airalign_rc)
  if(NOT airalign_rc EQUAL 0)
    message(FATAL_ERROR "airalign: nanobind not found for ${Python_EXECUTABLE} (pip install nanobind)")
  endif()
  # pip builds in a fresh isolated environment each time: forget where the previous build found nanobind.
  unset(nanobind_DIR CACHE)
  find_package(nanobind CONFIG REQUIRED)
  # One translation unit: each one pays for parsing libtorch's and nanobind's headers.
  nanobind_add_module(_airalign NB_STATIC python/src/module.cpp)
  target_compile_definitions(_airalign PRIVATE AIRALIGN_VERSION="${PROJECT_VERSION}")
  target_link_libraries(_airalign PRIVATE airalign_lib)
  install(TARGETS _airalign LIBRARY DESTINATION airalign COMPONENT python)
endif()
