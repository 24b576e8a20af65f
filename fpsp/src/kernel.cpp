#include "fpsp/kernel.hpp"

#include <algorithm>
#include <sstream>

namespace fpsp {

KernelError::KernelError(std::string k, std::string w, std::string c, std::string r)
    : std::runtime_error("kernel '" + k + "'" + (c.empty() ? "" : ", " + c) +
                         (w.empty() ? "" : " at " + w) + ": " + r),
      kernel(std::move(k)), where(std::move(w)), call(std::move(c)), rule(std::move(r)) {}

std::string format_arg(const Arg& a) {
  switch (a.kind) {
    case Arg::Kind::Reg: return std::string(reg_name(a.as_reg()));
    case Arg::Kind::Dir: return dir_name(a.as_dir());
    case Arg::Kind::Int: return std::to_string(a.value);
  }
  return "?";
}

CallSite CallSite::from(const std::source_location& loc) {
  return {loc.file_name(), static_cast<int>(loc.line()), static_cast<int>(loc.column())};
}

std::vector<Arg> Kernel::regs(std::initializer_list<Reg> rs) {
  std::vector<Arg> v;
  for (Reg r : rs)
    if (r != Reg::None) v.push_back(Arg::reg(r));
  return v;
}

Kernel::Kernel(std::string name, int store_icws) : name_(std::move(name)), store_icws_(store_icws) {}

void Kernel::fail(const std::string& rule) const { throw KernelError(name_, where_text_, call_text_, rule); }

void Kernel::warn(const std::string& msg) {
  warnings_.push_back("kernel '" + name_ + "', " + call_text_ + " at " + where_text_ + ": " + msg);
}

// ---------------------------------------------------------------- macros ---

// Emits natives and nested macros from inside a macro expansion.
struct MacroEmit {
  Kernel& k;
  void op(Op o, std::initializer_list<Reg> rs) {
    std::vector<Arg> a = Kernel::regs(rs);
    k.emit_native(native_info(o), a);
  }
  void ops(Op o, std::span<const Arg> a) { k.emit_native(native_info(o), a); }
  void macro(std::string_view name, std::initializer_list<Arg> args) {
    for (const MacroInfo& m : macro_table())
      if (m.name == name && m.sig.size() == args.size()) {
        std::vector<Arg> a(args);
        k.run_macro(m, a);
        return;
      }
    throw std::logic_error("macro table has no " + std::string(name));
  }
};

namespace {

constexpr Reg T = Reg::NEWS;
constexpr std::array<Reg, 2> kNoTemps{Reg::None, Reg::None};
constexpr std::array<Reg, 2> kNews{Reg::NEWS, Reg::None};
constexpr std::array<Reg, 2> kR0{Reg::R0, Reg::None};
constexpr std::array<Reg, 2> kR0R12{Reg::R0, Reg::R12};

Reg r(std::span<const Arg> a, size_t i) { return a[i].as_reg(); }
Dir d(std::span<const Arg> a, size_t i) { return a[i].as_dir(); }
Reg xopp(Dir dir) { return neighbour_reg(opposite(dir)); }

void gauss_like(Kernel& k, std::span<const Arg> a, Op blur_op) {
  MacroEmit e{k};
  e.op(Op::blurset, {});
  e.op(blur_op, {T, r(a, 1)});
  e.op(blur_op, {r(a, 0), T});
  for (int i = 1; i < a[2].value; ++i) {
    e.op(blur_op, {T, r(a, 0)});
    e.op(blur_op, {r(a, 0), T});
  }
}

void newsblur_like(Kernel& k, std::span<const Arg> a, std::initializer_list<Reg> nbrs) {
  MacroEmit e{k};
  for (int i = 0; i < a[2].value; ++i) {
    e.op(Op::bus, {T, i == 0 ? r(a, 1) : r(a, 0)});
    std::vector<Arg> args{Arg::reg(r(a, 0))};
    for (Reg n : nbrs) args.push_back(Arg::reg(n));
    MacroEmit{k}.ops(Op::bus, args);
  }
}

constexpr MacroInfo kMacros[] = {
    {"res", "y", "2", "a := 0", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T});
       e.op(Op::bus, {r(a, 0), T});
     }},
    {"res", "yy", "3", "a, b := 0", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T});
       e.op(Op::bus, {r(a, 0), T});
       e.op(Op::bus, {r(a, 1), T});
     }},
    {"mov", "yx", "2", "y := x", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T, r(a, 1)});
       e.op(Op::bus, {r(a, 0), T});
     }},
    {"mov", "yxd", "2", "y := x_dir (old form of movx)", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit{k}.macro("movx", {a[0], a[1], a[2]});
     }},
    {"add", "yxx", "2", "y := x0 + x1", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T, r(a, 1), r(a, 2)});
       e.op(Op::bus, {r(a, 0), T});
     }},
    {"add", "yxxx", "2", "y := x0 + x1 + x2", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T, r(a, 1), r(a, 2), r(a, 3)});
       e.op(Op::bus, {r(a, 0), T});
     }},
    {"sub", "yxx", "2", "y := x0 - x1", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T, r(a, 1)});
       e.op(Op::bus, {r(a, 0), T, r(a, 2)});
     }},
    {"neg", "yx", "2", "y := -x", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T});
       e.op(Op::bus, {r(a, 0), T, r(a, 1)});
     }},
    {"abs", "yx", "6", "y := |x|", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T});
       e.op(Op::bus, {r(a, 0), T, r(a, 1)});
       e.op(Op::bus, {T, r(a, 1)});
       e.op(Op::where, {r(a, 1)});
       e.op(Op::bus, {r(a, 0), T});
       e.op(Op::all, {});
     }},
    {"divq", "yx", "2", "y := x / 2", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus2, {r(a, 0), T, r(a, 1)});
       e.op(Op::bus, {r(a, 0), T});
     }},
    {"div", "yyy", "5", "y0 := y2 / 2; y1 := -y2 / 2; y2 := y2", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       const Reg y0 = r(a, 0), y1 = r(a, 1), y2 = r(a, 2);
       e.op(Op::bus2, {y0, y1, y2});
       e.op(Op::bus, {T, y2, y1});
       e.op(Op::bus, {y2, T, y0});
       e.op(Op::bus2, {y0, y1, y2});
       e.op(Op::bus, {y0, y1});
     }},
    {"div", "yyyx", "5", "y0 := x / 2; y1 := -x / 2; y2 := x", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       const Reg y0 = r(a, 0), y1 = r(a, 1), y2 = r(a, 2), x = r(a, 3);
       e.op(Op::bus2, {y0, y1, x});
       e.op(Op::bus, {T, x, y1});
       e.op(Op::bus, {y2, T, y0});
       e.op(Op::bus2, {y0, y1, y2});
       e.op(Op::bus, {y0, y1});
     }},
    {"diva", "yyy", "5", "y0 := y0 / 2; y1, y2 clobbered", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       const Reg y0 = r(a, 0), y1 = r(a, 1), y2 = r(a, 2);
       e.op(Op::bus2, {y1, y2, y0});
       e.op(Op::bus, {T, y1, y0});
       e.op(Op::bus, {y0, T, y2});
       e.op(Op::bus2, {y1, y2, y0});
       e.op(Op::bus, {y0, y1});
     }},
    {"movx", "yxd", "2", "y := x_dir", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {xopp(d(a, 2)), r(a, 1)});
       e.op(Op::bus, {r(a, 0), T});
     }},
    {"mov2x", "yxdd", "2", "y := x_d1_d2 (valid only while FLAG is all 1)", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {xopp(d(a, 2)), r(a, 1)});
       e.op(Op::bus, {r(a, 0), neighbour_reg(d(a, 3))});
     }},
    {"addx", "yxxd", "2", "y := x0_dir + x1_dir", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {xopp(d(a, 3)), r(a, 1), r(a, 2)});
       e.op(Op::bus, {r(a, 0), T});
     }},
    {"add2x", "yxxdd", "2", "y := x0_d1_d2 + x1_d1_d2", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {xopp(d(a, 3)), r(a, 1), r(a, 2)});
       e.op(Op::bus, {r(a, 0), neighbour_reg(d(a, 4))});
     }},
    {"subx", "yxdx", "2", "y := x0_dir - x1", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {xopp(d(a, 2)), r(a, 1)});
       e.op(Op::bus, {r(a, 0), T, r(a, 3)});
     }},
    {"sub2x", "yxddx", "2", "y := x0_d1_d2 - x1", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {xopp(d(a, 2)), r(a, 1)});
       e.op(Op::bus, {r(a, 0), neighbour_reg(d(a, 3)), r(a, 4)});
     }},
    {"get_image", "y", "5", "y := half-range image [0, 127]; PIX reset", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T, Reg::PIX});
       e.op(Op::rpix, {});
       e.op(Op::rpix, {});
       e.op(Op::nop, {});
       e.op(Op::bus, {r(a, 0), T, Reg::PIX});
     }},
    {"get_image", "yy", "6", "y := full-range image [-128, 127]; h := negative half-range; PIX reset",
     kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T, Reg::PIX});
       e.op(Op::bus, {r(a, 1), Reg::PIX});
       e.op(Op::rpix, {});
       e.op(Op::rpix, {});
       e.op(Op::nop, {});
       e.op(Op::bus, {r(a, 0), r(a, 1), T, Reg::PIX});
     }},
    {"respix", "", "3", "reset PIX", kNoTemps,
     [](Kernel& k, std::span<const Arg>) {
       MacroEmit e{k};
       e.op(Op::rpix, {});
       e.op(Op::rpix, {});
       e.op(Op::nop, {});
     }},
    {"respix", "y", "5", "reset PIX, keep its reset level in y", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::rpix, {});
       e.op(Op::rpix, {});
       e.op(Op::nop, {});
       e.op(Op::bus, {T, Reg::PIX});
       e.op(Op::bus, {r(a, 0), T});
     }},
    {"getpix", "yx", "2", "y := half-range image given the reset level", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {T, Reg::PIX});
       e.op(Op::bus, {r(a, 0), T, r(a, 1)});
     }},
    {"getpix", "yyx", "3", "y := full-range, h := half-range image given the reset level", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::bus, {r(a, 1), Reg::PIX});
       e.op(Op::bus, {T, Reg::PIX});
       e.op(Op::bus, {r(a, 0), r(a, 1), T, r(a, 2)});
     }},
    {"gauss", "yxi", "1 + 2 it", "y := x blurred (needs R1, R2)", kNews,
     [](Kernel& k, std::span<const Arg> a) { gauss_like(k, a, Op::blur); }},
    {"gaussh", "yxi", "1 + 2 it", "y := x blurred horizontally (needs R2)", kNews,
     [](Kernel& k, std::span<const Arg> a) { gauss_like(k, a, Op::blurh); }},
    {"gaussv", "yxi", "1 + 2 it", "y := x blurred vertically (needs R1)", kNews,
     [](Kernel& k, std::span<const Arg> a) { gauss_like(k, a, Op::blurv); }},
    {"newsblur", "yxi", "2 it", "y := sum of the four neighbours of x, it times", kNews,
     [](Kernel& k, std::span<const Arg> a) {
       newsblur_like(k, a, {Reg::XE, Reg::XW, Reg::XN, Reg::XS});
     }},
    {"newsblurh", "yxi", "2 it", "y := sum of the east and west neighbours of x, it times", kNews,
     [](Kernel& k, std::span<const Arg> a) { newsblur_like(k, a, {Reg::XE, Reg::XW}); }},
    {"newsblurv", "yxi", "2 it", "y := sum of the north and south neighbours of x, it times", kNews,
     [](Kernel& k, std::span<const Arg> a) { newsblur_like(k, a, {Reg::XN, Reg::XS}); }},
    {"NOT", "l", "2", "Rl := NOT Rl", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::NOT, {Reg::R0, r(a, 0)});
       e.op(Op::MOV, {r(a, 0), Reg::R0});
     }},
    {"OR", "lr", "2", "Rl := Rl OR Rx", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::OR, {Reg::R0, r(a, 0), r(a, 1)});
       e.op(Op::MOV, {r(a, 0), Reg::R0});
     }},
    {"NOR", "lr", "2", "Rl := Rl NOR Rx", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::NOR, {Reg::R0, r(a, 0), r(a, 1)});
       e.op(Op::MOV, {r(a, 0), Reg::R0});
     }},
    {"DNEWS", "lrDi", "3", "Ra := OR of Rx over the directions in dir; sets R1..R4", kNoTemps,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::CLR, {Reg::R1, Reg::R2, Reg::R3, Reg::R4});
       std::vector<Arg> enables;
       for (Dir one : {Dir::south, Dir::west, Dir::north, Dir::east})
         if (has(d(a, 2), one)) enables.push_back(Arg::reg(direction_enable(one)));
       e.ops(Op::SET, enables);
       e.op(a[3].value ? Op::DNEWS1 : Op::DNEWS0, {r(a, 0), r(a, 1)});
     }},
    {"PROP0", "", "2", "flood R12 through R0 along R1..R4, border 0", kNoTemps,
     [](Kernel& k, std::span<const Arg>) {
       MacroEmit e{k};
       e.op(Op::PROP_R, {});
       e.op(Op::PROP_0, {});
     }},
    {"PROP1", "", "2", "flood R12 through R0 along R1..R4, border 1", kNoTemps,
     [](Kernel& k, std::span<const Arg>) {
       MacroEmit e{k};
       e.op(Op::PROP_R, {});
       e.op(Op::PROP_1, {});
     }},
    {"AND", "lrr", "4", "Ra := Rx AND Ry; R0 := NOT Ry; R12 := NOT Rx", kR0R12,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::SET, {Reg::R0});
       e.op(Op::NOT, {Reg::R12, r(a, 1)});
       e.op(Op::NOT, {Reg::R0, r(a, 2)});
       e.op(Op::NOR, {r(a, 0), Reg::R0, Reg::R12});
     }},
    {"NAND", "lrr", "4", "Ra := NOT (Rx AND Ry); R0 := NOT Ry; R12 := NOT Rx", kR0R12,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::SET, {Reg::R0});
       e.op(Op::NOT, {Reg::R12, r(a, 1)});
       e.op(Op::NOT, {Reg::R0, r(a, 2)});
       e.op(Op::OR, {r(a, 0), Reg::R0, Reg::R12});
     }},
    {"ANDX", "llr", "3", "Ra := Rb AND Rx; Rb := NOT Rx; R0 := NOT Rb", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::NOT, {Reg::R0, r(a, 1)});
       e.op(Op::NOT, {r(a, 1), r(a, 2)});
       e.op(Op::NOR, {r(a, 0), Reg::R0, r(a, 1)});
     }},
    {"NANDX", "llr", "3", "Ra := NOT (Rb AND Rx); Rb := NOT Rx; R0 := NOT Rb", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::NOT, {Reg::R0, r(a, 1)});
       e.op(Op::NOT, {r(a, 1), r(a, 2)});
       e.op(Op::OR, {r(a, 0), Reg::R0, r(a, 1)});
     }},
    {"IMP", "lrr", "2", "Rl := Rx OR NOT Ry", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::NOT, {Reg::R0, r(a, 2)});
       e.op(Op::OR, {r(a, 0), r(a, 1), Reg::R0});
     }},
    {"NIMP", "lrr", "2", "Rl := NOT Rx AND Ry", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::NOT, {Reg::R0, r(a, 2)});
       e.op(Op::NOR, {r(a, 0), r(a, 1), Reg::R0});
     }},
    {"XORX", "llr", "6", "Rl := Rx XOR Ry; Rx clobbered", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       const Reg rl = r(a, 0), rx = r(a, 1), ry = r(a, 2);
       e.op(Op::NOT, {Reg::R0, ry});
       e.op(Op::NOR, {rl, rx, Reg::R0});
       e.op(Op::NOT, {Reg::R0, rx});
       e.op(Op::NOR, {rx, ry, Reg::R0});
       e.macro("OR", {Arg::reg(rl), Arg::reg(rx)});
     }},
    {"MUX", "lrrr", "5", "Rl := Rx ? Ry : Rz", kR0R12,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::SET, {Reg::R0});
       e.op(Op::MOV, {Reg::R12, r(a, 3)});
       e.op(Op::MOV, {Reg::R0, r(a, 1)});
       e.op(Op::MOV, {Reg::R12, r(a, 2)});
       e.op(Op::MOV, {r(a, 0), Reg::R12});
     }},
    {"CLR_IF", "lr", "2", "Rl := 0 where Rx", kR0,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::NOT, {Reg::R0, r(a, 0)});
       e.op(Op::NOR, {r(a, 0), Reg::R0, r(a, 1)});
     }},
    {"REFRESH", "l", "2", "refresh Rl", kNoTemps,
     [](Kernel& k, std::span<const Arg> a) {
       MacroEmit e{k};
       e.op(Op::REFRESH_R, {r(a, 0)});
       e.op(Op::REFRESH_L, {r(a, 0)});
     }},
};

