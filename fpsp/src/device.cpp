#include "fpsp/device.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <stdexcept>

#include "exec_analog.hpp"
#include "fpsp/kernel.hpp"
#include "fpsp/profile.hpp"

#ifdef _OPENMP
#include <omp.h>
#endif

namespace fpsp {
namespace {

constexpr int kNewsPlane = 6, kPixPlane = 7, kInPlane = 8;

struct Offset {
  int dr = 0, dc = 0;
};
Offset offset_of(Dir d) {
  switch (d) {
    case Dir::east: return {0, 1};
    case Dir::west: return {0, -1};
    case Dir::north: return {-1, 0};
    case Dir::south: return {1, 0};
    default: return {};
  }
}
Dir dir_of_neighbour(Reg r) {
  switch (r) {
    case Reg::XN: return Dir::north;
    case Reg::XE: return Dir::east;
    case Reg::XS: return Dir::south;
    default: return Dir::west;
  }
}

int thread_id() {
#ifdef _OPENMP
  return omp_get_thread_num();
#else
  return 0;
#endif
}

std::string range_msg(const char* fn, const char* field, int v, int lo, int hi) {
  return std::string(fn) + ": " + field + " = " + std::to_string(v) + " is outside [" + std::to_string(lo) + ", " +
         std::to_string(hi) + "]";
}
void check_range(const char* fn, const char* field, int v, int lo, int hi) {
  if (v < lo || v > hi) throw std::out_of_range(range_msg(fn, field, v, lo, hi));
}

}  // namespace

int analog_plane_of(Reg r) {
  if (r <= Reg::NEWS) return static_cast<int>(r);
  if (r == Reg::PIX) return kPixPlane;
  if (r == Reg::IN) return kInPlane;
  if (is_neighbour(r)) return kNewsPlane;
  throw std::invalid_argument("not an analog register: " + std::string(reg_name(r)));
}

void DeviceOptions::validate() const {
  if (rows < 1 || rows > 4096) throw std::invalid_argument(range_msg("DeviceOptions", "rows", rows, 1, 4096));
  if (cols < 1 || cols > 4096) throw std::invalid_argument(range_msg("DeviceOptions", "cols", cols, 1, 4096));
  if (!(analog_min < analog_max)) throw std::invalid_argument("DeviceOptions: analog_min must be below analog_max");
  if (!(pix_reset >= analog_min && pix_reset <= analog_max))
    throw std::invalid_argument("DeviceOptions: pix_reset must lie within [analog_min, analog_max]");
  if (prop_reach < 1) throw std::invalid_argument("DeviceOptions: prop_reach must be at least 1");
  if (threads < 1 || threads > 256) throw std::invalid_argument(range_msg("DeviceOptions", "threads", threads, 1, 256));
  noise.validate();
  timing.validate();
}

Device::Device(DeviceOptions o) : o_(std::move(o)) {
  o_.validate();
  // Rows start on 64-byte boundaries (exec_analog.hpp): kPadLeft zeros, the
  // row, at least one zero, rounded up to 16 floats.
  stride_ = detail::kPadLeft + (o_.cols + 1 + detail::kRowAlign - 1) / detail::kRowAlign * detail::kRowAlign;
  plane_size_ = static_cast<size_t>(o_.rows + 2) * static_cast<size_t>(stride_);
  wpr_ = (o_.cols + 63) / 64;
  bits_size_ = static_cast<size_t>(o_.rows) * static_cast<size_t>(wpr_);
  const int tail = o_.cols % 64;
  last_mask_ = tail == 0 ? ~uint64_t{0} : ((uint64_t{1} << tail) - 1);
  analog_.assign(plane_size_ * kStoredAnalogPlanes + detail::kRowAlign, 0.0f);
  static_assert(kPadLeft == detail::kPadLeft);
  const auto addr = reinterpret_cast<uintptr_t>(analog_.data());
  analog_off_ = ((64 - addr % 64) % 64) / sizeof(float);
  digital_.assign(bits_size_ * kNumDigitalPlanes, 0);
  flag_mask_.assign(plane_size_, -1);
  scratch_.assign(bits_size_ * 4, 0);
  scratch2_.assign(bits_size_, 0);
  row_tmp_.assign(static_cast<size_t>(o_.cols) * static_cast<size_t>(o_.threads), 0.0f);
  noise_ = NoiseModel(o_.noise, o_.rows, o_.cols, kStoredAnalogPlanes);
  // Power-on state: FLAG all 1 (analog writes enabled), PIX at its reset level.
  uint64_t* fl = bits(Reg::FLAG);
  for (int r = 0; r < o_.rows; ++r)
    for (int w = 0; w < wpr_; ++w) fl[r * wpr_ + w] = (w == wpr_ - 1) ? last_mask_ : ~uint64_t{0};
  float* pix = plane(kPixPlane);
  for (int r = 0; r < o_.rows; ++r) std::fill_n(pix + at(r, 0), o_.cols, o_.pix_reset);
}

// ------------------------------------------------------------ execution ---

namespace {
// The sources of icw as the wavefront decodes them (WaveOp): plane, row
// offset and pointer offset, for a PE whose own operands lie at `local` (a
// bus to a neighbour reads its local sources at that neighbour).
template <class Op_>
void decode_sources(const Icw& icw, Offset local, int stride, Op_& d) {
  d.nsrc = icw.nsrc;
  for (int j = 0; j < icw.nsrc; ++j) {
    const Reg sr = icw.src(j);
    const Offset o = is_neighbour(sr) ? offset_of(dir_of_neighbour(sr)) : local;
    d.src[j] = {analog_plane_of(sr), o.dr, static_cast<long>(o.dr) * stride + o.dc};
  }
}

// A bus with a neighbour destination beside local ones sends each PE's sum to
// its own registers and to the neighbour's NEWS: as separate one-destination
// transfers, each destination sees the sources at its own offset.
bool mixes_neighbour_dst(const Icw& icw) {
  if (icw.ndst < 2) return false;
  for (int i = 0; i < icw.ndst; ++i)
    if (is_neighbour(icw.dst(i))) return true;
  return false;
}

void split_bus(const Icw& icw, std::vector<Icw>& out) {
  if (!mixes_neighbour_dst(icw)) {
    out.push_back(icw);
    return;
  }
  for (int i = 0; i < icw.ndst; ++i) {
    Icw one = icw;
    one.ndst = 1;
    one.arg = {icw.dst(i), Reg::None, Reg::None, Reg::None, Reg::None};
    for (int j = 0; j < icw.nsrc; ++j) one.arg[static_cast<size_t>(1 + j)] = icw.src(j);
    out.push_back(one);
  }
}

bool wavefront_op(Op op) { return op == Op::bus || op == Op::bus2 || op == Op::bus3 || op == Op::nop || op == Op::rpix; }
}  // namespace

void Device::run(const Program& p) {
  const KernelStats cost = static_profile(p, o_.timing);
  const std::vector<Icw>& v = p.icws();
  for (size_t i = 0; i < v.size();) {
    // Runs of analog bus ICWs go as a wavefront of row chunks while FLAG is
    // all: same result, but the planes stay in cache.
    if (o_.threads == 1 && flag_all_ && o_.rows >= 4 * kChunkRows) {
      size_t j = i;
      while (j < v.size() && wavefront_op(v[j].op)) ++j;
      // A where() that ends the run tests its sources while their rows are
      // still in cache; later ops would see its FLAG, so it can only be last.
      if (j > i && j < v.size() && v[j].op == Op::where) ++j;
      if (j - i >= 2) {
        run_wavefront(v.data() + i, v.data() + j, v.data() + v.size());
        i = j;
        continue;
      }
    }
    exec(v[i]);
    ++i;
  }
  // Account.
  KernelStats* ks = nullptr;
  for (auto& k : prof_.kernels)
    if (k.name == p.name()) ks = &k;
  if (!ks) {
    prof_.kernels.push_back({p.name(), 0, 0, {}, 0});
    ks = &prof_.kernels.back();
  }
  ks->runs += 1;
  ks->icws += cost.icws;
  for (int c = 0; c < kNumClockClasses; ++c) {
    ks->icw_by_class[static_cast<size_t>(c)] += cost.icw_by_class[static_cast<size_t>(c)];
    prof_.icw_by_class[static_cast<size_t>(c)] += cost.icw_by_class[static_cast<size_t>(c)];
  }
  ks->device_time_us += cost.device_time_us;
  prof_.icw_total += cost.icws;
  prof_.device_time_us += cost.device_time_us;
  clock_us_ += cost.device_time_us;
  if (noise_.enabled() && o_.noise.decay_per_s > 0) {
    const float f = noise_.decay_factor(cost.device_time_us * 1e-6);
    for (int i = 0; i <= kNewsPlane; ++i) {
      float* pl = plane(i);
      for (int r = 0; r < o_.rows; ++r)
        for (int c = 0; c < o_.cols; ++c) pl[at(r, c)] *= f;
    }
  }
}


void Device::charge_controller(double us) {
  prof_.controller_time_us += us;
  prof_.device_time_us += us;
  clock_us_ += us;
}

void Device::exec(const Icw& icw) {
  switch (icw.op) {
    case Op::nop: break;
    case Op::rpix: {
      float* pix = plane(kPixPlane);
      for (int r = 0; r < o_.rows; ++r) std::fill_n(pix + at(r, 0), o_.cols, o_.pix_reset);
      break;
    }
    case Op::bus: exec_bus(icw, 1.0f); break;
    case Op::bus2: exec_bus(icw, 0.5f); break;
    case Op::bus3: exec_bus(icw, 1.0f / 3.0f); break;
    case Op::where: exec_where(icw); break;
    case Op::all:
    case Op::ALL: {
      uint64_t* fl = bits(Reg::FLAG);
      for (int r = 0; r < o_.rows; ++r)
        for (int w = 0; w < wpr_; ++w) fl[r * wpr_ + w] = (w == wpr_ - 1) ? last_mask_ : ~uint64_t{0};
      flag_all_ = true;
      break;
    }
    case Op::WHERE:
    case Op::SET:
    case Op::CLR:
    case Op::MOV:
    case Op::OR:
    case Op::NOR:
    case Op::NOT: exec_digital(icw); break;
    case Op::DNEWS0: exec_dnews(icw, false); break;
    case Op::DNEWS1: exec_dnews(icw, true); break;
    case Op::PROP_R: break;  // precharge: no visible effect
    case Op::PROP_0: exec_prop(false); break;
    case Op::PROP_1: exec_prop(true); break;
    case Op::blurset: break;  // network set-up: no visible effect
    case Op::blur: exec_blur(icw, true, true); break;
    case Op::blurh: exec_blur(icw, true, false); break;
    case Op::blurv: exec_blur(icw, false, true); break;
    case Op::REFRESH_R:
    case Op::REFRESH_L: break;  // digital values hold exactly in the emulator
  }
}


void Device::exec_bus(const Icw& icw, float scale) {
  if (mixes_neighbour_dst(icw)) {
    std::vector<Icw> parts;
    split_bus(icw, parts);
    for (const Icw& one : parts) exec_bus(one, scale);
    return;
  }
  const int R = o_.rows, C = o_.cols, S = stride_;
  // A neighbour destination writes the neighbour's NEWS: equivalently each
  // PE's NEWS receives the sources of the PE on the opposite side.
  Offset dst_off{};
  int dplane[3];
  for (int i = 0; i < icw.ndst; ++i) {
    const Reg d = icw.dst(i);
    dplane[i] = analog_plane_of(d);
    if (is_neighbour(d)) dst_off = offset_of(opposite(dir_of_neighbour(d)));
  }
  const int ns = icw.nsrc;
  int splane[4];
  long soff[4];
  for (int j = 0; j < ns; ++j) {
    const Reg s = icw.src(j);
    Offset o = dst_off;
    if (is_neighbour(s)) o = offset_of(dir_of_neighbour(s));
    splane[j] = analog_plane_of(s);
    soff[j] = static_cast<long>(o.dr) * S + o.dc;
  }
  const long doff = static_cast<long>(dst_off.dr) * S + dst_off.dc;  // the sender, for FLAG gating
  const bool gated = !flag_all_;
  if (gated) ensure_flag_mask();
  const bool noisy = noise_.enabled();
  const float lo = o_.analog_min, hi = o_.analog_max;
  const float k = -scale;
  if (!gated && !noisy && o_.threads == 1) {
    float* d[3];
    const float* s[4];
    for (int i = 0; i < icw.ndst; ++i) d[i] = plane(dplane[i]);
    for (int j = 0; j < ns; ++j) s[j] = plane(splane[j]) + soff[j];
    detail::bus_rows(d, icw.ndst, s, ns, 0, R, C, S, k, lo, hi);
    return;
  }
  const uint64_t tid0 = noisy ? noise_.begin_icw(icw.ndst) : 0;

#pragma omp parallel for num_threads(o_.threads) if (o_.threads > 1) schedule(static)
  for (int r = 0; r < R; ++r) {
    float* tmp = row_tmp_.data() + static_cast<size_t>(thread_id()) * static_cast<size_t>(C);
    const long base = static_cast<long>(at(r, 0));
    const float* s[4];
    for (int j = 0; j < ns; ++j) s[j] = plane(splane[j]) + base + soff[j];
    if (!noisy) detail::scaled_sum_row(tmp, s, ns, C, k);
    const int32_t* m = flag_mask_.data() + base;
    const int32_t* ms = m + doff;
    for (int i = 0; i < icw.ndst; ++i) {
      float* __restrict d = plane(dplane[i]) + base;
      const float* v = tmp;
      if (noisy) {
        // Each destination is its own transfer; straight into the plane
        // when nothing gates it.
        noise_.transfer(tid0 + static_cast<uint64_t>(i), dplane[i], icw.ndst, r * C, s, ns, k, gated ? tmp : d, C,
                        lo, hi);
        if (!gated) continue;
      }
      if (!gated) {
        for (int c = 0; c < C; ++c) d[c] = std::min(hi, std::max(lo, v[c]));
      } else {
        for (int c = 0; c < C; ++c) {
          const float x = std::min(hi, std::max(lo, v[c]));
          d[c] = (m[c] & ms[c]) ? x : d[c];
        }
      }
    }
  }
}

void Device::run_wavefront(const Icw* b, const Icw* e, const Icw* kernel_end) {
  // Row chunks of kChunkRows. Op k handles chunk t - lag[k] at step t; the
  // lags honour every dependency between ops (a read one row south of a
  // plane written earlier, a write over a row an earlier op still reads one
  // row north), so the result equals running the ICWs one after the other
  // while only a few chunks of each plane are live at once.
  //
  // Before that, a peephole pass merges `bus(P, ...); bus(Q, P, ...)` pairs
  // whose second ICW reads P only at the same PE into one pass, and drops the
  // store of P when the run overwrites P before anything reads it; a repeated
  // rpix is dropped. Store bandwidth is what bounds these loops.
  const int R = o_.rows, C = o_.cols, S = stride_;
  using Src = WaveSrc;
  using Dec = WaveOp;
  const bool noisy = noise_.enabled();
  // Scratch kept by the device so that short runs (FAST has a hundred a
  // frame) allocate nothing.
  std::vector<Icw>& ops = wave_icws_;
  std::vector<Dec>& raw = wave_raw_;
  std::vector<Dec>& dec = wave_ops_;
  ops.clear();
  raw.clear();
  dec.clear();
  for (const Icw* i = b; i != e; ++i) split_bus(*i, ops);
  for (const Icw& icw : ops) {
    if (icw.op == Op::nop) continue;
    Dec d;
    if (icw.op == Op::where) {
      d.where = true;
      decode_sources(icw, Offset{}, S, d);
      raw.push_back(d);
      continue;
    }
    if (icw.op == Op::rpix) {
      if (!raw.empty() && raw.back().rpix) continue;  // resetting twice changes nothing
      d.rpix = true;
      d.ndst = 1;
      d.dplane[0] = kPixPlane;
      raw.push_back(d);
      continue;
    }
    d.k = icw.op == Op::bus ? -1.0f : icw.op == Op::bus2 ? -0.5f : -1.0f / 3.0f;
    Offset dst_off{};
    for (int i = 0; i < icw.ndst; ++i)
      if (is_neighbour(icw.dst(i))) dst_off = offset_of(opposite(dir_of_neighbour(icw.dst(i))));
    decode_sources(icw, dst_off, S, d);
    d.ndst = icw.ndst;
    for (int i = 0; i < icw.ndst; ++i) d.dplane[i] = analog_plane_of(icw.dst(i));
    if (noisy) d.noise_id = noise_.begin_icw(d.ndst);  // in program order, as exec_bus draws them
    raw.push_back(d);
  }
  // Is plane p read, after position `from`, before it is overwritten? Past
  // the run the rest of the kernel decides; a write under a FLAG that may
  // be partial overwrites only some PEs, so it does not end p's life.
  const auto live_after = [&](int p, size_t from) {
    for (size_t m = from; m < raw.size(); ++m) {
      for (int j = 0; j < raw[m].nsrc; ++j)
        if (raw[m].src[j].plane == p) return true;
      for (int i = 0; i < raw[m].ndst; ++i)
        if (raw[m].dplane[i] == p) return false;
    }
    bool flag_partial = !raw.empty() && raw.back().where;  // the run's own where()
    for (const Icw* i = e; i != kernel_end; ++i) {
      const NativeInfo& n = native_info(i->op);
      if (n.src_kind == Operand::AnalogSrc || n.src_kind == Operand::LocalAnalog)
        for (int j = 0; j < i->nsrc; ++j)
          if (analog_plane_of(i->src(j)) == p) return true;
      if (i->op == Op::where || i->op == Op::WHERE) flag_partial = true;
      if (i->op == Op::all || i->op == Op::ALL) flag_partial = false;
      const bool writes = (i->op == Op::rpix && p == kPixPlane) ||
                          ((n.dst_kind == Operand::AnalogDst || n.dst_kind == Operand::LocalAnalog) &&
                           std::any_of(i->arg.begin(), i->arg.begin() + i->ndst,
                                       [&](Reg r) { return analog_plane_of(r) == p; }));
      if (writes && !flag_partial) return false;
    }
    return true;  // still there when the kernel ends
  };
  for (size_t k = 0; k < raw.size(); ++k) {
    Dec d = raw[k];
    // Pairs are fused only when exact: with noise each transfer carries its own error.
    if (!noisy && k + 1 < raw.size() && !d.rpix && d.ndst == 1 && !raw[k + 1].rpix && raw[k + 1].ndst == 1) {
      const Dec& nx = raw[k + 1];
      const int p = d.dplane[0], q = nx.dplane[0];
      int uses = 0;
      bool ok = true;
      for (int j = 0; j < nx.nsrc; ++j)
        if (nx.src[j].plane == p) {
          ++uses;
          // The fused pass adds P first; float addition is commutative but
          // not associative, so that is the in-order sum only when P is
          // one of the first two sources ((s0 + s1) + P + ... rounds
          // differently from (P + s0) + s1 + ...).
          ok = ok && nx.src[j].off == 0 && j <= 1;
        }
      // The first may read Q only where the pass has not yet stored it.
      bool reads_q = false;
      for (int j = 0; j < d.nsrc; ++j) {
        ok = ok && (d.src[j].plane != q || d.src[j].off >= 0);
        reads_q = reads_q || d.src[j].plane == q;
      }
      d.y_read_ahead = reads_q;
      if (ok && uses == 1) {
        d.fused = true;
        d.k2 = nx.k;
        d.dplane2 = q;
        for (int j = 0; j < nx.nsrc; ++j)
          if (nx.src[j].plane != p) d.src2[d.nsrc2++] = nx.src[j];
        d.store_first = live_after(p, k + 2);
        ++k;
      }
    }
    dec.push_back(d);
  }

  std::array<int, kStoredAnalogPlanes> wlag, rlag, rlag_north;  // -1: none yet
  wlag.fill(-1);
  rlag.fill(-1);
  rlag_north.fill(-1);
  int max_lag = 0;
  for (Dec& d : dec) {
    int lag = 0;
    const auto reads = [&](const Src& sr) {  // read after write
      if (wlag[static_cast<size_t>(sr.plane)] >= 0) lag = std::max(lag, wlag[static_cast<size_t>(sr.plane)] + (sr.dr > 0 ? 1 : 0));
    };
    const auto writes = [&](int pl) {  // write after write, write after read
      const auto p = static_cast<size_t>(pl);
      lag = std::max({lag, wlag[p], rlag[p], rlag_north[p] >= 0 ? rlag_north[p] + 1 : 0});
    };
    for (int j = 0; j < d.nsrc; ++j) reads(d.src[j]);
    for (int j = 0; j < d.nsrc2; ++j) reads(d.src2[j]);
    for (int i = 0; i < d.ndst; ++i) writes(d.dplane[i]);
    if (d.fused) writes(d.dplane2);
    d.lag = lag;
    max_lag = std::max(max_lag, lag);
    const auto read_at = [&](const Src& sr) {
      const auto p = static_cast<size_t>(sr.plane);
      rlag[p] = std::max(rlag[p], lag);
      if (sr.dr < 0) rlag_north[p] = std::max(rlag_north[p], lag);
    };
    for (int j = 0; j < d.nsrc; ++j) read_at(d.src[j]);
    for (int j = 0; j < d.nsrc2; ++j) read_at(d.src2[j]);
    for (int i = 0; i < d.ndst; ++i) wlag[static_cast<size_t>(d.dplane[i])] = std::max(wlag[static_cast<size_t>(d.dplane[i])], lag);
    if (d.fused) wlag[static_cast<size_t>(d.dplane2)] = std::max(wlag[static_cast<size_t>(d.dplane2)], lag);
  }

  const int chunks = (R + kChunkRows - 1) / kChunkRows;
  const float lo = o_.analog_min, hi = o_.analog_max;
  for (int t = 0; t < chunks + max_lag; ++t) {
    for (const Dec& d : dec) {
      const int chunk = t - d.lag;
      if (chunk < 0 || chunk >= chunks) continue;
      const int ra = chunk * kChunkRows, rb = std::min(R, ra + kChunkRows);
      if (d.where) {
        where_rows(d, ra, rb);
        continue;
      }
      if (d.rpix) {
        float* pix = plane(kPixPlane);
        for (int r = ra; r < rb; ++r) std::fill_n(pix + at(r, 0), C, o_.pix_reset);
        continue;
      }
      const float* sp[4];
      for (int j = 0; j < d.nsrc; ++j) sp[j] = plane(d.src[j].plane) + d.src[j].off;
      if (d.fused) {
        const float* sp2[3];
        for (int j = 0; j < d.nsrc2; ++j) sp2[j] = plane(d.src2[j].plane) + d.src2[j].off;
        detail::bus_pair_rows(d.store_first ? plane(d.dplane[0]) : nullptr, sp, d.nsrc, d.k, plane(d.dplane2), sp2,
                              d.nsrc2, d.k2, d.y_read_ahead, ra, rb, C, S, lo, hi);
        continue;
      }
      if (noisy) {
        for (int r = ra; r < rb; ++r) {
          const long base = static_cast<long>(at(r, 0));
          const float* sr[4];
          for (int j = 0; j < d.nsrc; ++j) sr[j] = sp[j] + base;
          for (int i = 0; i < d.ndst; ++i)
            noise_.transfer(d.noise_id + static_cast<uint64_t>(i), d.dplane[i], d.ndst, r * C, sr, d.nsrc, d.k,
                            plane(d.dplane[i]) + base, C, lo, hi);
        }
        continue;
      }
      float* dp[3];
      for (int i = 0; i < d.ndst; ++i) dp[i] = plane(d.dplane[i]);
      detail::bus_rows(dp, d.ndst, sp, d.nsrc, ra, rb, C, S, d.k, lo, hi);
    }
  }
  if (!dec.empty() && dec.back().where) flag_changed();
}

void Device::where_rows(const WaveOp& d, int ra, int rb) {
  const long base = static_cast<long>(at(ra, 0));
  const float* sr[3];
  for (int j = 0; j < d.nsrc; ++j) sr[j] = plane(d.src[j].plane) + d.src[j].off + base;
  detail::where_rows(sr, d.nsrc, rb - ra, o_.cols, stride_, bits(Reg::FLAG) + static_cast<size_t>(ra) * wpr_, wpr_);
}

void Device::exec_where(const Icw& icw) {
  WaveOp d;
  decode_sources(icw, Offset{}, stride_, d);
  where_rows(d, 0, o_.rows);
  flag_changed();
}

void Device::flag_changed() {
  const uint64_t* fl = bits(Reg::FLAG);
  bool all = true;
  for (int r = 0; r < o_.rows && all; ++r)
    for (int w = 0; w < wpr_; ++w)
      if (fl[r * wpr_ + w] != ((w == wpr_ - 1) ? last_mask_ : ~uint64_t{0})) {
        all = false;
        break;
      }
  flag_all_ = all;
  // The per-PE mask is unpacked only when a gated analog write needs it:
  // FAST-style kernels set FLAG and only read it digitally.
  flag_mask_stale_ = !all;
}

void Device::ensure_flag_mask() {
  if (!flag_mask_stale_) return;
  const uint64_t* fl = bits(Reg::FLAG);
  for (int r = 0; r < o_.rows; ++r) detail::expand_bits(fl + r * wpr_, o_.cols, flag_mask_.data() + at(r, 0));
  flag_mask_stale_ = false;
}

void Device::write_dreg(Reg d, const uint64_t* v) {
  uint64_t* p = bits(d);
  if (d == Reg::R12) {
    const uint64_t* r0 = bits(Reg::R0);
    for (size_t i = 0; i < bits_size_; ++i) p[i] = (p[i] & ~r0[i]) | (v[i] & r0[i]);
  } else {
    std::copy_n(v, bits_size_, p);
  }
}

void Device::exec_digital(const Icw& icw) {
  const size_t n = bits_size_;
  const Op op = icw.op;
  if (op == Op::SET || op == Op::CLR) {
    uint64_t* v = scratch2_.data();
    for (int r = 0; r < o_.rows; ++r)
      for (int w = 0; w < wpr_; ++w)
        v[r * wpr_ + w] = op == Op::CLR ? 0 : (w == wpr_ - 1) ? last_mask_ : ~uint64_t{0};
    for (int i = 0; i < icw.ndst; ++i) write_dreg(icw.dst(i), v);
    return;
  }
  const uint64_t* s[4] = {};
  for (int j = 0; j < icw.nsrc; ++j) s[j] = bits(icw.src(j));
  const Reg dreg_out = op == Op::WHERE ? Reg::FLAG : icw.dst(0);
  // Destinations never alias sources (checked when recording), so all but
  // R12 (masked by R0) are written in place.
  uint64_t* out = dreg_out == Reg::R12 ? scratch2_.data() : bits(dreg_out);
  const bool invert = op == Op::NOR || op == Op::NOT;
  detail::or_words(out, s, icw.nsrc, n, invert);
  // The complement sets the bits past the last column of each row.
  if (invert && last_mask_ != ~uint64_t{0})
    for (int r = 0; r < o_.rows; ++r) out[r * wpr_ + wpr_ - 1] &= last_mask_;
  if (dreg_out == Reg::R12) write_dreg(Reg::R12, out);
  if (op == Op::WHERE) flag_changed();
}

// out := src as seen from the neighbour in direction `from` (out(p) = src(p + from)).
void Device::shifted_from(const uint64_t* src, Dir from, bool boundary, uint64_t* out) const {
  const int R = o_.rows, W = wpr_;
  const auto full = [&](int w) { return w == W - 1 ? last_mask_ : ~uint64_t{0}; };
  switch (from) {
    case Dir::north:
      for (int w = 0; w < W; ++w) out[w] = boundary ? full(w) : 0;
      std::copy_n(src, static_cast<size_t>(R - 1) * W, out + W);
      break;
    case Dir::south:
      std::copy_n(src + W, static_cast<size_t>(R - 1) * W, out);
      for (int w = 0; w < W; ++w) out[static_cast<size_t>(R - 1) * W + w] = boundary ? full(w) : 0;
      break;
    case Dir::east: {
      const int last_bit = (o_.cols - 1) % 64;
      for (int r = 0; r < R; ++r) {
        const uint64_t* s = src + static_cast<size_t>(r) * W;
        uint64_t* o = out + static_cast<size_t>(r) * W;
        for (int w = 0; w < W; ++w) o[w] = (s[w] >> 1) | (w + 1 < W ? s[w + 1] << 63 : 0);
        if (boundary) o[W - 1] |= uint64_t{1} << last_bit;
        o[W - 1] &= last_mask_;
      }
      break;
    }
    case Dir::west:
      for (int r = 0; r < R; ++r) {
        const uint64_t* s = src + static_cast<size_t>(r) * W;
        uint64_t* o = out + static_cast<size_t>(r) * W;
        for (int w = W - 1; w >= 0; --w) o[w] = (s[w] << 1) | (w > 0 ? s[w - 1] >> 63 : 0);
        if (boundary) o[0] |= 1;
        o[W - 1] &= last_mask_;
      }
      break;
    default: break;
  }
}

void Device::exec_dnews(const Icw& icw, bool boundary) {
  const size_t n = bits_size_;
  const uint64_t* src = bits(icw.src(0));
  uint64_t* acc = scratch2_.data();
  std::fill_n(acc, n, 0);
  uint64_t* sh = scratch_.data();
  for (Dir d : {Dir::south, Dir::west, Dir::north, Dir::east}) {
    const uint64_t* en = bits(direction_enable(d));
    bool any = false;
    for (size_t i = 0; i < n && !any; ++i) any = en[i] != 0;
    if (!any) continue;
    shifted_from(src, d, boundary, sh);
    for (size_t i = 0; i < n; ++i) acc[i] |= en[i] & sh[i];
  }
  write_dreg(icw.dst(0), acc);
}

void Device::exec_prop(bool boundary) {
  // Asynchronous flooding, modelled as up to prop_reach synchronous steps:
  // R12 |= R0 AND OR_d (enable_d AND R12 seen from d).
  const size_t n = bits_size_;
  uint64_t* r12 = bits(Reg::R12);
  const uint64_t* r0 = bits(Reg::R0);
  uint64_t* sh = scratch_.data();
  uint64_t* add = scratch2_.data();
  std::array<const uint64_t*, 4> en{};
  std::array<Dir, 4> dirs{Dir::south, Dir::west, Dir::north, Dir::east};
  std::array<bool, 4> used{};
  for (int k = 0; k < 4; ++k) {
    en[static_cast<size_t>(k)] = bits(direction_enable(dirs[static_cast<size_t>(k)]));
    for (size_t i = 0; i < n; ++i)
      if (en[static_cast<size_t>(k)][i]) {
        used[static_cast<size_t>(k)] = true;
        break;
      }
  }
  for (int step = 0; step < o_.prop_reach; ++step) {
    std::fill_n(add, n, 0);
    for (size_t k = 0; k < 4; ++k) {
      if (!used[k]) continue;
      shifted_from(r12, dirs[k], boundary, sh);
      for (size_t i = 0; i < n; ++i) add[i] |= en[k][i] & sh[i];
    }
    bool changed = false;
    for (size_t i = 0; i < n; ++i) {
      const uint64_t nv = r12[i] | (add[i] & r0[i]);
      changed = changed || nv != r12[i];
      r12[i] = nv;
    }
    if (!changed) break;
  }
}

void Device::exec_blur(const Icw& icw, bool h, bool v) {
  const int R = o_.rows, C = o_.cols, S = stride_;
  const float* src = plane(analog_plane_of(icw.src(0)));
  const int dp = analog_plane_of(icw.dst(0));
  float* dst = plane(dp);
  const uint64_t* r1 = bits(Reg::R1);  // PE owns its link to the south
  const uint64_t* r2 = bits(Reg::R2);  // PE owns its link to the west
  const auto bit = [&](const uint64_t* p, int r, int c) { return ((p[r * wpr_ + c / 64] >> (c % 64)) & 1) != 0; };
  std::vector<float> a(plane_size_, 0.0f), b(plane_size_, 0.0f);
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) a[at(r, c)] = src[at(r, c)];
  if (h) {
    for (int r = 0; r < R; ++r)
      for (int c = 0; c < C; ++c) {
        const size_t i = at(r, c);
        float x = a[i];
        if (c > 0 && bit(r2, r, c)) x += 0.25f * (a[i - 1] - a[i]);
        if (c + 1 < C && bit(r2, r, c + 1)) x += 0.25f * (a[i + 1] - a[i]);
        b[i] = x;
      }
    a.swap(b);
  }
  if (v) {
    for (int r = 0; r < R; ++r)
      for (int c = 0; c < C; ++c) {
        const size_t i = at(r, c);
        float x = a[i];
        if (r + 1 < R && bit(r1, r, c)) x += 0.25f * (a[i + S] - a[i]);
        if (r > 0 && bit(r1, r - 1, c)) x += 0.25f * (a[i - S] - a[i]);
        b[i] = x;
      }
    a.swap(b);
  }
  const uint64_t tid = noise_.enabled() ? noise_.begin_icw(1) : 0;
  if (!flag_all_) ensure_flag_mask();
  std::vector<float> row(static_cast<size_t>(C));
  for (int r = 0; r < R; ++r) {
    for (int c = 0; c < C; ++c) row[static_cast<size_t>(c)] = -a[at(r, c)];
    if (noise_.enabled()) {
      const float* ideal[1] = {row.data()};
      noise_.transfer(tid, dp, 1, r * C, ideal, 1, 1.0f, row.data(), C, o_.analog_min, o_.analog_max);
    }
    for (int c = 0; c < C; ++c) {
      const size_t i = at(r, c);
      if (flag_all_ || flag_mask_[i]) dst[i] = std::clamp(row[static_cast<size_t>(c)], o_.analog_min, o_.analog_max);
    }
  }
}

