# Host build of the firmware core: unit tests (ASan + UBSan), the frame-parser fuzz test, the
# protocol tool used by the Python tests, and the emulator. The board build is teensy/.
cmake_minimum_required(VERSION 3.16)
project(exoglove_firmware CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

set(WARN -Wall -Wextra -Wpedantic -Wshadow -Werror)
set(SAN -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
set(CORE_SOURCES core/framing.cpp core/control.cpp core/firmware.cpp)

add_library(exo_core STATIC ${CORE_SOURCES})
target_include_directories(exo_core PUBLIC core)
target_compile_options(exo_core PRIVATE ${WARN})

add_library(exo_core_san STATIC ${CORE_SOURCES})
target_include_directories(exo_core_san PUBLIC core)
target_compile_options(exo_core_san PUBLIC ${SAN} PRIVATE ${WARN})
target_link_options(exo_core_san PUBLIC ${SAN})

add_executable(exo_emulator emulator/emulator_main.cpp)
target_link_libraries(exo_emulator PRIVATE exo_core)
target_compile_options(exo_emulator PRIVATE ${WARN})

add_executable(exo_proto_tool tests/proto_tool.cpp)
target_link_libraries(exo_proto_tool PRIVATE exo_core_san)
target_compile_definitions(exo_proto_tool PRIVATE EXO_PROTO_TEXT)

enable_testing()
foreach(t test_framing test_control test_firmware test_fuzz)
  add_executable(${t} tests/${t}.cpp)
  target_link_libraries(${t} PRIVATE exo_core_san)
  target_compile_options(${t} PRIVATE ${WARN})
  target_compile_definitions(${t} PRIVATE EXO_PROTO_TEXT
    EXO_VECTORS="${CMAKE_CURRENT_SOURCE_DIR}/test_vectors.txt")
  add_test(NAME ${t} COMMAND ${t})
endforeach()

# The firmware in the loop with MuJoCo (rig/rig.h): the core and the actuator model as a shared
# library for the simulation (sim/firmware_rig.py, ctypes), linked against the libmujoco that
# the mujoco Python package ships (MUJOCO_DIR: that package's folder, set by firmware/build.py).
if(MUJOCO_DIR)
  file(GLOB MUJOCO_LIB "${MUJOCO_DIR}/libmujoco.so*")
  list(GET MUJOCO_LIB 0 MUJOCO_LIB)
  add_library(exo_rig SHARED rig/rig.cpp ${CORE_SOURCES})
  target_include_directories(exo_rig PRIVATE core "${MUJOCO_DIR}/include")
  target_compile_options(exo_rig PRIVATE ${WARN})
  target_link_libraries(exo_rig PRIVATE "${MUJOCO_LIB}")
  set_target_properties(exo_rig PROPERTIES POSITION_INDEPENDENT_CODE ON
    BUILD_RPATH "${MUJOCO_DIR}" INSTALL_RPATH "${MUJOCO_DIR}")
endif()

# The board entry point, compiled (not linked) against stub Arduino headers: keeps it in step
# with the core's interfaces even though the Teensy toolchain is not available here.
add_library(teensy_main_check OBJECT teensy/src/main.cpp)
target_include_directories(teensy_main_check PRIVATE core tests/arduino_stub)
target_compile_options(teensy_main_check PRIVATE ${WARN})