bool coarse_match(char sig, Arg::Kind kind) {
  switch (sig) {
    case 'y': case 'x': case 'l': case 'r': return kind == Arg::Kind::Reg;
    case 'd': case 'D': return kind == Arg::Kind::Dir;
    case 'i': return kind == Arg::Kind::Int;
  }
  return false;
}

bool is_news_group(Reg r) { return r == Reg::NEWS || is_neighbour(r); }

}  // namespace

std::span<const MacroInfo> macro_table() { return kMacros; }

// ------------------------------------------------------------- recording ---

void Kernel::call(std::string_view name, std::span<const Arg> args, const CallSite& site) {
  if (depth_ == 0) {
    call_text_ = std::string(name) + "(";
    for (size_t i = 0; i < args.size(); ++i) call_text_ += (i ? ", " : "") + format_arg(args[i]);
    call_text_ += ")";
    where_text_ = site.file + ":" + std::to_string(site.line);
    origins_.push_back({call_text_, site.file, site.line, site.column});
  }
  // SDK default arguments (spec section 4): gauss*(y, x, it = 3),
  // newsblur*(y, x, it = 1), DNEWS(Ra, Rx, dir, boundary = 0). The C++
  // wrappers supply them; calls by name (the text form) get them here.
  std::vector<Arg> with_default;
  {
    int dflt = -1;
    if (name == "gauss" || name == "gaussh" || name == "gaussv") dflt = 3;
    if (name == "newsblur" || name == "newsblurh" || name == "newsblurv") dflt = 1;
    if (name == "DNEWS") dflt = 0;
    if (dflt >= 0 && args.size() + 1 == (name == "DNEWS" ? 4u : 3u)) {
      with_default.assign(args.begin(), args.end());
      with_default.push_back(Arg::num(dflt));
      args = with_default;
    }
  }
  bool named_macro = false;
  for (const MacroInfo& m : kMacros) {
    if (m.name != name) continue;
    named_macro = true;
    if (m.sig.size() != args.size()) continue;
    bool ok = true;
    for (size_t i = 0; i < args.size() && ok; ++i) ok = coarse_match(m.sig[i], args[i].kind);
    if (!ok) continue;
    run_macro(m, args);
    return;
  }
  if (const NativeInfo* n = find_native(name)) {
    for (const Arg& a : args)
      if (a.kind != Arg::Kind::Reg) fail(std::string(name) + " takes registers only, got " + format_arg(a));
    emit_native(*n, args);
    return;
  }
  if (named_macro) {
    std::string forms;
    for (const MacroInfo& m : kMacros)
      if (m.name == name) forms += (forms.empty() ? "" : ", ") + std::to_string(m.sig.size());
    fail("no form of " + std::string(name) + " takes these arguments (forms take " + forms + ")");
  }
  fail("unknown instruction or macro '" + std::string(name) + "'");
}

