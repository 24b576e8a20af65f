// libFuzzer target: the text-kernel parser (fpsp::parse_kernels), the recording rules, to_text and both executors.
// The checks are in harness/checks.hpp (shared with the replay test).
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "harness/checks.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  reliability::check_kernel_text(std::string_view(reinterpret_cast<const char*>(data), size));
  return 0;
}
