// Hot loops of the executor (analog transfers, where, the digital OR),
// compiled for several instruction sets and picked at load time (GCC
// target_clones or a CPU check), so that a default build runs at the speed
// the machine allows.
//
// All planes are padded: a zero row above and below, kPadLeft zeros left of
// each row and at least one right of it; the stride is a multiple of 16
// floats and planes start on 64-byte boundaries, so every row starts on one
// and the stores of these loops never split a cache line. Source pointers
// are already offset for neighbour reads.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fpsp::detail {

inline constexpr int kPadLeft = 16;
inline constexpr int kRowAlign = 16;  // floats
inline long row_base(int r, int stride) { return static_cast<long>(r + 1) * stride + kPadLeft; }

// dst[i] := clamp(k * sum_j src[j]) over rows [r_begin, r_end), written to
// up to three destinations.
void bus_rows(float* const* dst, int ndst, const float* const* src, int nsrc, int r_begin, int r_end, int cols,
              int stride, float k, float lo, float hi);

// Two transfers in one pass, the second reading the first's result at the
// same PE:  t := clamp(k1 * sum s1);  y := clamp(k2 * (t + sum s2)).
// `t_dst` may be null when nothing reads t before it is overwritten. With
// `y_read_ahead`, s1 reads y_dst at the same PE or ahead in scan order (east,
// or the row below).
void bus_pair_rows(float* t_dst, const float* const* s1, int n1, float k1, float* y_dst, const float* const* s2,
                   int n2, float k2, bool y_read_ahead, int r_begin, int r_end, int cols, int stride, float lo,
                   float hi);

// out := k * sum_j src[j][c] for one row, unsaturated (the noisy path adds
// the transfer error before saturating).
void scaled_sum_row(float* out, const float* const* src, int nsrc, int cols, float k);

// where() for `rows` rows of n PEs: row r of the sources starts at
// src[j] + r * stride, its bits at out + r * words; bit c of a row's word
// c / 64 := sum_j src[j][c] > 0.
void where_rows(const float* const* src, int nsrc, int rows, int n, long stride, uint64_t* out, int words);

// The instruction sets of where()'s hand-written loops (the other loops use
// target_clones). where_rows runs the best the CPU has; tests run each one.
enum class Isa { Baseline, Avx2, Avx512 };
bool cpu_has(Isa isa);
void where_rows(const float* const* src, int nsrc, int rows, int n, long stride, uint64_t* out, int words, Isa isa);

// Digital planes (bit-packed, 64 PEs a word): out[i] := OR_j s[j][i], or its
// complement with `invert`, over n words. out may be one of the sources.
void or_words(uint64_t* out, const uint64_t* const* s, int nsrc, std::size_t n, bool invert);

// One row of n PEs from bits to lane masks: out[c] := -(bit c of words), so
// 0 or all ones (the analog executor's FLAG mask).
void expand_bits(const uint64_t* words, int n, int32_t* out);

// The float floor of the benchmark, compiled with the same clones: c := a + b.
void add_floor(float* c, const float* a, const float* b, int n);

}  // namespace fpsp::detail
