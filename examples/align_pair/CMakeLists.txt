# A program outside airalign's build that uses its installed package:
#   cmake -S examples/align_pair -B build-example -DCMAKE_PREFIX_PATH=<airalign's install prefix>
#   cmake --build build-example
cmake_minimum_required(VERSION 3.18)
project(align_pair LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(airalign 0.1 REQUIRED)
add_executable(align_pair main.cpp)
target_link_libraries(align_pair PRIVATE airalign::airalign)
