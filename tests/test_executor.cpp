// The cache-friendly wavefront executor must give exactly what running the
// ICWs one after the other gives. Random runs of bus/bus2/bus3/rpix/nop with
// neighbour operands, and the where() that may end a run, on arrays tall
// enough to take the wavefront path, against the plain row-by-row path
// (threads = 2) and the scalar reference.
#include <catch2/catch.hpp>

#include <map>
#include <random>

#include "exec_analog.hpp"
#include "fpsp/device.hpp"
#include "fpsp/image.hpp"
#include "fpsp/kernel.hpp"
#include "reference.hpp"

namespace {
using fpsp::Reg;

fpsp::Program random_program(std::mt19937& rng, int n) {
  const Reg dsts[] = {Reg::A, Reg::B, Reg::C, Reg::D, Reg::E, Reg::F, Reg::NEWS, Reg::XN, Reg::XE, Reg::XS, Reg::XW};
  const Reg srcs[] = {Reg::A, Reg::B, Reg::C, Reg::D, Reg::E, Reg::F, Reg::NEWS,
                      Reg::XN, Reg::XE, Reg::XS, Reg::XW, Reg::PIX};
  fpsp::Kernel k("random");
  std::uniform_int_distribution<int> pick_d(0, 10), pick_s(0, 11), pick_op(0, 11), pick_n(0, 4);
  int made = 0;
  while (made < n) {
    const int op = pick_op(rng);
    std::vector<fpsp::Arg> args;
    const char* name = "bus";
    if (op == 0) {
      name = "rpix";
    } else if (op == 1) {
      name = "nop";
    } else if (op == 10) {
      // where() and all() split the wavefront runs and gate the writes
      // between them: what a run may treat as dead depends on them.
      name = "where";
      args = {fpsp::Arg::reg(srcs[pick_s(rng)]), fpsp::Arg::reg(srcs[pick_s(rng)])};
    } else if (op == 11) {
      name = "all";
    } else if (op == 2) {
      name = "bus2";
      args = {fpsp::Arg::reg(dsts[pick_d(rng)]), fpsp::Arg::reg(dsts[pick_d(rng) % 6]), fpsp::Arg::reg(srcs[pick_s(rng)])};
    } else if (op == 3) {
      name = "bus3";
      args = {fpsp::Arg::reg(dsts[pick_d(rng) % 7]), fpsp::Arg::reg(dsts[pick_d(rng) % 6]),
              fpsp::Arg::reg(dsts[pick_d(rng) % 6]), fpsp::Arg::reg(srcs[pick_s(rng)])};
    } else {
      args.push_back(fpsp::Arg::reg(dsts[pick_d(rng)]));
      for (int j = pick_n(rng); j > 0; --j) args.push_back(fpsp::Arg::reg(srcs[pick_s(rng)]));
    }
    try {
      k.call(name, args, {"random", made + 1, 1});
      ++made;
    } catch (const fpsp::KernelError&) {
      // An operand combination the bus does not allow: draw again.
    }
  }
  return k.finish();
}
// Random sequences of the 2-ICW analog macros: they give the fused pairs
// (second ICW reading the first's NEWS at the same PE, with NEWS dead or read
// later, the first reading the second's destination ahead or behind).
fpsp::Program random_macros(std::mt19937& rng, int n) {
  using namespace fpsp::regs;
  const Reg regs[] = {A, B, C, D, E, F};
  const fpsp::Dir dirs[] = {east, west, north, south};
  std::uniform_int_distribution<int> pick(0, 5), pick_dir(0, 3), pick_m(0, 11);
  fpsp::Kernel k("macros");
  int made = 0;
  while (made < n) {
    const Reg y = regs[pick(rng)], x0 = regs[pick(rng)], x1 = regs[pick(rng)], x2 = regs[pick(rng)];
    const fpsp::Dir d1 = dirs[pick_dir(rng)], d2 = dirs[pick_dir(rng)];
    try {
      switch (pick_m(rng)) {
        case 0: k.mov(y, x0); break;
        case 1: k.add(y, x0, x1); break;
        case 2: k.sub(y, x0, x1); break;
        case 3: k.neg(y, x0); break;
        case 4: k.movx(y, x0, d1); break;
        case 5: k.addx(y, x0, x1, d1); break;
        case 6: k.subx(y, x0, d1, x1); break;
        case 7: k.sub2x(y, x0, d1, d2, x1); break;
        case 8: k.get_image(y, x0); break;
        case 9: k.divq(y, x0); break;
        case 10: k.add(y, x0, x1, x2); break;  // a third source: the fused sum's order matters
        default: k.bus(NEWS, x0); break;  // leaves NEWS live for the next macro's pair
      }
      ++made;
    } catch (const fpsp::KernelError&) {
      // e.g. sub(B, A, B): not a valid expansion; draw again.
    }
  }
  return k.finish();
}

// A rows x cols device whose A, C, D and NEWS hold uniform values in
// [-bound, bound] drawn from `seed`.
fpsp::Device random_device(int rows, int cols, float bound, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-bound, bound);
  fpsp::DeviceOptions o;
  o.rows = rows;
  o.cols = cols;
  fpsp::Device dev(o);
  for (Reg r : {Reg::A, Reg::C, Reg::D, Reg::NEWS}) {
    std::vector<float> v(static_cast<size_t>(rows) * static_cast<size_t>(cols));
    for (auto& x : v) x = u(rng);
    dev.set_analog(r, v);
  }
  return dev;
}