void Kernel::check_macro_args(const MacroInfo& m, std::span<const Arg> args) const {
  const std::string mname(m.name);
  for (size_t i = 0; i < args.size(); ++i) {
    const Arg& a = args[i];
    const std::string pos = "argument " + std::to_string(i + 1) + " of " + mname;
    const char s = m.sig[i];
    if (s == 'd') {
      if (!is_single(a.as_dir())) fail(pos + " must be one direction, got " + format_arg(a));
      continue;
    }
    if (s == 'D') {
      if (a.value < 1 || a.value > 15) fail(pos + " must be a non-empty direction set");
      continue;
    }
    if (s == 'i') {
      const bool boundary = (m.name == "DNEWS");
      if (boundary && a.value != 0 && a.value != 1) fail(pos + " (boundary) must be 0 or 1");
      if (!boundary && a.value < 1) fail(pos + " (iterations) must be at least 1");
      // Each iteration records at least one ICW: more than the store holds can
      // never fit, and recording billions of them first would exhaust memory.
      if (!boundary && a.value > store_icws_)
        fail(pos + " (iterations) must be at most " + std::to_string(store_icws_) + ", the program store's size");
      continue;
    }
    const Reg rg = a.as_reg();
    for (Reg t : m.temps)
      if (t != Reg::None && rg == t)
        fail(std::string(reg_name(rg)) + " is the temporary of " + mname + " and cannot be its argument");
    if (m.name == "DNEWS" && rg >= Reg::R1 && rg <= Reg::R4)
      fail(std::string(reg_name(rg)) + " cannot be an argument of DNEWS, which rewrites R1..R4");
    switch (s) {
      case 'y':
        if (is_neighbour(rg)) fail("neighbour register " + std::string(reg_name(rg)) + " is not allowed in " + mname);
        if (rg == Reg::PIX || rg == Reg::IN) fail(pos + " writes the read-only register " + std::string(reg_name(rg)));
        if (!is_analog(rg)) fail(pos + " must be an analog register A-F, got " + std::string(reg_name(rg)));
        break;
      case 'x':
        if (is_neighbour(rg)) fail("neighbour register " + std::string(reg_name(rg)) + " is not allowed in " + mname);
        if (!is_analog(rg)) fail(pos + " must be an analog register, got " + std::string(reg_name(rg)));
        break;
      case 'l':
        if (rg == Reg::FLAG || rg == Reg::SELECT || rg == Reg::RECT)
          fail(pos + " writes the read-only register " + std::string(reg_name(rg)));
        if (!is_dreg(rg)) fail(pos + " must be a DREG R0-R12, got " + std::string(reg_name(rg)));
        break;
      case 'r':
        if (!is_digital(rg)) fail(pos + " must be a digital register, got " + std::string(reg_name(rg)));
        break;
    }
  }
}

