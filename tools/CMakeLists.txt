add_executable(fpsp_cli fpsp/main.cpp)
set_target_properties(fpsp_cli PROPERTIES OUTPUT_NAME fpsp)
target_include_directories(fpsp_cli PRIVATE ${OpenCV_INCLUDE_DIRS} ${CMAKE_CURRENT_SOURCE_DIR})
# kernels: the BIT-VO front end (kernels/include/kernels/front_end.hpp) for
# `fpsp run --sequence` and `fpsp profile --frontend`.
target_link_libraries(fpsp_cli PRIVATE fpsp kernels CLI11::CLI11 ${OpenCV_LIBS})

add_executable(bitvio_cli bitvio/main.cpp bitvio/run.cpp)
set_target_properties(bitvio_cli PROPERTIES OUTPUT_NAME bitvio)
target_include_directories(bitvio_cli PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/fpsp ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(bitvio_cli PRIVATE eval sim bitvio_pipeline CLI11::CLI11)

# The focal plane wired to BIT-VO (and, later, to the filter): used by the
# bitvio command and by the end-to-end tests. Host libraries never see the
# emulator; this is the one place that joins them.
add_library(bitvio_pipeline pipeline/src/source.cpp pipeline/src/stages.cpp pipeline/src/vo_run.cpp pipeline/src/vio_run.cpp)
target_include_directories(bitvio_pipeline PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/pipeline/include)
find_package(Threads REQUIRED)
target_link_libraries(bitvio_pipeline PUBLIC bitvo fusion kernels sim eval dataset bitvio_options PRIVATE Threads::Threads)