// ---------------------------------------------------------------- light ---

void Device::expose(const Image8& img, float gain) {
  if (img.rows != o_.rows || img.cols != o_.cols || img.data.size() != static_cast<size_t>(img.rows) * img.cols)
    throw std::invalid_argument("expose: image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                                ", the array is " + std::to_string(o_.cols) + "x" + std::to_string(o_.rows) +
                                " (resample it first, see image.hpp)");
  if (!(gain > 0) || !std::isfinite(gain)) throw std::invalid_argument("expose: gain must be positive and finite");
  float* pix = plane(kPixPlane);
  for (int r = 0; r < o_.rows; ++r)
    for (int c = 0; c < o_.cols; ++c) {
      float& p = pix[at(r, c)];
      p = std::min(o_.analog_max, p + gain * 0.5f * img.data[static_cast<size_t>(r * o_.cols + c)]);
    }
}

// ------------------------------------------------------------ controller ---

void Device::check_analog_readable(Reg a, const char* fn) const {
  if (!is_analog(a) || is_neighbour(a))
    throw std::invalid_argument(std::string(fn) + ": " + std::string(reg_name(a)) + " is not an analog register");
}
void Device::check_dreg(Reg d, const char* fn, bool writable) const {
  if (writable ? !is_dreg(d) : !is_digital(d))
    throw std::invalid_argument(std::string(fn) + ": " + std::string(reg_name(d)) + " is not a " +
                                (writable ? "DREG R0-R12" : "digital register"));
}

