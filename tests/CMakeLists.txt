find_package(Catch2 REQUIRED)
include(Catch)

add_library(test_main STATIC test_main.cpp)
target_link_libraries(test_main PUBLIC Catch2::Catch2 bitvio_options)

# One executable per module's tests; add files here.
add_executable(test_fpsp
  test_isa.cpp
  test_macros.cpp
  test_controller.cpp
  test_text.cpp
  test_validation.cpp
  test_noise.cpp)
target_link_libraries(test_fpsp PRIVATE fpsp test_main)
target_compile_definitions(test_fpsp PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(test_fpsp)

# Timing model and profiles.
add_executable(test_timing test_timing.cpp)
target_link_libraries(test_timing PRIVATE fpsp test_main)
catch_discover_tests(test_timing)

# End-to-end tests of the fpsp command (tests/cli/, docs/cli.md).
add_executable(fpsp_cli_check cli/cli_check.cpp)
target_link_libraries(fpsp_cli_check PRIVATE bitvio_options)
foreach(section profile run errors)
  add_test(NAME cli_${section}
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_fpsp_cli.sh $<TARGET_FILE:fpsp_cli>
                   $<TARGET_FILE:fpsp_cli_check> ${PROJECT_SOURCE_DIR} ${section})
endforeach()
add_test(NAME cli_isa_doc
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/check_isa_doc.sh $<TARGET_FILE:fpsp_cli>
                 ${PROJECT_SOURCE_DIR}/docs/isa.md)
add_test(NAME cli_demo COMMAND $<TARGET_FILE:fpsp_cli> demo)
set_tests_properties(cli_demo PROPERTIES PASS_REGULAR_EXPRESSION "fast_bright.*edges")

# SCAMP-5d SDK compatibility layer: SDK-style kernel source (sdk_program.*).
add_executable(test_sdk
  test_sdk.cpp
  sdk_program.cpp)
target_link_libraries(test_sdk PRIVATE scamp5_sdk test_main)
catch_discover_tests(test_sdk)

# The wavefront executor against in-order execution and the scalar reference;
# where()'s loops on each instruction set (fpsp/src/exec_analog.hpp, private).
add_executable(test_executor test_executor.cpp)
target_link_libraries(test_executor PRIVATE fpsp test_main)
target_include_directories(test_executor PRIVATE ${PROJECT_SOURCE_DIR}/fpsp/src)
catch_discover_tests(test_executor)

# The BIT-VO front end against OpenCV on real frames.
add_executable(test_kernels_bitvo test_kernels_bitvo.cpp)
target_link_libraries(test_kernels_bitvo PRIVATE kernels test_main ${OpenCV_LIBS})
target_compile_definitions(test_kernels_bitvo PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(test_kernels_bitvo)

# fpsp profile --trace / --frontend and fpsp run --sequence (tests/cli/test_fpsp_sequence.sh,
# docs/cli.md); seq_check writes synthetic frames and reads the outputs back with OpenCV.
add_executable(fpsp_seq_check cli/seq_check.cpp)
target_include_directories(fpsp_seq_check PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(fpsp_seq_check PRIVATE bitvio_options ${OpenCV_LIBS})
foreach(section trace frontend sequence euroc sequence_errors real_data)
  add_test(NAME cli_${section}
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_fpsp_sequence.sh $<TARGET_FILE:fpsp_cli>
                   $<TARGET_FILE:fpsp_cli_check> $<TARGET_FILE:fpsp_seq_check> ${PROJECT_SOURCE_DIR} ${section})
endforeach()

# The kernel library (kernels/include/kernels/library.hpp) against OpenCV and
# scalar expectations; text twins (kernels/text/) against the C++ forms.
add_executable(test_kernels_library test_kernels_library.cpp)
target_link_libraries(test_kernels_library PRIVATE kernels test_main ${OpenCV_LIBS})
target_include_directories(test_kernels_library PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(test_kernels_library PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(test_kernels_library)

# Trajectory evaluation (evo's published figure on ../shared/data/ate).
add_executable(test_eval test_eval.cpp)
target_link_libraries(test_eval PRIVATE eval test_main)
target_compile_definitions(test_eval PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(test_eval)

# EuRoC reading, the camera model and the fitting to the sensor (host/include/dataset/,
# docs/datasets.md), on ../shared/data/euroc and on synthetic bad input.
add_executable(test_dataset test_dataset.cpp)
# opencv_calib3d (projectPoints) is the independent check of the camera model.
target_link_libraries(test_dataset PRIVATE dataset fpsp test_main ${OpenCV_LIBS} opencv_calib3d)
target_include_directories(test_dataset PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(test_dataset PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(test_dataset)

# bitvio eval end to end (tests/cli/test_bitvio_eval.sh).
add_test(NAME cli_bitvio_eval
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_bitvio_eval.sh $<TARGET_FILE:bitvio_cli>
                 $<TARGET_FILE:fpsp_cli_check> ${PROJECT_SOURCE_DIR})

# The sequence simulator (host/include/sim/, docs/simulator.md): trajectories, IMU, renderer.
add_executable(test_sim test_sim.cpp test_sim_spline.cpp test_sim_suite.cpp)
target_link_libraries(test_sim PRIVATE sim test_main ${OpenCV_LIBS})
target_include_directories(test_sim PRIVATE ${OpenCV_INCLUDE_DIRS})
catch_discover_tests(test_sim)

# The simulator's EuRoC folder read back by the EuRoC reader.
add_executable(test_simulate test_simulate.cpp)
target_link_libraries(test_simulate PRIVATE sim dataset test_main)
target_compile_definitions(test_simulate PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(test_simulate)

# BIT-VO on the host (host/include/bitvo/, docs/bitvo.md): one executable for
# every tests/test_bitvo_*.cpp, on synthetic SensorFrames and geometry.
file(GLOB BITVO_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_bitvo_*.cpp)
if(BITVO_TEST_SOURCES AND TARGET bitvo)
  add_executable(test_bitvo ${BITVO_TEST_SOURCES})
  target_link_libraries(test_bitvo PRIVATE bitvo sim eval test_main opencv_core opencv_calib3d opencv_imgproc opencv_features2d)
  target_include_directories(test_bitvo PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_compile_definitions(test_bitvo PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  catch_discover_tests(test_bitvo)
endif()

# BIT-VO through the emulated front end on the simulator's suite (tools/pipeline/).
add_executable(test_pipeline_vo test_pipeline_vo.cpp)
target_link_libraries(test_pipeline_vo PRIVATE bitvio_pipeline test_main)
catch_discover_tests(test_pipeline_vo)
# BIT-VIO end to end: front end, BIT-VO and the iterated EKF (tools/pipeline/vio_run.hpp).
add_executable(test_pipeline_stages test_pipeline_stages.cpp)
target_link_libraries(test_pipeline_stages PRIVATE bitvio_pipeline test_main)
catch_discover_tests(test_pipeline_stages)

add_executable(test_pipeline_vio test_pipeline_vio.cpp test_pipeline_faults.cpp)
target_link_libraries(test_pipeline_vio PRIVATE bitvio_pipeline test_main)
catch_discover_tests(test_pipeline_vio)
add_test(NAME cli_bitvio_vo
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_bitvio_vo.sh $<TARGET_FILE:bitvio_cli>
                 $<TARGET_FILE:fpsp_cli_check> ${PROJECT_SOURCE_DIR})
# bitvio run end to end (tests/cli/test_bitvio_run.sh).
add_test(NAME cli_bitvio_run
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_bitvio_run.sh $<TARGET_FILE:bitvio_cli>
                 $<TARGET_FILE:fpsp_cli_check> ${PROJECT_SOURCE_DIR})
# Bit-identical bitvio run outputs, twice and across OMP_NUM_THREADS 1 and 2 (issue 7).
add_test(NAME cli_determinism
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_determinism.sh $<TARGET_FILE:bitvio_cli>)

# The iterated EKF (fusion/, docs/fusion.md): every tests/test_fusion_*.cpp.
file(GLOB FUSION_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_fusion_*.cpp)
if(FUSION_TEST_SOURCES AND TARGET fusion)
  add_executable(test_fusion ${FUSION_TEST_SOURCES})
  target_link_libraries(test_fusion PRIVATE fusion sim test_main)
  target_compile_definitions(test_fusion PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  catch_discover_tests(test_fusion)
endif()
# The issues' accuracy targets on the A..H suite, as make demo runs it
# (tests/cli/test_bitvio_suite.sh, docs/results.md).
add_test(NAME cli_bitvio_suite
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_bitvio_suite.sh $<TARGET_FILE:bitvio_cli>
                 $<TARGET_FILE:fpsp_cli_check>)
# bitvio run's fault injection end to end (tests/cli/test_bitvio_faults.sh, docs/reliability.md).
add_test(NAME cli_bitvio_faults
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_bitvio_faults.sh $<TARGET_FILE:bitvio_cli>
                 $<TARGET_FILE:fpsp_cli_check> ${PROJECT_SOURCE_DIR})
# The fuzz corpora and past findings (fuzz/corpus/, fuzz/regressions/) through the
# fuzz targets' checks (fuzz/harness/checks.hpp), and each finding's clear error
# (docs/fuzzing.md).
add_executable(test_reliability_inputs test_reliability_inputs.cpp)
target_link_libraries(test_reliability_inputs PRIVATE fpsp dataset eval test_main)
target_include_directories(test_reliability_inputs PRIVATE ${PROJECT_SOURCE_DIR}/fuzz)
target_compile_definitions(test_reliability_inputs PRIVATE BITVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(test_reliability_inputs)
# The bad-input catalogue (tests/cli/test_bad_inputs.sh, docs/reliability.md).
add_test(NAME cli_bad_inputs
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_bad_inputs.sh $<TARGET_FILE:fpsp_cli> $<TARGET_FILE:bitvio_cli>
                 $<TARGET_FILE:fpsp_cli_check> ${PROJECT_SOURCE_DIR})
# Memory stays flat over a 60-s run (tests/cli/test_long_run.sh, docs/reliability.md "Long runs").
add_test(NAME cli_long_run COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_long_run.sh $<TARGET_FILE:bitvio_cli>)