void Kernel::run_macro(const MacroInfo& m, std::span<const Arg> args) {
  check_macro_args(m, args);
  const uint32_t here = static_cast<uint32_t>(origins_.size());  // origin index + 1
  const bool top = depth_ == 0;
  if (top) {
    top_macro_ = &m;
    macro_wrote_ = {};
    if ((m.name == "mov2x" || m.name == "add2x" || m.name == "sub2x") && flag_partial_)
      warn(std::string(m.name) + " is only valid while FLAG is all 1, but " +
           origins_[flag_partial_ - 1].call + " at line " + std::to_string(origins_[flag_partial_ - 1].line) +
           " may have cleared it (call all() first)");
  }
  ++depth_;
  m.expand(*this, args);
  --depth_;
  if (top) {
    if (macro_wrote_[0]) clobbered_news_ = here;
    if (macro_wrote_[1]) clobbered_r0_ = here;
    if (macro_wrote_[2]) clobbered_r12_ = here;
    if (m.name == "DNEWS") dnews_dirs_ = here;
    top_macro_ = nullptr;
  }
}

void Kernel::emit_native(const NativeInfo& n, std::span<const Arg> args) {
  const std::string nname(n.name);
  const int nargs = static_cast<int>(args.size());
  int ndst, nsrc;
  if (n.src_kind == Operand::None) {
    ndst = nargs;
    nsrc = 0;
    if (ndst < n.dst_min || ndst > n.dst_max)
      fail(nname + " takes " + std::to_string(n.dst_min) + (n.dst_max > n.dst_min ? " to " + std::to_string(n.dst_max) : "") +
           " operands, got " + std::to_string(nargs));
  } else {
    ndst = n.dst_max;
    nsrc = nargs - ndst;
    if (nsrc < n.src_min || nsrc > n.src_max)
      fail(nname + " takes " + std::to_string(n.src_min) + (n.src_max > n.src_min ? " to " + std::to_string(n.src_max) : "") +
           " sources" + (ndst ? " after " + std::to_string(ndst) + " destination(s)" : "") + ", got " +
           std::to_string(std::max(nsrc, 0)) + (nsrc > n.src_max && n.name.starts_with("bus") ? " (more sources than the bus allows)" : ""));
  }
  Icw icw;
  icw.op = n.op;
  icw.ndst = static_cast<uint8_t>(ndst);
  icw.nsrc = static_cast<uint8_t>(nsrc);
  for (int i = 0; i < nargs; ++i) icw.arg[static_cast<size_t>(i)] = args[static_cast<size_t>(i)].as_reg();
  icw.origin = static_cast<uint32_t>(origins_.size() - 1);

  const std::string in = depth_ > 0 ? " (in its expansion " + disassemble(icw) + ")" : "";
  for (int i = 0; i < ndst; ++i) {
    const Reg rg = icw.dst(i);
    const std::string rn(reg_name(rg));
    if (rg == Reg::PIX || rg == Reg::IN || rg == Reg::FLAG || rg == Reg::SELECT || rg == Reg::RECT)
      fail(nname + " writes the read-only register " + rn + in);
    if (!operand_accepts(n.dst_kind, rg))
      fail("destination " + rn + " of " + nname + " must be one of " + std::string(operand_description(n.dst_kind)) + in);
  }
  for (int i = 0; i < nsrc; ++i) {
    const Reg rg = icw.src(i);
    if (!operand_accepts(n.src_kind, rg))
      fail("source " + std::string(reg_name(rg)) + " of " + nname + " must be one of " +
           std::string(operand_description(n.src_kind)) + in);
  }
  // A register twice on one ICW, or both destination and source.
  for (int i = 0; i < nargs; ++i)
    for (int j = i + 1; j < nargs; ++j)
      if (icw.arg[static_cast<size_t>(i)] == icw.arg[static_cast<size_t>(j)]) {
        const std::string rn(reg_name(icw.arg[static_cast<size_t>(i)]));
        if (i < ndst && j >= ndst) fail("register " + rn + " is both destination and source of " + nname + in);
        fail("register " + rn + " appears twice on one " + nname + in);
      }
  int nbr_dst = 0;
  for (int i = 0; i < ndst; ++i) nbr_dst += is_neighbour(icw.dst(i));
  if (nbr_dst > 1) fail(nname + " may write at most one neighbour register" + in);
  // NEWS and XN..XW are one register: writing both writes every NEWS twice.
  for (int i = 0; i < ndst; ++i)
    if (icw.dst(i) == Reg::NEWS && nbr_dst > 0)
      fail(nname + " writes NEWS and a neighbour's NEWS: both are the NEWS register" + in);
  for (int i = 0; i < ndst; ++i) {
    if (!is_news_group(icw.dst(i))) continue;
    for (int j = 0; j < nsrc; ++j)
      if (is_news_group(icw.src(j)))
        fail(nname + " writes " + std::string(reg_name(icw.dst(i))) + " while reading " + std::string(reg_name(icw.src(j))) +
             ": both are the NEWS register" + in);
  }
  lint_native(icw);
  icws_.push_back(icw);
}