void Device::get_image(Reg yf, Reg yh, int gain) {
  check_range("get_image", "gain", gain, 1, 5);
  if (gain > 1) {
    float* pix = plane(kPixPlane);
    for (int r = 0; r < o_.rows; ++r)
      for (int c = 0; c < o_.cols; ++c) {
        float& p = pix[at(r, c)];
        p = std::min(o_.analog_max, o_.pix_reset + static_cast<float>(gain) * (p - o_.pix_reset));
      }
  }
  charge_controller(o_.timing.get_image_us);
  run(record("controller:get_image", [&](Kernel& k) { k.get_image(yf, yh); }));
}

void Device::drive_in(float level) {
  float* in = plane(kInPlane);
  for (int r = 0; r < o_.rows; ++r) std::fill_n(in + at(r, 0), o_.cols, level);
  charge_controller(o_.timing.in_us);
}

void Device::load_in(int value) {
  check_range("load_in", "value", value, -128, 127);
  drive_in(static_cast<float>(value));
}

void Device::load_dac(int code) {
  check_range("load_dac", "code", code, 0, 4095);
  drive_in(static_cast<float>(code - 2048) / 16.0f);
}

void Device::load_in(Reg a, int value) {
  load_in(value);
  run(record("controller:in", [&](Kernel& k) { k.mov(a, Reg::IN); }));
}