void compare_paths(const fpsp::Program& p, int rows, int cols, std::mt19937& rng, int trial) {
  std::uniform_real_distribution<float> u(-100, 100);
  fpsp::DeviceOptions o1;
  o1.rows = rows;
  o1.cols = cols;
  fpsp::DeviceOptions o2 = o1;
  o2.threads = 2;
  fpsp::Device wave(o1), plain(o2);
  for (Reg r : {Reg::A, Reg::B, Reg::C, Reg::D, Reg::E, Reg::F, Reg::NEWS}) {
    std::vector<float> v(static_cast<size_t>(rows) * cols);
    for (auto& x : v) x = u(rng);
    wave.set_analog(r, v);
    plain.set_analog(r, v);
  }
  const fpsp::Image8 img = fpsp::builtin_image(rows, cols);
  wave.expose(img);
  plain.expose(img);
  ref::State ref = ref::from_device(wave);
  wave.run(p);
  plain.run(p);
  ref.run(p);
  for (Reg r : {Reg::A, Reg::B, Reg::C, Reg::D, Reg::E, Reg::F, Reg::NEWS, Reg::PIX}) {
    INFO("trial " << trial << " register " << fpsp::reg_name(r) << "\n" << fpsp::disassemble(p));
    const auto a = wave.analog(r), b = plain.analog(r), c = ref.A(r);
    REQUIRE(a == b);
    for (size_t i = 0; i < a.size(); ++i) REQUIRE(a[i] == Approx(c[i]).margin(1e-3));
  }
  // A where() that ends a run executes inside its wavefront.
  INFO("trial " << trial << " FLAG\n" << fpsp::disassemble(p));
  REQUIRE(wave.digital(Reg::FLAG) == plain.digital(Reg::FLAG));
  REQUIRE(wave.digital(Reg::FLAG) == ref.D(Reg::FLAG));
}
}  // namespace

TEST_CASE("executor: fused transfer pairs equal in-order execution", "[executor]") {
  std::mt19937 rng(99);
  for (int trial = 0; trial < 20; ++trial) compare_paths(random_macros(rng, 12 + trial), 48 + trial % 5, 70, rng, trial);
}

TEST_CASE("executor: the wavefront path equals in-order execution", "[executor]") {
  std::mt19937 rng(2024);
  for (int trial = 0; trial < 12; ++trial) {
    const int rows = trial % 3 == 0 ? 64 : 40 + trial, cols = trial % 2 ? 77 : 64;
    compare_paths(random_program(rng, 30 + trial * 5), rows, cols, rng, trial);
  }
}

TEST_CASE("executor: a value overwritten only under a partial FLAG is still stored", "[executor]") {
  // bus(NEWS, A); bus(B, NEWS) run as one fused pass; NEWS is written again
  // after where(), where FLAG may be 0, so the first NEWS must reach memory.
  using namespace fpsp::regs;
  const fpsp::Program p = fpsp::record("gated_kill", [](fpsp::Kernel& k) {
    k.bus(NEWS, A);
    k.bus(B, NEWS);
    k.where(C);
    k.bus(NEWS, D);
    k.all();
  });
  fpsp::Device dev = random_device(64, 64, 100.0f, 3);
  const auto a = dev.analog(A), c = dev.analog(C), d = dev.analog(D);
  dev.run(p);
  const auto news = dev.analog(NEWS);
  for (size_t i = 0; i < news.size(); ++i) REQUIRE(news[i] == (c[i] > 0 ? -d[i] : -a[i]));
}

