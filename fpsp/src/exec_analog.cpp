#include "exec_analog.hpp"

#include <algorithm>
#include <cstring>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace fpsp::detail {

namespace {
inline float clampf(float v, float lo, float hi) { return std::min(hi, std::max(lo, v)); }

// Sum of N source rows at column c (N known at compile time, so the loops
// that call it vectorise).
template <int N>
[[gnu::always_inline]] inline float sum_at(const float* const* s, long c) {
  float acc = 0.0f;
  if constexpr (N > 0) acc = s[0][c];
  if constexpr (N > 1) acc += s[1][c];
  if constexpr (N > 2) acc += s[2][c];
  if constexpr (N > 3) acc += s[3][c];
  return acc;
}

// acc + s[0][c] + s[1][c] + ..., added left to right: a fused pair must sum
// P first and then the other sources one by one, as the in-order ICW does
// ((P + s0) + s1, not P + (s0 + s1), which rounds differently). Kept apart
// from sum_at: sum_at built on it compiles the bus loops differently (GCC 12
// -O3), and a benchmark this noisy could not show that the change was free.
template <int N>
[[gnu::always_inline]] inline float sum_onto(float acc, const float* const* s, long c) {
  if constexpr (N > 0) acc += s[0][c];
  if constexpr (N > 1) acc += s[1][c];
  if constexpr (N > 2) acc += s[2][c];
  return acc;
}

template <int N>
[[gnu::always_inline]] inline void one_row(float* __restrict d, const float* const* s, int cols, float k, float lo,
                                           float hi) {
  for (int c = 0; c < cols; ++c) d[c] = clampf(k * sum_at<N>(s, c), lo, hi);
}

// y may be read by s1 at this PE or ahead of it (same row further east, or
// the row below): each block of kBlock PEs is copied in before anything is
// stored, so those reads see the old y, as in-order execution does. Without
// such reads the plain loop runs (restrict pointers, vectorised).
constexpr int kBlock = 16;
template <int N1, int N2, bool StoreT>
[[gnu::always_inline]] inline void pair_row_blocked(float* t, const float* const* s1, float k1, float* y,
                                                    const float* const* s2, float k2, int cols, float lo,
                                                    float hi) {
  int c = 0;
  for (; c + kBlock <= cols; c += kBlock) {
    float in1[4][kBlock], in2[3][kBlock], tv[kBlock], yv[kBlock];
    for (int j = 0; j < N1; ++j) std::memcpy(in1[j], s1[j] + c, sizeof(tv));
    for (int j = 0; j < N2; ++j) std::memcpy(in2[j], s2[j] + c, sizeof(tv));
    for (int i = 0; i < kBlock; ++i) {
      float a = 0.0f;
      for (int j = 0; j < N1; ++j) a += in1[j][i];
      tv[i] = clampf(k1 * a, lo, hi);
    }
    for (int i = 0; i < kBlock; ++i) {
      float b = tv[i];
      for (int j = 0; j < N2; ++j) b += in2[j][i];
      yv[i] = clampf(k2 * b, lo, hi);
    }
    if constexpr (StoreT) std::memcpy(t + c, tv, sizeof(tv));
    std::memcpy(y + c, yv, sizeof(yv));
  }
  for (; c < cols; ++c) {
    const float tv = clampf(k1 * sum_at<N1>(s1, c), lo, hi);
    const float yv = clampf(k2 * sum_onto<N2>(tv, s2, c), lo, hi);
    if constexpr (StoreT) t[c] = tv;
    y[c] = yv;
  }
}

template <int N1, int N2, bool StoreT>
[[gnu::always_inline]] inline void pair_row(float* __restrict t, const float* const* s1, float k1,
                                            float* __restrict y, const float* const* s2, float k2, int cols,
                                            float lo, float hi) {
  for (int c = 0; c < cols; ++c) {
    const float tv = clampf(k1 * sum_at<N1>(s1, c), lo, hi);
    if constexpr (StoreT) t[c] = tv;
    y[c] = clampf(k2 * sum_onto<N2>(tv, s2, c), lo, hi);
  }
}

template <int N1, int N2>
[[gnu::always_inline]] inline void pair_rows(float* t_dst, const float* const* s1, float k1, float* y_dst,
                                             const float* const* s2, float k2, bool y_read_ahead, int r_begin,
                                             int r_end, int cols, int stride, float lo, float hi) {
  for (int r = r_begin; r < r_end; ++r) {
    const long base = row_base(r, stride);
    const float* a[4];
    const float* b[3];
    for (int j = 0; j < N1; ++j) a[j] = s1[j] + base;
    for (int j = 0; j < N2; ++j) b[j] = s2[j] + base;
    float* t = t_dst ? t_dst + base : nullptr;
    float* y = y_dst + base;
    if (y_read_ahead) {
      if (t) pair_row_blocked<N1, N2, true>(t, a, k1, y, b, k2, cols, lo, hi);
      else pair_row_blocked<N1, N2, false>(nullptr, a, k1, y, b, k2, cols, lo, hi);
    } else {
      if (t) pair_row<N1, N2, true>(t, a, k1, y, b, k2, cols, lo, hi);
      else pair_row<N1, N2, false>(nullptr, a, k1, y, b, k2, cols, lo, hi);
    }
  }
}
}  // namespace