void Device::in(Reg a, int value) {
  check_range("in", "value", value, -128, 127);
  // Error correction: a linear calibration of the two transfers of
  // mov(a, IN), see NoiseModel::in_correction.
  const float v = static_cast<float>(value);
  drive_in(noise_.enabled() ? noise_.in_correction(v) : v);
  run(record("controller:in", [&](Kernel& k) { k.mov(a, Reg::IN); }));
}

void Device::load_dac(Reg a, int code) {
  load_dac(code);
  run(record("controller:load_dac", [&](Kernel& k) { k.mov(a, Reg::IN); }));
}

void Device::shift(Reg a, int h, int v) {
  check_range("shift", "h", h, -o_.cols, o_.cols);
  check_range("shift", "v", v, -o_.rows, o_.rows);
  run(record("controller:shift", [&](Kernel& k) {
    for (int i = 0; i < std::abs(h); ++i) k.movx(a, a, h > 0 ? Dir::west : Dir::east);
    for (int i = 0; i < std::abs(v); ++i) k.movx(a, a, v > 0 ? Dir::south : Dir::north);
  }));
}

void Device::diffuse(Reg a, int iterations, bool vertical, bool horizontal) {
  check_range("diffuse", "iterations", iterations, 1, 1000);
  if (!vertical && !horizontal) throw std::invalid_argument("diffuse: neither vertical nor horizontal");
  run(record("controller:diffuse", [&](Kernel& k) {
    if (vertical) k.SET(Reg::R1); else k.CLR(Reg::R1);
    if (horizontal) k.SET(Reg::R2); else k.CLR(Reg::R2);
    if (vertical && horizontal) k.gauss(a, a, iterations);
    else if (vertical) k.gaussv(a, a, iterations);
    else k.gaussh(a, a, iterations);
  }));
}

