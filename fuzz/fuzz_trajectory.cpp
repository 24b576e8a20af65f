// libFuzzer target: the trajectory reader (TUM, EuRoC CSV, KITTI; strict, lenient, duplicate stamps).
// The checks are in harness/checks.hpp (shared with the replay test).
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "harness/checks.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  reliability::check_trajectory(std::string_view(reinterpret_cast<const char*>(data), size));
  return 0;
}
