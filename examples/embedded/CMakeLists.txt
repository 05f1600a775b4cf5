# The host example (main.c) built with CMake through the generated CMakeLists.txt:
#
#   maglevctl codegen design.h5 --target c -o generated
#   cmake -S . -B build-cmake && cmake --build build-cmake && ./build-cmake/maglev_example
#
# MAGLEVCTL_GENERATED is the codegen output directory (default: ./generated).
cmake_minimum_required(VERSION 3.13)
project(maglev_example LANGUAGES C)

set(MAGLEVCTL_GENERATED "${CMAKE_CURRENT_SOURCE_DIR}/generated" CACHE PATH "maglevctl codegen --target c output")
# The library target triple_maglev: the headers' directory on the include path, C99.
add_subdirectory("${MAGLEVCTL_GENERATED}" triple_maglev)

add_executable(maglev_example main.c)
target_link_libraries(maglev_example PRIVATE triple_maglev)
# The library requires at least C99; this program asks for exactly C99 without GNU extensions.
set_target_properties(maglev_example PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(maglev_example PRIVATE -Wall -Wextra -Werror -pedantic -O2)