void Kernel::lint_native(const Icw& icw) {
  const auto line_of = [&](uint32_t o) { return origins_[o - 1].call + " at line " + std::to_string(origins_[o - 1].line); };
  const bool in_dnews = top_macro_ && top_macro_->name == "DNEWS";
  const Op op = icw.op;
  const bool uses_dirs = op == Op::DNEWS0 || op == Op::DNEWS1 || op == Op::PROP_0 || op == Op::PROP_1 ||
                         op == Op::blur || op == Op::blurh || op == Op::blurv;
  if (uses_dirs && dnews_dirs_ && !in_dnews) {
    warn(std::string(native_info(op).name) + " relies on R1..R4, which " + line_of(dnews_dirs_) + " rewrote");
    dnews_dirs_ = 0;
  }
  if (depth_ == 0) {
    for (int j = 0; j < icw.nsrc; ++j) {
      const Reg s = icw.src(j);
      uint32_t* c = is_news_group(s) ? &clobbered_news_ : s == Reg::R0 ? &clobbered_r0_ : s == Reg::R12 ? &clobbered_r12_ : nullptr;
      if (c && *c) {
        warn("reads " + std::string(reg_name(s)) + ", which " + line_of(*c) + " clobbered as its temporary");
        *c = 0;
      }
      if (s >= Reg::R1 && s <= Reg::R4 && dnews_dirs_) {
        warn("reads " + std::string(reg_name(s)) + ", which " + line_of(dnews_dirs_) + " rewrote");
        dnews_dirs_ = 0;
      }
    }
  }
  for (int i = 0; i < icw.ndst; ++i) {
    const Reg w = icw.dst(i);
    const bool news = is_news_group(w);
    if (depth_ > 0) {
      macro_wrote_[0] = macro_wrote_[0] || news;
      macro_wrote_[1] = macro_wrote_[1] || w == Reg::R0;
      macro_wrote_[2] = macro_wrote_[2] || w == Reg::R12;
    } else {
      if (news) clobbered_news_ = 0;
      if (w == Reg::R0) clobbered_r0_ = 0;
      if (w == Reg::R12) clobbered_r12_ = 0;
    }
    if (w >= Reg::R1 && w <= Reg::R4 && !in_dnews) dnews_dirs_ = 0;
  }
  if (op == Op::where || op == Op::WHERE) flag_partial_ = static_cast<uint32_t>(origins_.size());
  if (op == Op::all || op == Op::ALL) flag_partial_ = 0;
}

Program Kernel::finish() {
  if (static_cast<int>(icws_.size()) > store_icws_)
    throw KernelError(name_, "", "", "program of " + std::to_string(icws_.size()) + " ICWs exceeds the device's " +
                                         std::to_string(store_icws_) + "-ICW program store");
  if (flag_partial_)
    warnings_.push_back("kernel '" + name_ + "' ends with FLAG possibly not all 1 (set by " +
                        origins_[flag_partial_ - 1].call + " at line " + std::to_string(origins_[flag_partial_ - 1].line) +
                        "); later kernels' analog writes will be gated");
  return Program(name_, icws_, origins_, warnings_);
}

Program record(std::string name, const std::function<void(Kernel&)>& body) {
  Kernel k(std::move(name));
  body(k);
  return k.finish();
}

}  // namespace fpsp