double Device::sum_where(Reg a, const std::vector<uint64_t>& sel) const {
  const float* p = plane(analog_plane_of(a));
  double s = 0;
  for (int r = 0; r < o_.rows; ++r)
    for (int c = 0; c < o_.cols; ++c)
      if ((sel[static_cast<size_t>(r * wpr_ + c / 64)] >> (c % 64)) & 1) s += p[at(r, c)];
  return s;
}

namespace {
// PEs at evenly spaced rows and columns: n per axis, centred in their cells.
std::vector<uint64_t> grid_plane(int rows, int cols, int wpr, int n) {
  std::vector<uint64_t> sel(static_cast<size_t>(rows) * wpr, 0);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const int r = std::min(rows - 1, (2 * i + 1) * rows / (2 * n));
      const int c = std::min(cols - 1, (2 * j + 1) * cols / (2 * n));
      sel[static_cast<size_t>(r * wpr + c / 64)] |= uint64_t{1} << (c % 64);
    }
  return sel;
}
}  // namespace

double Device::global_sum(Reg a, const char* fn, double cost_us, const std::vector<uint64_t>& sel) {
  check_analog_readable(a, fn);
  charge_controller(cost_us);
  const double s = sum_where(a, sel);
  return noise_.enabled() ? noise_.readout(static_cast<float>(s)) : s;
}

