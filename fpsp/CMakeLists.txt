add_library(fpsp
  src/isa.cpp
  src/program.cpp
  src/kernel.cpp
  src/text.cpp
  src/device.cpp
  src/exec_analog.cpp
  src/noise.cpp
  src/timing.cpp
  src/image.cpp)
target_include_directories(fpsp PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fpsp PUBLIC bitvio_options PRIVATE OpenMP::OpenMP_CXX ${OpenCV_LIBS})
target_include_directories(fpsp PRIVATE ${OpenCV_INCLUDE_DIRS})

# SCAMP-5d SDK compatibility layer: `#include "scamp5.hpp"` for SDK kernel
# source (docs/sdk.md). The only library of the project with global state.
add_library(scamp5_sdk
  src/sdk/scamp5_sdk.cpp)
target_include_directories(scamp5_sdk PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include/scamp5)
target_link_libraries(scamp5_sdk PUBLIC fpsp bitvio_options)

# In the sanitizer build (make sanitize) the array's row loops are compiled
# as in the normal build and not instrumented: GCC vectorises no loop under
# -fsanitize, and these scalar, checked loops were 71 % of a sanitized
# pipeline test (a sanitized `bitvio run C --duration 2`: 45 s of CPU, 13 s
# without). Their memory accesses stay checked by the kernel_text fuzz
# target, whose clang build instruments this file and runs random programs
# through both executors (docs/fuzzing.md).
if(BITVIO_SANITIZE)
  set_source_files_properties(src/exec_analog.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-sanitize=all")
endif()