// Not under ThreadSanitizer: the clones' ifunc resolvers run before its
// runtime is up, and instrumented they crash at load time.
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && !defined(__SANITIZE_THREAD__)
#define FPSP_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define FPSP_CLONES
#endif

FPSP_CLONES
void bus_rows(float* const* dst, int ndst, const float* const* src, int nsrc, int r_begin, int r_end, int cols,
              int stride, float k, float lo, float hi) {
  for (int r = r_begin; r < r_end; ++r) {
    const long base = row_base(r, stride);
    const float* s[4];
    for (int j = 0; j < nsrc; ++j) s[j] = src[j] + base;
    float* __restrict d0 = dst[0] + base;
    if (ndst == 1) {
      switch (nsrc) {
        case 0: one_row<0>(d0, s, cols, k, lo, hi); break;
        case 1: one_row<1>(d0, s, cols, k, lo, hi); break;
        case 2: one_row<2>(d0, s, cols, k, lo, hi); break;
        case 3: one_row<3>(d0, s, cols, k, lo, hi); break;
        default: one_row<4>(d0, s, cols, k, lo, hi); break;
      }
      continue;
    }
    // Two or three destinations (bus2, bus3): compute once, store to each.
    float* __restrict d1 = dst[1] + base;
    float* __restrict d2 = ndst > 2 ? dst[2] + base : nullptr;
    for (int c = 0; c < cols; ++c) {
      float acc = 0.0f;
      if (nsrc > 0) acc += s[0][c];
      if (nsrc > 1) acc += s[1][c];
      const float v = clampf(k * acc, lo, hi);
      d0[c] = v;
      d1[c] = v;
      if (d2) d2[c] = v;
    }
  }
}

FPSP_CLONES
void bus_pair_rows(float* t_dst, const float* const* s1, int n1, float k1, float* y_dst, const float* const* s2,
                   int n2, float k2, bool y_read_ahead, int r_begin, int r_end, int cols, int stride, float lo,
                   float hi) {
#define FPSP_PAIR(A, B)                                                                                       \
  case (A) * 4 + (B):                                                                                         \
    pair_rows<A, B>(t_dst, s1, k1, y_dst, s2, k2, y_read_ahead, r_begin, r_end, cols, stride, lo, hi); \
    break;
  switch (n1 * 4 + n2) {
    FPSP_PAIR(0, 0) FPSP_PAIR(0, 1) FPSP_PAIR(0, 2) FPSP_PAIR(0, 3)
    FPSP_PAIR(1, 0) FPSP_PAIR(1, 1) FPSP_PAIR(1, 2) FPSP_PAIR(1, 3)
    FPSP_PAIR(2, 0) FPSP_PAIR(2, 1) FPSP_PAIR(2, 2) FPSP_PAIR(2, 3)
    FPSP_PAIR(3, 0) FPSP_PAIR(3, 1) FPSP_PAIR(3, 2) FPSP_PAIR(3, 3)
    FPSP_PAIR(4, 0) FPSP_PAIR(4, 1) FPSP_PAIR(4, 2) FPSP_PAIR(4, 3)
    default: break;
  }
#undef FPSP_PAIR
}

FPSP_CLONES
void scaled_sum_row(float* out, const float* const* src, int nsrc, int cols, float k) {
  float* __restrict o = out;
  switch (nsrc) {
    case 0: for (int c = 0; c < cols; ++c) o[c] = 0.0f; break;
    case 1: for (int c = 0; c < cols; ++c) o[c] = k * sum_at<1>(src, c); break;
    case 2: for (int c = 0; c < cols; ++c) o[c] = k * sum_at<2>(src, c); break;
    case 3: for (int c = 0; c < cols; ++c) o[c] = k * sum_at<3>(src, c); break;
    default: for (int c = 0; c < cols; ++c) o[c] = k * sum_at<4>(src, c); break;
  }
}