double Device::global_sum_16(Reg a) {
  return global_sum(a, "global_sum_16", o_.timing.global_sum_16_us, grid_plane(o_.rows, o_.cols, wpr_, 4));
}
double Device::global_sum_64(Reg a) {
  return global_sum(a, "global_sum_64", o_.timing.global_sum_64_us, grid_plane(o_.rows, o_.cols, wpr_, 8));
}
double Device::global_sum_fast(Reg a) {
  std::vector<uint64_t> sel(bits_size_);
  rect_plane(0, 0, o_.rows - 1, o_.cols - 1, sel.data());
  return global_sum(a, "global_sum_fast", o_.timing.global_sum_fast_us, sel);
}
double Device::global_sum_sparse(Reg a, int r, int c, int rx, int cx) {
  std::vector<uint64_t> sel(bits_size_);
  pattern_plane(r, c, rx, cx, sel.data());
  return global_sum(a, "global_sum_sparse", o_.timing.global_sum_64_us, sel);
}
double Device::global_sum_region(Reg a, int r0, int c0, int r1, int c1) {
  std::vector<uint64_t> sel(bits_size_);
  rect_plane(r0, c0, r1, c1, sel.data());
  return global_sum(a, "global_sum_region", o_.timing.global_sum_64_us, sel);
}

bool Device::global_or(Reg d) {
  check_dreg(d, "global_or", false);
  charge_controller(o_.timing.global_or_us);
  const uint64_t* p = bits(d);
  return std::any_of(p, p + bits_size_, [](uint64_t w) { return w != 0; });
}
bool Device::global_or(Reg d, int r, int c, int rx, int cx) {
  check_dreg(d, "global_or", false);
  charge_controller(o_.timing.global_or_us);
  std::vector<uint64_t> sel(bits_size_);
  pattern_plane(r, c, rx, cx, sel.data());
  const uint64_t* p = bits(d);
  for (size_t i = 0; i < bits_size_; ++i)
    if (p[i] & sel[i]) return true;
  return false;
}

int Device::global_count(Reg d, Reg temp) {
  check_dreg(d, "global_count", false);
  if (!is_analog(temp) || !is_local_analog(temp) || temp == Reg::NEWS)
    throw std::invalid_argument("global_count: temp must be one of A-F, got " + std::string(reg_name(temp)));
  constexpr int kLevel = 100;
  float* in = plane(kInPlane);
  for (int r = 0; r < o_.rows; ++r) std::fill_n(in + at(r, 0), o_.cols, static_cast<float>(kLevel));
  charge_controller(o_.timing.in_us + o_.timing.global_count_us);
  run(record("controller:global_count", [&](Kernel& k) {
    // Clear temp everywhere, not only where a previous kernel left FLAG set.
    if (d != Reg::FLAG) k.ALL();
    k.res(temp);
    k.WHERE(d);
    k.mov(temp, Reg::IN);
    k.ALL();
  }));
  std::vector<uint64_t> all(bits_size_);
  rect_plane(0, 0, o_.rows - 1, o_.cols - 1, all.data());
  double s = sum_where(temp, all) / kLevel;
  if (noise_.enabled()) s = noise_.readout(static_cast<float>(s));
  return static_cast<int>(std::clamp(std::lround(s), 0L, 4095L));
}

