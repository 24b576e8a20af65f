// std::source_location for clang 14 on libstdc++ 12 (Debian 12's clang):
// libstdc++ only defines it when the compiler has __builtin_source_location,
// which arrived in clang 15. The fuzz build force-includes this header
// (fuzz/CMakeLists.txt) so that fpsp/kernel.hpp compiles; it is the same
// shape as the standard class, built on the older __builtin_FILE family
// (constexpr, not consteval: clang 14 rejects consteval in default arguments).
// Nothing is defined when the library already provides the class.
#pragma once

#include <source_location>

#if !defined(__cpp_lib_source_location)
#include <cstdint>

namespace std {
struct source_location {
  static constexpr source_location current(const char* file = __builtin_FILE(), const char* function = __builtin_FUNCTION(),
                                           uint_least32_t line = __builtin_LINE(),
                                           uint_least32_t column = __builtin_COLUMN()) noexcept {
    source_location l;
    l.file_ = file;
    l.function_ = function;
    l.line_ = line;
    l.column_ = column;
    return l;
  }
  constexpr source_location() noexcept = default;
  constexpr const char* file_name() const noexcept { return file_; }
  constexpr const char* function_name() const noexcept { return function_; }
  constexpr uint_least32_t line() const noexcept { return line_; }
  constexpr uint_least32_t column() const noexcept { return column_; }

 private:
  const char* file_ = "";
  const char* function_ = "";
  uint_least32_t line_ = 0;
  uint_least32_t column_ = 0;
};
}  // namespace std
#endif