// where() for rows of PEs: bit c of out[c / 64] := src[0][c] + ... > 0. The sum
// stays in registers, added in the same order as the scalar loop, so the
// result is the same to the bit. Compilers do not turn a compare-and-shift
// loop into movemask, so the vector paths are written with intrinsics and
// chosen at run time; SSE2 is part of every x86-64.
template <int N>
[[gnu::always_inline]] inline uint64_t where_tail(const float* const* src, int c0, int i, int m, uint64_t word) {
  for (; i < m; ++i) {
    float acc = src[0][c0 + i];
    if constexpr (N > 1) acc += src[1][c0 + i];
    if constexpr (N > 2) acc += src[2][c0 + i];
    word |= static_cast<uint64_t>(acc > 0.0f) << i;
  }
  return word;
}

// Each variant loops over the rows itself: a call per row cost as much as
// the row's work (256 calls of 16 vector steps each).
#if defined(__GNUC__) && defined(__x86_64__)
template <int N>
__attribute__((target("avx512f"))) void where_rows_avx512(const float* const* src, int rows, int n, long stride,
                                                          uint64_t* out, int words) {
  const __m512 zero = _mm512_setzero_ps();
  for (int r = 0; r < rows; ++r, out += words) {
    const float* s[N];
    for (int j = 0; j < N; ++j) s[j] = src[j] + r * stride;
    for (int w = 0; w * 64 < n; ++w) {
      const int c0 = w * 64, m = std::min(64, n - c0);
      uint64_t word = 0;
      int i = 0;
      for (; i + 16 <= m; i += 16) {
        __m512 acc = _mm512_loadu_ps(s[0] + c0 + i);
        if constexpr (N > 1) acc = _mm512_add_ps(acc, _mm512_loadu_ps(s[1] + c0 + i));
        if constexpr (N > 2) acc = _mm512_add_ps(acc, _mm512_loadu_ps(s[2] + c0 + i));
        word |= static_cast<uint64_t>(_mm512_cmp_ps_mask(acc, zero, _CMP_GT_OQ)) << i;
      }
      out[w] = where_tail<N>(s, c0, i, m, word);
    }
  }
}
template <int N>
__attribute__((target("avx2"))) void where_rows_avx2(const float* const* src, int rows, int n, long stride,
                                                     uint64_t* out, int words) {
  const __m256 zero = _mm256_setzero_ps();
  for (int r = 0; r < rows; ++r, out += words) {
    const float* s[N];
    for (int j = 0; j < N; ++j) s[j] = src[j] + r * stride;
    for (int w = 0; w * 64 < n; ++w) {
      const int c0 = w * 64, m = std::min(64, n - c0);
      uint64_t word = 0;
      int i = 0;
      for (; i + 8 <= m; i += 8) {
        __m256 acc = _mm256_loadu_ps(s[0] + c0 + i);
        if constexpr (N > 1) acc = _mm256_add_ps(acc, _mm256_loadu_ps(s[1] + c0 + i));
        if constexpr (N > 2) acc = _mm256_add_ps(acc, _mm256_loadu_ps(s[2] + c0 + i));
        word |= static_cast<uint64_t>(_mm256_movemask_ps(_mm256_cmp_ps(acc, zero, _CMP_GT_OQ))) << i;
      }
      out[w] = where_tail<N>(s, c0, i, m, word);
    }
  }
}
#endif

template <int N>
void where_rows_base(const float* const* src, int rows, int n, long stride, uint64_t* out, int words) {
  for (int r = 0; r < rows; ++r, out += words) {
    const float* s[N];
    for (int j = 0; j < N; ++j) s[j] = src[j] + r * stride;
    for (int w = 0; w * 64 < n; ++w) {
      const int c0 = w * 64, m = std::min(64, n - c0);
      uint64_t word = 0;
      int i = 0;
#if defined(__SSE2__)
      const __m128 zero = _mm_setzero_ps();
      for (; i + 4 <= m; i += 4) {
        __m128 acc = _mm_loadu_ps(s[0] + c0 + i);
        if constexpr (N > 1) acc = _mm_add_ps(acc, _mm_loadu_ps(s[1] + c0 + i));
        if constexpr (N > 2) acc = _mm_add_ps(acc, _mm_loadu_ps(s[2] + c0 + i));
        word |= static_cast<uint64_t>(_mm_movemask_ps(_mm_cmpgt_ps(acc, zero))) << i;
      }
#endif
      out[w] = where_tail<N>(s, c0, i, m, word);
    }
  }
}