void Device::flood(Reg target, Reg mask, int boundary, int iterations, bool use_local) {
  check_dreg(target, "flood", true);
  check_dreg(mask, "flood", false);
  check_range("flood", "boundary", boundary, 0, 1);
  check_range("flood", "iterations", iterations, 1, 1000);
  for (Reg r : {target, mask})
    if (r == Reg::R0 || r == Reg::R12 || (!use_local && r >= Reg::R1 && r <= Reg::R4))
      throw std::invalid_argument("flood: " + std::string(reg_name(r)) +
                                  " is a working register of flood (R0, R12" + (use_local ? "" : ", R1..R4") + ")");
  run(record("controller:flood", [&](Kernel& k) {
    if (!use_local) k.SET(Reg::R1, Reg::R2, Reg::R3, Reg::R4);
    k.SET(Reg::R0);
    k.MOV(Reg::R12, target);
    k.MOV(Reg::R0, mask);
    for (int i = 0; i < iterations; ++i) boundary ? k.PROP1() : k.PROP0();
    k.MOV(target, Reg::R12);
  }));
}

void Device::pattern_plane(int r, int c, int rx, int cx, uint64_t* out) const {
  std::fill_n(out, bits_size_, 0);
  for (int i = 0; i < o_.rows; ++i) {
    if ((i | rx) != (r | rx)) continue;
    for (int j = 0; j < o_.cols; ++j)
      if ((j | cx) == (c | cx)) out[i * wpr_ + j / 64] |= uint64_t{1} << (j % 64);
  }
}

void Device::rect_plane(int r0, int c0, int r1, int c1, uint64_t* out) const {
  check_range("rect", "r0", r0, 0, o_.rows - 1);
  check_range("rect", "r1", r1, r0, o_.rows - 1);
  check_range("rect", "c0", c0, 0, o_.cols - 1);
  check_range("rect", "c1", c1, c0, o_.cols - 1);
  std::fill_n(out, bits_size_, 0);
  // Bits c0..c1 of one row, word by word.
  std::vector<uint64_t> row(static_cast<size_t>(wpr_), 0);
  for (int w = 0; w < wpr_; ++w) {
    const int lo = std::max(c0, w * 64), hi = std::min(c1, w * 64 + 63);
    if (lo > hi) continue;
    const int a = lo - w * 64, n = hi - lo + 1;
    row[static_cast<size_t>(w)] = (n == 64 ? ~uint64_t{0} : ((uint64_t{1} << n) - 1)) << a;
  }
  for (int i = r0; i <= r1; ++i) std::copy(row.begin(), row.end(), out + static_cast<size_t>(i) * wpr_);
}

void Device::load_point(Reg d, int r, int c) {
  check_dreg(d, "load_point", true);
  check_range("load_point", "r", r, 0, o_.rows - 1);
  check_range("load_point", "c", c, 0, o_.cols - 1);
  pattern_plane(r, c, 0, 0, scratch2_.data());
  write_dreg(d, scratch2_.data());
  charge_controller(o_.timing.select_us);
}
void Device::load_rect(Reg d, int r0, int c0, int r1, int c1) {
  check_dreg(d, "load_rect", true);
  rect_plane(r0, c0, r1, c1, scratch2_.data());
  write_dreg(d, scratch2_.data());
  charge_controller(o_.timing.select_us);
}
void Device::load_pattern(Reg d, int r, int c, int rx, int cx) {
  check_dreg(d, "load_pattern", true);
  pattern_plane(r, c, rx, cx, scratch2_.data());
  write_dreg(d, scratch2_.data());
  charge_controller(o_.timing.select_us);
}
void Device::select_point(int r, int c) {
  check_range("select_point", "r", r, 0, o_.rows - 1);
  check_range("select_point", "c", c, 0, o_.cols - 1);
  pattern_plane(r, c, 0, 0, bits(Reg::SELECT));
  charge_controller(o_.timing.select_us);
}
void Device::select_rect(int r0, int c0, int r1, int c1) {
  rect_plane(r0, c0, r1, c1, bits(Reg::RECT));
  charge_controller(o_.timing.select_us);
}
void Device::select_pattern(int r, int c, int rx, int cx) {
  pattern_plane(r, c, rx, cx, bits(Reg::SELECT));
  charge_controller(o_.timing.select_us);
}
void Device::select_col(int c) { select_colx(c, 0); }
void Device::select_row(int r) { select_rowx(r, 0); }
void Device::select_colx(int c, int cx) {
  check_range("select_col", "c", c, 0, o_.cols - 1);
  pattern_plane(0, c, 0xFFFF, cx, bits(Reg::SELECT));
  charge_controller(o_.timing.select_us);
}
void Device::select_rowx(int r, int rx) {
  check_range("select_row", "r", r, 0, o_.rows - 1);
  pattern_plane(r, 0, rx, 0xFFFF, bits(Reg::SELECT));
  charge_controller(o_.timing.select_us);
}

// --------------------------------------------------------------- readout ---

namespace {
uint8_t to_u8(float v) { return static_cast<uint8_t>(std::clamp(std::lround(v) + 128L, 0L, 255L)); }
}  // namespace

std::vector<uint8_t> Device::scan_areg(Reg a, int r0, int c0, int r1, int c1, int rs, int cs) {
  check_analog_readable(a, "scan_areg");
  check_range("scan_areg", "r0", r0, 0, o_.rows - 1);
  check_range("scan_areg", "r1", r1, r0, o_.rows - 1);
  check_range("scan_areg", "c0", c0, 0, o_.cols - 1);
  check_range("scan_areg", "c1", c1, c0, o_.cols - 1);
  check_range("scan_areg", "rs", rs, 1, o_.rows);
  check_range("scan_areg", "cs", cs, 1, o_.cols);
  const float* p = plane(analog_plane_of(a));
  std::vector<uint8_t> out;
  for (int c = c1; c >= c0; c -= cs)
    for (int r = r0; r <= r1; r += rs) {
      float v = p[at(r, c)];
      if (noise_.enabled()) v = noise_.readout(v, r * o_.cols + c);
      out.push_back(to_u8(v));
    }
  charge_controller(o_.timing.scan_areg_per_value_us * static_cast<double>(out.size()));
  return out;
}

std::vector<uint8_t> Device::scan_areg_8x8(Reg a) {
  check_analog_readable(a, "scan_areg_8x8");
  const float* p = plane(analog_plane_of(a));
  std::vector<uint8_t> out;
  for (int j = 7; j >= 0; --j)
    for (int i = 0; i < 8; ++i) {
      const int r = std::min(o_.rows - 1, (2 * i + 1) * o_.rows / 16);
      const int c = std::min(o_.cols - 1, (2 * j + 1) * o_.cols / 16);
      float v = p[at(r, c)];
      if (noise_.enabled()) v = noise_.readout(v, r * o_.cols + c);
      out.push_back(to_u8(v));
    }
  charge_controller(o_.timing.scan_areg_per_value_us * 64);
  return out;
}