TEST_CASE("executor: a fused pair adds its sources in program order", "[executor]") {
  // bus(E, NEWS); bus(NEWS, x, y, z) with E among x, y, z. In order the sum is
  // (x + y) + z; other associations round differently. Both were fuzz_kernel_text
  // findings: a fused pass that added a third-source E first, E + (C + D), and
  // one that added a first-source E to the sum of the others, E + (C + D) for
  // (E + C) + D. The first ICW reads NEWS in the last case, so the pass takes
  // its blocked path; 70 columns leave a tail after the blocks of 16.
  using namespace fpsp::regs;
  struct Case {
    const char* name;
    Reg x, y, z;
  };
  for (const Case& cs : {Case{"third", C, D, E}, Case{"first", E, C, D}, Case{"second", C, E, D}}) {
    for (const bool reads_ahead : {false, true}) {
      const fpsp::Program p = fpsp::record(cs.name, [&](fpsp::Kernel& k) {
        if (reads_ahead) k.bus(E, NEWS);  // the first ICW reads NEWS, which the second writes
        else k.bus(E, A);
        k.bus(NEWS, cs.x, cs.y, cs.z);
        k.bus(F, NEWS);
      });
      fpsp::Device dev = random_device(64, 70, 40.0f, 5);  // sums stay inside the analog range
      std::map<Reg, std::vector<float>> in;
      for (Reg r : {A, C, D, NEWS}) in[r] = dev.analog(r);
      in[E] = in[reads_ahead ? NEWS : A];
      for (float& v : in[E]) v = -v;  // what bus(E, ...) leaves in E
      const auto at = [&](Reg r, size_t i) { return in.at(r)[i]; };
      dev.run(p);
      const auto f = dev.analog(F);
      int order_matters = 0;
      INFO(cs.name << " source is E; first ICW reads NEWS: " << reads_ahead << "\n" << fpsp::disassemble(p));
      for (size_t i = 0; i < f.size(); ++i) {
        const float x = at(cs.x, i), y = at(cs.y, i), z = at(cs.z, i);
        REQUIRE(f[i] == (x + y) + z);
        order_matters += (x + (y + z)) != (x + y) + z;
      }
      // The inputs are such that the association changes some sums (else this
      // test could not tell the orders apart).
      REQUIRE(order_matters > 0);
    }
  }
}

TEST_CASE("executor: where() sets the same bits on every instruction set the CPU has", "[executor]") {
  // The device runs only the best one, so on an AVX-512 machine the AVX2 and
  // baseline loops would otherwise go untested. Widths cover a partial vector,
  // a partial word and several words; rows are `stride` floats apart.
  using fpsp::detail::Isa;
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(-1, 1);
  int run = 0;
  for (Isa isa : {Isa::Baseline, Isa::Avx2, Isa::Avx512}) {
    if (!fpsp::detail::cpu_has(isa)) continue;
    ++run;
    for (int n : {1, 5, 16, 63, 64, 65, 77, 130, 256})
      for (int nsrc = 1; nsrc <= 3; ++nsrc) {
        constexpr int rows = 5;
        constexpr long stride = 272;
        const int words = (n + 63) / 64;
        std::vector<float> planes[3];
        const float* src[3];
        for (int j = 0; j < 3; ++j) {
          planes[j].resize(static_cast<size_t>(rows * stride));
          for (float& x : planes[j]) x = u(rng);
          src[j] = planes[j].data();
        }
        std::vector<uint64_t> want(static_cast<size_t>(rows * words), 0), got(want.size(), ~uint64_t{0});
        for (int r = 0; r < rows; ++r)
          for (int c = 0; c < n; ++c) {
            float sum = src[0][r * stride + c];  // in the loops' order
            for (int j = 1; j < nsrc; ++j) sum += src[j][r * stride + c];
            if (sum > 0) want[static_cast<size_t>(r * words + c / 64)] |= uint64_t{1} << (c % 64);
          }
        fpsp::detail::where_rows(src, nsrc, rows, n, stride, got.data(), words, isa);
        INFO("isa " << static_cast<int>(isa) << " width " << n << " sources " << nsrc);
        REQUIRE(got == want);
      }
  }
  WARN(run << " of 3 instruction sets of where() checked on this CPU");
  REQUIRE(run >= 1);
}
