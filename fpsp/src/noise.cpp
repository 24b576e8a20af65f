#include "fpsp/noise.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>

namespace fpsp {
namespace {

constexpr size_t kTable = size_t{1} << 16;  // N(0, 1) samples (256 KB, cache-resident), indexed by a hash

uint64_t splitmix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

[[noreturn]] void bad(const char* field, const char* what) {
  throw std::invalid_argument(std::string("NoiseOptions: ") + field + " must be " + what);
}
void check_finite(const char* field, float v) {
  if (!std::isfinite(v)) bad(field, "finite");
}
void check_nonneg(const char* field, float v) {
  if (!std::isfinite(v) || v < 0) bad(field, "finite and >= 0");
}
void check_unit(const char* field, float v) {
  if (!std::isfinite(v) || v < 0 || v >= 1) bad(field, "in [0, 1)");
}

}  // namespace

// Fitted with a throwaway Nelder-Mead program against the spec's identity-
// kernel table (docs/noise.md has the procedure, the fit and its limits).
NoiseOptions NoiseOptions::device() {
  NoiseOptions o;
  o.enabled = true;
  o.gain_loss = 0.00399f;
  o.offset = 1.40f;
  o.split_offset = 1.32f;
  o.compression = 0.00194f;
  o.even = -1.93f;
  o.fpn_sigma = 0.117f;
  o.fpn_gain_sigma = 0.00135f;
  o.readout_gain_sigma = 0.0183f;
  o.temporal_sigma = 0.113f;
  o.in_offset = 1.94f;
  o.readout_sigma = 1.31f;
  o.decay_per_s = 0.0f;
  return o;
}

NoiseOptions NoiseOptions::preset(std::string_view name) {
  if (name == "off") return off();
  if (name == "device") return device();
  throw std::invalid_argument("unknown noise preset '" + std::string(name) + "' (expected off or device)");
}

void NoiseOptions::validate() const {
  check_unit("gain_loss", gain_loss);
  check_finite("offset", offset);
  check_finite("split_offset", split_offset);
  check_finite("in_offset", in_offset);
  check_unit("compression", compression);
  check_finite("even", even);
  check_nonneg("fpn_sigma", fpn_sigma);
  check_nonneg("fpn_gain_sigma", fpn_gain_sigma);
  check_nonneg("readout_gain_sigma", readout_gain_sigma);
  check_nonneg("temporal_sigma", temporal_sigma);
  check_nonneg("readout_sigma", readout_sigma);
  check_nonneg("decay_per_s", decay_per_s);
}

NoiseModel::NoiseModel(const NoiseOptions& o, int rows, int cols, int planes) : o_(o) {
  if (!o_.enabled) return;
  pes_ = rows * cols;
  const size_t pes = static_cast<size_t>(pes_);
  std::mt19937_64 rng(o_.seed);
  std::normal_distribution<float> n01(0.0f, 1.0f);
  // The first `cols` samples repeat at the end, so that a row's window
  // starting anywhere in the table never wraps.
  gauss_.resize(kTable + static_cast<size_t>(cols));
  for (size_t i = 0; i < kTable; ++i) gauss_[i] = n01(rng);
  std::copy_n(gauss_.begin(), cols, gauss_.begin() + static_cast<long>(kTable));
  // Each fixed pattern from its own stream, so that changing one sigma does
  // not redraw the others.
  auto draw = [&](uint64_t stream, size_t n, float mean, float sigma) {
    std::mt19937_64 r(splitmix(o_.seed ^ (stream * 0xD1B54A32D192ED03ull)));
    std::normal_distribution<float> d(0.0f, 1.0f);
    std::vector<float> out(n);
    for (auto& x : out) x = mean + sigma * d(r);
    return out;
  };
  fpn_offset_ = draw(1, static_cast<size_t>(planes) * pes, 0.0f, o_.fpn_sigma);
  gain_ = draw(2, pes, 1.0f - o_.gain_loss, o_.fpn_gain_sigma);
  rgain_ = draw(5, pes, 1.0f, o_.readout_gain_sigma);
}

namespace {
// Not under ThreadSanitizer (as exec_analog.cpp): instrumented ifunc resolvers crash at load time.
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && !defined(__SANITIZE_THREAD__)
#define FPSP_NOISE_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define FPSP_NOISE_CLONES
#endif
// The per-PE arithmetic of one transfer, compiled for several instruction
// sets: a noisy run spends its time here. The ideal value is formed from the
// sources in the same order as the exact path (exec_analog.cpp).
template <int N>
[[gnu::always_inline]] inline void transfer_row(const float* const* s, float k, float* out, size_t n,
                                                const float* __restrict fg, const float* __restrict fo,
                                                const float* __restrict g, float k2, float k3, float off, float ts,
                                                float lo, float hi) {
  for (size_t c = 0; c < n; ++c) {
    float acc = 0.0f;
    if constexpr (N > 0) acc = s[0][c];
    if constexpr (N > 1) acc += s[1][c];
    if constexpr (N > 2) acc += s[2][c];
    if constexpr (N > 3) acc += s[3][c];
    const float w = k * acc;
    const float v = w * (fg[c] + w * (k2 - k3 * w)) + (off + fo[c]) + ts * g[c];
    out[c] = std::min(hi, std::max(lo, v));
  }
}

FPSP_NOISE_CLONES
void transfer_loop(const float* const* s, int nsrc, float k, float* out, size_t n, const float* fg, const float* fo,
                   const float* g, float k2, float k3, float off, float ts, float lo, float hi) {
  switch (nsrc) {
    case 0: transfer_row<0>(s, k, out, n, fg, fo, g, k2, k3, off, ts, lo, hi); break;
    case 1: transfer_row<1>(s, k, out, n, fg, fo, g, k2, k3, off, ts, lo, hi); break;
    case 2: transfer_row<2>(s, k, out, n, fg, fo, g, k2, k3, off, ts, lo, hi); break;
    case 3: transfer_row<3>(s, k, out, n, fg, fo, g, k2, k3, off, ts, lo, hi); break;
    default: transfer_row<4>(s, k, out, n, fg, fo, g, k2, k3, off, ts, lo, hi); break;
  }
}
#undef FPSP_NOISE_CLONES
}  // namespace

void NoiseModel::transfer(uint64_t id, int plane, int ndst, int pe0, const float* const* src, int nsrc, float k,
                          float* out, int n, float lo, float hi) const {
  const size_t p0 = static_cast<size_t>(pe0);
  const float* fo = fpn_offset_.data() + static_cast<size_t>(plane) * static_cast<size_t>(pes_) + p0;
  const float* fg = gain_.data() + p0;
  // A pseudo-random window of the Gaussian table per (transfer, row).
  const size_t start = splitmix(id * 0x100000001B3ull + static_cast<uint64_t>(pe0)) & (kTable - 1);
  const float ts = o_.temporal_sigma, off = o_.offset + (ndst > 1 ? o_.split_offset : 0.0f);
  const float k3 = o_.compression / (128.0f * 128.0f), k2 = o_.even / (128.0f * 128.0f);
  transfer_loop(src, nsrc, k, out, static_cast<size_t>(n), fg, fo, gauss_.data() + start, k2, k3, off, ts, lo, hi);
}

float NoiseModel::in_correction(float target) const {
  // mov(a, IN) = bus(NEWS, IN); bus(a, NEWS): with t(w) = g w + off per
  // transfer, a = g^2 x + off (1 - g).
  const float g = 1.0f - o_.gain_loss, off = o_.offset;
  return (target - o_.in_offset - off * (1.0f - g)) / (g * g);
}

float NoiseModel::readout(float v, int pe) {
  const size_t i = splitmix(0xADC0000000000000ull ^ readouts_++) & (kTable - 1);
  const float g = pe >= 0 && pe < pes_ ? rgain_[static_cast<size_t>(pe)] : 1.0f;
  return g * v + o_.readout_sigma * gauss_[i];
}

float NoiseModel::decay_factor(double dt_s) const { return static_cast<float>(std::exp(-o_.decay_per_s * dt_s)); }

}  // namespace fpsp