std::vector<uint8_t> Device::scan_areg_mean_8x8(Reg a) {
  check_analog_readable(a, "scan_areg_mean_8x8");
  const float* p = plane(analog_plane_of(a));
  std::vector<uint8_t> out;
  for (int j = 7; j >= 0; --j)
    for (int i = 0; i < 8; ++i) {
      const int ra = i * o_.rows / 8, rb = std::max(ra + 1, (i + 1) * o_.rows / 8);
      const int ca = j * o_.cols / 8, cb = std::max(ca + 1, (j + 1) * o_.cols / 8);
      double s = 0;
      int n = 0;
      for (int r = ra; r < rb && r < o_.rows; ++r)
        for (int c = ca; c < cb && c < o_.cols; ++c, ++n) s += p[at(r, c)];
      float v = static_cast<float>(s / std::max(n, 1));
      if (noise_.enabled()) v = noise_.readout(v);
      out.push_back(to_u8(v));
    }
  charge_controller(o_.timing.global_sum_64_us);
  return out;
}

std::vector<uint8_t> Device::scan_dreg(Reg d, int r0, int r1) {
  check_dreg(d, "scan_dreg", false);
  if (r1 < 0) r1 = o_.rows - 1;
  check_range("scan_dreg", "r0", r0, 0, o_.rows - 1);
  check_range("scan_dreg", "r1", r1, r0, o_.rows - 1);
  const int bpr = (o_.cols + 7) / 8;
  std::vector<uint8_t> out(static_cast<size_t>(r1 - r0 + 1) * bpr, 0);
  const uint64_t* p = bits(d);
  for (int r = r0; r <= r1; ++r)
    for (int j = 0; j < bpr; ++j)
      out[static_cast<size_t>((r - r0) * bpr + j)] =
          static_cast<uint8_t>(p[r * wpr_ + (8 * j) / 64] >> ((8 * j) % 64));
  charge_controller(o_.timing.scan_dreg_per_row_us * (r1 - r0 + 1));
  return out;
}

EventScan Device::scan_events(Reg d, int max_num, int h_dir, int v_dir) {
  check_dreg(d, "scan_events", false);
  check_range("scan_events", "max_num", max_num, 1, 4000);
  EventScan s;
  s.raw.assign(static_cast<size_t>(2 * max_num), 0);
  // Collect the set PEs word by word, then put them in the device's scan
  // order (column by column): the planes are stored row-major.
  const uint64_t* p = bits(d);
  std::vector<Event> set;
  for (int r = 0; r < o_.rows; ++r)
    for (int w = 0; w < wpr_; ++w)
      for (uint64_t word = p[r * wpr_ + w]; word != 0; word &= word - 1)
        set.push_back({r, w * 64 + std::countr_zero(word)});
  const auto scan_key = [&](const Event& e) {
    const int dev_col = o_.cols - 1 - e.col;
    const int k = h_dir == 0 ? dev_col : o_.cols - 1 - dev_col;
    const int m = v_dir == 0 ? e.row : o_.rows - 1 - e.row;
    return static_cast<long>(k) * o_.rows + m;
  };
  std::sort(set.begin(), set.end(), [&](const Event& a, const Event& b) { return scan_key(a) < scan_key(b); });
  s.capped = static_cast<int>(set.size()) > max_num;
  if (s.capped) set.resize(static_cast<size_t>(max_num));
  for (size_t i = 0; i < set.size(); ++i) {
    s.raw[2 * i] = static_cast<uint16_t>(o_.cols - 1 - set[i].col);
    s.raw[2 * i + 1] = static_cast<uint16_t>(set[i].row);
  }
  s.events = std::move(set);
  charge_controller(o_.timing.scan_events_base_us + o_.timing.scan_events_per_slot_us * max_num);
  return s;
}

BoundingBox Device::scan_boundingbox(Reg d) {
  check_dreg(d, "scan_boundingbox", false);
  BoundingBox b;
  const uint64_t* p = bits(d);
  for (int r = 0; r < o_.rows; ++r)
    for (int c = 0; c < o_.cols; ++c) {
      if (!((p[r * wpr_ + c / 64] >> (c % 64)) & 1)) continue;
      if (!b.any) {
        b = {true, r, c, r, c};
      } else {
        b.top = std::min(b.top, r);
        b.bottom = std::max(b.bottom, r);
        b.left = std::min(b.left, c);
        b.right = std::max(b.right, c);
      }
    }
  charge_controller(4 * o_.timing.global_or_us);
  return b;
}

std::vector<uint16_t> Device::scan_bits(std::span<const Reg> planes) {
  if (planes.empty() || planes.size() > 16) throw std::invalid_argument("scan_bits: 1 to 16 planes");
  std::vector<uint16_t> out(static_cast<size_t>(o_.rows) * o_.cols, 0);
  for (Reg d : planes) {
    check_dreg(d, "scan_bits", false);
    const uint64_t* p = bits(d);
    for (int r = 0; r < o_.rows; ++r)
      for (int c = 0; c < o_.cols; ++c) {
        uint16_t& v = out[static_cast<size_t>(r * o_.cols + c)];
        v = static_cast<uint16_t>((v << 1) | ((p[r * wpr_ + c / 64] >> (c % 64)) & 1));
      }
  }
  charge_controller(o_.timing.scan_dreg_per_row_us * o_.rows * static_cast<double>(planes.size()));
  return out;
}

// ----------------------------------------------------------------- state ---

std::vector<float> Device::analog(Reg a) const {
  check_analog_readable(a, "analog");
  const float* p = plane(analog_plane_of(a));
  std::vector<float> v(static_cast<size_t>(o_.rows) * o_.cols);
  for (int r = 0; r < o_.rows; ++r) std::copy_n(p + at(r, 0), o_.cols, v.data() + r * o_.cols);
  return v;
}

std::vector<uint8_t> Device::digital(Reg d) const {
  check_dreg(d, "digital", false);
  std::vector<uint8_t> v(static_cast<size_t>(o_.rows) * o_.cols);
  for (int r = 0; r < o_.rows; ++r)
    for (int c = 0; c < o_.cols; ++c) v[static_cast<size_t>(r * o_.cols + c)] = digital_at(d, r, c);
  return v;
}

void Device::set_analog(Reg a, std::span<const float> v) {
  check_analog_readable(a, "set_analog");
  if (v.size() != static_cast<size_t>(o_.rows) * o_.cols) throw std::invalid_argument("set_analog: wrong size");
  float* p = plane(analog_plane_of(a));
  for (int r = 0; r < o_.rows; ++r)
    for (int c = 0; c < o_.cols; ++c)
      p[at(r, c)] = std::clamp(v[static_cast<size_t>(r * o_.cols + c)], o_.analog_min, o_.analog_max);
}

void Device::set_digital(Reg d, std::span<const uint8_t> v) {
  check_dreg(d, "set_digital", false);
  if (v.size() != static_cast<size_t>(o_.rows) * o_.cols) throw std::invalid_argument("set_digital: wrong size");
  uint64_t* p = bits(d);
  std::fill_n(p, bits_size_, 0);
  for (int r = 0; r < o_.rows; ++r)
    for (int c = 0; c < o_.cols; ++c)
      if (v[static_cast<size_t>(r * o_.cols + c)]) p[r * wpr_ + c / 64] |= uint64_t{1} << (c % 64);
  if (d == Reg::FLAG) flag_changed();
}

float Device::analog_at(Reg a, int r, int c) const {
  check_analog_readable(a, "analog_at");
  return plane(analog_plane_of(a))[at(r, c)];
}

bool Device::digital_at(Reg d, int r, int c) const {
  return ((bits(d)[r * wpr_ + c / 64] >> (c % 64)) & 1) != 0;
}

}  // namespace fpsp
