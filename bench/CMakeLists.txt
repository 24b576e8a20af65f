find_package(benchmark REQUIRED)
add_executable(fpsp_bench fpsp_bench.cpp ${PROJECT_SOURCE_DIR}/fpsp/src/exec_analog.cpp)
target_include_directories(fpsp_bench PRIVATE ${PROJECT_SOURCE_DIR}/fpsp/src)
target_link_libraries(fpsp_bench PRIVATE fpsp kernels benchmark::benchmark)

add_executable(bitvio_bench bitvio_bench.cpp)
target_link_libraries(bitvio_bench PRIVATE bitvo sim kernels fusion bitvio_pipeline benchmark::benchmark)