template <int N>
void where_rows_n(const float* const* src, int rows, int n, long stride, uint64_t* out, int words, Isa isa) {
#if defined(__GNUC__) && defined(__x86_64__)
  if (isa == Isa::Avx512) return where_rows_avx512<N>(src, rows, n, stride, out, words);
  if (isa == Isa::Avx2) return where_rows_avx2<N>(src, rows, n, stride, out, words);
#endif
  where_rows_base<N>(src, rows, n, stride, out, words);
}

bool cpu_has(Isa isa) {
#if defined(__GNUC__) && defined(__x86_64__)
  if (isa == Isa::Avx512) return __builtin_cpu_supports("avx512f");
  if (isa == Isa::Avx2) return __builtin_cpu_supports("avx2");
#endif
  return isa == Isa::Baseline;
}

namespace {
// isa must be one the CPU has.
void where_rows_on(const float* const* src, int nsrc, int rows, int n, long stride, uint64_t* out, int words,
                   Isa isa) {
  switch (nsrc) {
    case 1: where_rows_n<1>(src, rows, n, stride, out, words, isa); break;
    case 2: where_rows_n<2>(src, rows, n, stride, out, words, isa); break;
    default: where_rows_n<3>(src, rows, n, stride, out, words, isa); break;
  }
}

}  // namespace

void where_rows(const float* const* src, int nsrc, int rows, int n, long stride, uint64_t* out, int words, Isa isa) {
  where_rows_on(src, nsrc, rows, n, stride, out, words, cpu_has(isa) ? isa : Isa::Baseline);
}

void where_rows(const float* const* src, int nsrc, int rows, int n, long stride, uint64_t* out, int words) {
  static const Isa best = cpu_has(Isa::Avx512) ? Isa::Avx512 : cpu_has(Isa::Avx2) ? Isa::Avx2 : Isa::Baseline;
  where_rows_on(src, nsrc, rows, n, stride, out, words, best);
}

namespace {
// PEs [c0, n) of the row.
void expand_bits_base(const uint64_t* words, int c0, int n, int32_t* out) {
  for (int c = c0; c < n; ++c) out[c] = -static_cast<int32_t>((words[c / 64] >> (c % 64)) & 1);
}
#if defined(__GNUC__) && defined(__x86_64__)
__attribute__((target("avx512f"))) void expand_bits_avx512(const uint64_t* words, int n, int32_t* out) {
  const __m512i ones = _mm512_set1_epi32(-1);
  int c = 0;
  for (; c + 16 <= n; c += 16) {
    const auto m = static_cast<__mmask16>(words[c / 64] >> (c % 64));
    _mm512_storeu_si512(out + c, _mm512_maskz_mov_epi32(m, ones));
  }
  expand_bits_base(words, c, n, out);
}
#endif
}  // namespace

void expand_bits(const uint64_t* words, int n, int32_t* out) {
#if defined(__GNUC__) && defined(__x86_64__)
  static const bool avx512 = __builtin_cpu_supports("avx512f");
  if (avx512) return expand_bits_avx512(words, n, out);
#endif
  expand_bits_base(words, 0, n, out);
}

namespace {
template <int N>
[[gnu::always_inline]] inline void or_words_n(uint64_t* out, const uint64_t* const* s, size_t n, uint64_t flip) {
  for (size_t i = 0; i < n; ++i) {
    uint64_t v = s[0][i];
    if constexpr (N > 1) v |= s[1][i];
    if constexpr (N > 2) v |= s[2][i];
    if constexpr (N > 3) v |= s[3][i];
    out[i] = v ^ flip;
  }
}
}  // namespace

FPSP_CLONES
void or_words(uint64_t* out, const uint64_t* const* s, int nsrc, size_t n, bool invert) {
  const uint64_t flip = invert ? ~uint64_t{0} : 0;
  switch (nsrc) {
    case 1: or_words_n<1>(out, s, n, flip); break;
    case 2: or_words_n<2>(out, s, n, flip); break;
    case 3: or_words_n<3>(out, s, n, flip); break;
    default: or_words_n<4>(out, s, n, flip); break;
  }
}

FPSP_CLONES
void add_floor(float* c, const float* a, const float* b, int n) {
  float* __restrict cc = c;
  const float* __restrict aa = a;
  const float* __restrict bb = b;
  for (int i = 0; i < n; ++i) cc[i] = aa[i] + bb[i];
}

}  // namespace fpsp::detail
