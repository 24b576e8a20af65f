# The host side (the PC): data sets and trajectories in and out, evaluation,
# and (issue 5) BIT-VO itself. Each library globs its own sources.
file(GLOB DATASET_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/dataset/*.cpp)
add_library(dataset ${DATASET_SOURCES})
target_include_directories(dataset PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dataset PUBLIC bitvio_options Eigen3::Eigen PRIVATE ${OpenCV_LIBS})
target_include_directories(dataset PRIVATE ${OpenCV_INCLUDE_DIRS})

file(GLOB EVAL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/eval/*.cpp)
add_library(eval ${EVAL_SOURCES})
target_include_directories(eval PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(eval PUBLIC bitvio_options Eigen3::Eigen)

# The sequence simulator (issue 4): rendering, trajectories, IMU synthesis.
file(GLOB SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/sim/*.cpp)
if(SIM_SOURCES)
  add_library(sim ${SIM_SOURCES})
  target_include_directories(sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(sim PUBLIC bitvio_options Eigen3::Eigen dataset eval PRIVATE OpenMP::OpenMP_CXX ${OpenCV_LIBS})
  target_include_directories(sim PRIVATE ${OpenCV_INCLUDE_DIRS})
  # The renderer's vector path must round as its scalar loop does (render.hpp).
  set_source_files_properties(src/sim/render.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
endif()

# BIT-VO (issue 5): descriptors, matching, initialisation, tracking, mapping.
# It sees the sensor only through the readout types (kernels/include/readout/),
# never the emulator.
file(GLOB BITVO_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/bitvo/*.cpp)
if(BITVO_SOURCES)
  add_library(bitvo ${BITVO_SOURCES})
  target_include_directories(bitvo PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_include_directories(bitvo PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(bitvo PUBLIC bitvio_options Eigen3::Eigen readout dataset Ceres::ceres
                        PRIVATE opencv_core opencv_calib3d)
endif()
