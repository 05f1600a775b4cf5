# The Cortex-M4F program of the QEMU replay built with CMake, the generated
# controllers taken through their CMakeLists.txt (add_subdirectory): what
# `make qemu BUILD_SYSTEM=cmake` runs instead of the Makefile's own compile
# and link rules.  Same flags, the same objects and the same program:
#
#   cmake -S . -B BUILD/cmake -DCMAKE_TOOLCHAIN_FILE=arm-none-eabi.cmake \
#         -DMAGLEVCTL_GENERATED=GEN -DQEMU_BUILD=BUILD && cmake --build BUILD/cmake
#
# GEN is maglevctl codegen's output, BUILD the Makefile's build directory
# (check.py prepare wrote units.mk, units.h and record.h there); each unit's
# object and stack-usage file and program.elf/.map are copied into BUILD, where
# check.py and resources.py read them.
cmake_minimum_required(VERSION 3.13)
project(maglev_cortex_m LANGUAGES C)

set(MAGLEVCTL_GENERATED "" CACHE PATH "maglevctl codegen --target c output directory")
set(QEMU_BUILD "" CACHE PATH "the Makefile's build directory (units.mk, units.h, record.h)")
if(NOT MAGLEVCTL_GENERATED OR NOT QEMU_BUILD)
  message(FATAL_ERROR "set MAGLEVCTL_GENERATED and QEMU_BUILD")
endif()

# The units check.py prepare chose: PREFIX := <plant>, LOCAL_UNITS := name:form:actuator ...
file(STRINGS "${QEMU_BUILD}/units.mk" units_mk)
foreach(line IN LISTS units_mk)
  if(line MATCHES "^PREFIX := (.*)$")
    set(PREFIX "${CMAKE_MATCH_1}")
  elseif(line MATCHES "^LOCAL_UNITS := (.*)$")
    string(REPLACE " " ";" LOCAL_UNITS "${CMAKE_MATCH_1}")
  endif()
endforeach()

# The generated library: target ${PREFIX} (include directory, C99).
add_subdirectory("${MAGLEVCTL_GENERATED}" generated)

set(WARN -Wall -Wextra -Werror -pedantic -Wdouble-promotion -Wfloat-conversion)
set(COMMON_OPTIONS ${WARN} -O2 -ffunction-sections -fdata-sections -fstack-usage)

function(unit name source)
  add_library(${name} OBJECT "${CMAKE_CURRENT_SOURCE_DIR}/${source}")
  target_link_libraries(${name} PRIVATE ${PREFIX})
  set_target_properties(${name} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_compile_options(${name} PRIVATE ${COMMON_OPTIONS})
  target_include_directories(${name} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}" "${QEMU_BUILD}")
  target_compile_definitions(${name} PRIVATE PREFIX=${PREFIX} ${ARGN})
endfunction()

set(unit_names)
foreach(u IN LISTS LOCAL_UNITS)
  string(REPLACE ":" ";" parts "${u}")
  list(GET parts 0 name)
  list(GET parts 1 form)
  list(GET parts 2 act)
  unit(${name} unit_local.c UNIT=${name} FORM=${form} ACT=${act})
  list(APPEND unit_names ${name})
endforeach()
unit(ctl_remote unit_remote.c UNIT=ctl_remote)
list(APPEND unit_names ctl_remote)
unit(ctl_runtime unit_runtime.c UNIT=ctl_runtime)
list(APPEND unit_names ctl_runtime)
unit(main_obj main.c)
unit(startup_obj startup.c)

# In the Makefile's link order (startup, main, the units), so that both builds lay out the same program.
set(objects)
set(link_order startup_obj main_obj ${unit_names})
foreach(name IN LISTS link_order)
  list(APPEND objects $<TARGET_OBJECTS:${name}>)
endforeach()
add_executable(program ${objects})
set_target_properties(program PROPERTIES SUFFIX ".elf" LINKER_LANGUAGE C)
target_link_options(program PRIVATE -nostdlib -nostartfiles -Wl,--gc-sections
                    -T "${CMAKE_CURRENT_SOURCE_DIR}/link.ld" "-Wl,-Map=${QEMU_BUILD}/program.map")
target_link_libraries(program PRIVATE c gcc)
set_target_properties(program PROPERTIES LINK_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/link.ld")

# The objects and stack-usage files where the Makefile build leaves them (BUILD/<unit>.o, .su).
foreach(name IN LISTS unit_names)
  add_custom_command(TARGET program POST_BUILD
    COMMAND "${CMAKE_COMMAND}" -E copy "$<TARGET_OBJECTS:${name}>" "${QEMU_BUILD}/${name}.o"
    COMMAND "${CMAKE_COMMAND}" -DOBJ="$<TARGET_OBJECTS:${name}>" -DOUT="${QEMU_BUILD}/${name}.su"
            -P "${CMAKE_CURRENT_SOURCE_DIR}/copy_su.cmake")
endforeach()
add_custom_command(TARGET program POST_BUILD
  COMMAND "${CMAKE_COMMAND}" -E copy "$<TARGET_FILE:program>" "${QEMU_BUILD}/program.elf")
