// fpsp: run and profile focal-plane kernels on the emulated SCAMP-5.
//
//   fpsp run KERNEL.txt --image IN.png [--noise off|device] [--seed N]
//            [--dump A,B,R5] [--out DIR] [--json] [--rows N --cols N]
//   fpsp run --sequence PATH [--out DIR] [FRONT-END OPTIONS] [--noise off|device]
//            [--seed N] [--max-frames K] [--json]
//   fpsp profile KERNEL.txt [--fps 300] [--json] [--trace OUT.json]
//   fpsp profile --frontend [FRONT-END OPTIONS] [--fps 300] [--json] [--trace OUT.json]
//
// FRONT-END OPTIONS: --fast-threshold T --arc N --edge-threshold E
//                    --max-corners M --no-thinning
//   fpsp isa [--markdown]
//   fpsp demo
//
// The CLI and the JSON reports are a stable interface, documented in
// docs/cli.md. Exit codes: 0 success, 2 any error (bad arguments, unreadable
// or malformed input, rule violations), with a one-line message on stderr.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>
#include <unistd.h>
#include <utility>
#include <vector>

#include "common/progress.hpp"
#include "fpsp/device.hpp"
#include "fpsp/image.hpp"
#include "fpsp/isa.hpp"
#include "fpsp/kernel.hpp"
#include "fpsp/noise.hpp"
#include "fpsp/profile.hpp"
#include "fpsp/program.hpp"
#include "fpsp/text.hpp"
#include "fpsp/timing.hpp"
#include "json.hpp"
#include "kernels/front_end.hpp"
#include "npy.hpp"
#include "readout/sensor_frame.hpp"
#include "sequence.hpp"
#include "trace.hpp"

namespace {

using fpsp_cli::Json;

// An error whose message is complete as is (names the file or field).
struct CliError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

constexpr int kExitError = 2;
constexpr int kMaxSide = 4096;  // largest --rows / --cols accepted

std::string class_name(int c) { return std::string(fpsp::clock_class_name(static_cast<fpsp::ClockClass>(c))); }

// Short column headers of the clock classes for the text tables.
const char* class_short(int c) {
  static const char* names[fpsp::kNumClockClasses] = {"analog", "digital", "dnews", "prop", "evread", "dout", "fast"};
  return names[c];
}

// ---------------------------------------------------------------- numbers ---

std::string trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return std::string(s);
}

uint64_t parse_u64(const std::string& field, const std::string& text) {
  const std::string t = trim(text);
  uint64_t v = 0;
  const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  if (t.empty() || r.ec != std::errc() || r.ptr != t.data() + t.size())
    throw CliError(field + ": expected a non-negative decimal integer below 2^64, got '" + text + "'");
  return v;
}

int parse_side(const std::string& field, const std::string& text) {
  const std::string t = trim(text);
  long long v = 0;
  const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  if (t.empty() || r.ec != std::errc() || r.ptr != t.data() + t.size() || v < 1 || v > kMaxSide)
    throw CliError(field + ": expected an integer from 1 to " + std::to_string(kMaxSide) + ", got '" + text + "'");
  return static_cast<int>(v);
}

double parse_positive(const std::string& field, const std::string& text) {
  const std::string t = trim(text);
  double v = 0;
  const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  if (t.empty() || r.ec != std::errc() || r.ptr != t.data() + t.size() || !std::isfinite(v) || !(v > 0))
    throw CliError(field + ": expected a positive finite number, got '" + text + "'");
  return v;
}

// ---------------------------------------------------------------- kernels ---

std::vector<fpsp::Program> load_kernel_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw CliError(path + ": no such kernel file");
  if (std::filesystem::is_directory(path, ec)) throw CliError(path + ": is a directory, not a kernel file");
  try {
    return fpsp::load_kernels(path);
  } catch (const fpsp::ParseError&) {
    throw;  // "file:line:column: message"
  } catch (const fpsp::KernelError& e) {
    // Rule violations name "file:line" already; the store overflow names only the kernel.
    if (e.where.empty()) throw CliError(path + ": " + e.what());
    throw;
  }
}

void print_warnings(const std::vector<fpsp::Program>& progs) {
  for (const auto& p : progs)
    for (const auto& w : p.warnings()) std::fprintf(stderr, "fpsp: warning: %s\n", w.c_str());
}

Json warnings_json(const std::vector<fpsp::Program>& progs) {
  Json a = Json::array();
  for (const auto& p : progs)
    for (const auto& w : p.warnings()) a.push(w);
  return a;
}

template <class T>
Json by_class_json(const std::array<T, fpsp::kNumClockClasses>& v) {
  Json o = Json::object();
  for (int c = 0; c < fpsp::kNumClockClasses; ++c) o.set(class_name(c), static_cast<long long>(v[static_cast<size_t>(c)]));
  return o;
}

// --------------------------------------------------------------- tables ---

struct Row {
  std::string name;
  long long icws = 0;
  std::array<long long, fpsp::kNumClockClasses> by_class{};
  double time_us = 0;
};

Row row_of(const fpsp::KernelStats& s) {
  Row r{s.name, static_cast<long long>(s.icws), {}, s.device_time_us};
  for (size_t c = 0; c < r.by_class.size(); ++c) r.by_class[c] = static_cast<long long>(s.icw_by_class[c]);
  return r;
}

// Kernels as rows, ICWs by clock class as columns; fps <= 0 leaves out the frame share.
void print_table(const std::vector<Row>& rows, double fps, const std::vector<Row>& extra = {}) {
  size_t w = 6;
  for (const auto& r : rows) w = std::max(w, r.name.size());
  for (const auto& r : extra) w = std::max(w, r.name.size());
  const int wn = static_cast<int>(w);
  std::printf("  %-*s %6s", wn, "kernel", "ICWs");
  for (int c = 0; c < fpsp::kNumClockClasses; ++c) std::printf(" %7s", class_short(c));
  std::printf(" %10s", "time [us]");
  if (fps > 0) std::printf(" %9s", "frame %");
  std::printf("\n");
  auto line = [&](const Row& r, bool counts) {
    std::printf("  %-*s", wn, r.name.c_str());
    if (counts) {
      std::printf(" %6lld", r.icws);
      for (int c = 0; c < fpsp::kNumClockClasses; ++c) std::printf(" %7lld", r.by_class[static_cast<size_t>(c)]);
    } else {
      std::printf(" %6s", "");
      for (int c = 0; c < fpsp::kNumClockClasses; ++c) std::printf(" %7s", "");
    }
    std::printf(" %10.2f", r.time_us);
    if (fps > 0) std::printf(" %8.2f%%", 100 * fpsp::frame_share(r.time_us, fps));
    std::printf("\n");
  };
  Row total{"total", 0, {}, 0};
  for (const auto& r : rows) {
    line(r, true);
    total.icws += r.icws;
    for (size_t c = 0; c < total.by_class.size(); ++c) total.by_class[c] += r.by_class[c];
    total.time_us += r.time_us;
  }
  for (const auto& r : extra) {
    line(r, false);
    total.time_us += r.time_us;
  }
  if (rows.size() + extra.size() > 1) line(total, true);
  std::printf("  (prop = propagation, evread = event_readout, dout = digital_output; time includes the kernel launch)\n");
}

// ------------------------------------------------------------------ isa ---

void print_isa_markdown(std::ostream& os) {
  os << "# SCAMP-5 native instructions\n\n"
        "Generated by `fpsp isa --markdown` from `fpsp/include/fpsp/isa.def`; do not edit.\n\n"
        "| instruction | destinations | sources | clock class | meaning |\n|---|---|---|---|---|\n";
  for (const auto& n : fpsp::native_table()) {
    auto count = [](int lo, int hi, fpsp::Operand k) {
      if (hi == 0) return std::string("-");
      std::string c = lo == hi ? std::to_string(lo) : std::to_string(lo) + "-" + std::to_string(hi);
      return c + " of " + std::string(fpsp::operand_description(k));
    };
    os << "| `" << n.name << "` | " << count(n.dst_min, n.dst_max, n.dst_kind) << " | "
       << count(n.src_min, n.src_max, n.src_kind) << " | " << fpsp::clock_class_name(n.clock) << " | " << n.meaning
       << " |\n";
  }
  os << "\n# Macros\n\n| macro | arguments | ICWs (spec) | meaning |\n|---|---|---|---|\n";
  for (const auto& m : fpsp::macro_table())
    os << "| `" << m.name << "` | `" << (m.sig.empty() ? "-" : std::string(m.sig)) << "` | " << m.icws << " | "
       << m.meaning << " |\n";
  os << "\nArgument letters: y analog destination A-F; x analog source A-F, PIX, IN; l DREG destination R0-R12; "
        "r digital source; d one direction; D a direction set; i an integer.\n";
}

int cmd_isa(bool markdown) {
  if (markdown) {
    print_isa_markdown(std::cout);
  } else {
    for (const auto& n : fpsp::native_table())
      std::printf("%-10s %-15s %s\n", std::string(n.name).c_str(), std::string(fpsp::clock_class_name(n.clock)).c_str(),
                  std::string(n.meaning).c_str());
  }
  return 0;
}

// ------------------------------------------------------------ front end ---

// Options of the BIT-VO front end as given on the command line (options not
// given keep the FrontEndOptions default).
struct FrontEndArgs {
  std::string fast_threshold, arc, edge_threshold, max_corners;
  bool no_thinning = false;
  std::vector<std::string> given;  // the options given, for "only with ..." errors
};

int parse_int(const std::string& field, const std::string& text) {
  const std::string t = trim(text);
  long long v = 0;
  const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  if (t.empty() || r.ec != std::errc() || r.ptr != t.data() + t.size() || v < INT32_MIN || v > INT32_MAX)
    throw CliError(field + ": expected an integer, got '" + text + "'");
  return static_cast<int>(v);
}

kernels::FrontEndOptions frontend_options(const FrontEndArgs& a) {
  kernels::FrontEndOptions o;
  auto given = [&](const char* name) { return std::find(a.given.begin(), a.given.end(), name) != a.given.end(); };
  if (given("--fast-threshold")) o.fast_threshold = parse_int("--fast-threshold", a.fast_threshold);
  if (given("--arc")) o.arc_length = parse_int("--arc", a.arc);
  if (given("--edge-threshold")) o.edge_threshold = parse_int("--edge-threshold", a.edge_threshold);
  if (given("--max-corners")) o.max_corners = parse_int("--max-corners", a.max_corners);
  if (a.no_thinning) o.thinning = false;
  try {
    o.validate();
  } catch (const std::invalid_argument& e) {
    // validate() names the field; name the option that sets it, too.
    const std::string what = e.what();
    static const std::pair<const char*, const char*> fields[] = {{"fast_threshold", "--fast-threshold"},
                                                                 {"arc_length", "--arc"},
                                                                 {"edge_threshold", "--edge-threshold"},
                                                                 {"max_corners", "--max-corners"},
                                                                 {"thinning", "--no-thinning"}};
    for (const auto& [field, option] : fields)
      if (what.find(field) != std::string::npos) throw CliError(std::string(option) + ": " + what);
    throw CliError("front-end options: " + what);
  }
  return o;
}

Json frontend_options_json(const kernels::FrontEndOptions& o) {
  Json j = Json::object();
  j.set("fast_threshold", o.fast_threshold);
  j.set("arc_length", o.arc_length);
  j.set("thinning", o.thinning);
  j.set("edge_threshold", o.edge_threshold);
  j.set("max_corners", o.max_corners);
  j.set("scan_h_dir", o.scan_h_dir);
  j.set("scan_v_dir", o.scan_v_dir);
  return j;
}

std::string frontend_options_text(const kernels::FrontEndOptions& o) {
  return "FAST threshold " + std::to_string(o.fast_threshold) + ", arc " + std::to_string(o.arc_length) +
         ", thinning " + (o.thinning ? "on" : "off") + ", edge threshold " + std::to_string(o.edge_threshold) +
         ", max corners " + std::to_string(o.max_corners);
}

size_t edge_pixels(const readout::SensorFrame& f) {
  size_t n = 0;
  if (f.width <= 0 || f.height <= 0) return 0;
  if (f.edges.size() < static_cast<size_t>(f.edge_stride()) * static_cast<size_t>(f.height))
    throw CliError("internal error: the front end's edge bitmap is smaller than the frame");
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) n += f.edge(x, y) ? 1 : 0;
  return n;
}

// -------------------------------------------------------------- profile ---

struct ProfileArgs {
  std::string kernel;
  std::string fps = "300";
  bool json = false;
  bool frontend = false;
  std::string trace;  // empty: no trace
  bool trace_given = false;
  bool per_line = true;  // print each kernel's cost per source line
};

// A Chrome trace of a static profile: the kernels end to end in order on one
// track, each kernel's span holding a "(launch)" span (its launch overhead,
// first) and then one span per call, all in microseconds of device time.
void write_profile_trace(const std::string& path, const std::vector<fpsp::Program>& progs,
                         const fpsp::TimingOptions& timing, double fps, const std::string& title, Json source) {
  fpsp_cli::TraceWriter tw;
  tw.process_name(1, "SCAMP-5 (emulated): " + title);
  tw.thread_name(1, 1, "kernels (static profile, device time)");
  double t = 0;
  for (size_t ki = 0; ki < progs.size(); ++ki) {
    const fpsp::Program& p = progs[ki];
    const fpsp::KernelStats s = fpsp::static_profile(p, timing);
    const auto calls = fpsp::call_breakdown(p, timing);
    // Children first (their ends make the kernel's end, so rounding never
    // puts a child outside its parent).
    const double start = t;
    std::vector<double> ts;
    double u = start + timing.kernel_launch_us;
    for (const auto& c : calls) {
      ts.push_back(u);
      u += c.device_time_us;
    }
    const double end = u;

    Json ka = Json::object();
    ka.set("index", static_cast<long long>(ki));
    ka.set("icws", static_cast<long long>(s.icws));
    ka.set("icw_by_class", by_class_json(s.icw_by_class));
    ka.set("device_time_us", s.device_time_us);
    ka.set("launch_us", timing.kernel_launch_us);
    ka.set("frame_share", fpsp::frame_share(s.device_time_us, fps));
    ka.set("digital_only", p.digital_only());
    tw.complete(p.name(), "kernel", start, end - start, 1, 1, std::move(ka));

    Json la = Json::object();
    la.set("kernel", p.name());
    tw.complete("(launch)", "launch", start, timing.kernel_launch_us, 1, 1, std::move(la));
    for (size_t i = 0; i < calls.size(); ++i) {
      const auto& c = calls[i];
      Json ca = Json::object();
      ca.set("kernel", p.name());
      ca.set("where", c.origin.file + ":" + std::to_string(c.origin.line));
      ca.set("file", c.origin.file);
      ca.set("line", c.origin.line);
      ca.set("column", c.origin.column);
      ca.set("icws", c.icws);
      ca.set("icw_by_class", by_class_json(c.icw_by_class));
      ca.set("device_time_us", c.device_time_us);
      tw.complete(c.origin.call, "call", ts[i], c.device_time_us, 1, 1, std::move(ca));
    }
    t = end;
  }
  tw.other("tool", "fpsp profile");
  tw.other("source", std::move(source));
  tw.other("time", "microseconds of emulated device time (fpsp::TimingOptions{}), not host time");
  tw.other("layout",
           "kernels end to end in order (one run each: one frame); each kernel span starts with a '(launch)' span "
           "of its launch overhead, then one span per DSL call");
  tw.other("fps", fps);
  tw.other("device_time_us", t);
  tw.write(path);
}

// One frame of the front end on the built-in scene, for the measured budget.
struct MeasuredFrame {
  readout::SensorFrame frame;
  fpsp::DeviceProfile profile;
  double device_time_us = 0;
};

MeasuredFrame measure_frontend_frame(const kernels::FrontEnd& fe) {
  fpsp::Device dev;  // 256 x 256, noise off, default timing
  const fpsp::Image8 img = fpsp::builtin_image(dev.rows(), dev.cols());
  MeasuredFrame m;
  m.frame = fe.process(dev, img, 0);
  m.profile = dev.profile();
  m.device_time_us = dev.device_time_us();
  return m;
}

int cmd_profile(const ProfileArgs& a, const FrontEndArgs& fa) {
  const double fps = parse_positive("--fps", a.fps);
  if (a.trace_given && trim(a.trace).empty()) throw CliError("--trace: empty file name");
  std::vector<fpsp::Program> progs;
  kernels::FrontEndOptions feo;
  std::unique_ptr<kernels::FrontEnd> fe;
  std::string title;
  if (a.frontend) {
    feo = frontend_options(fa);
    fe = std::make_unique<kernels::FrontEnd>(feo);
    progs = fe->kernels();
    title = "BIT-VO front end";
  } else {
    progs = load_kernel_file(a.kernel);
    title = a.kernel;
  }
  print_warnings(progs);
  const fpsp::TimingOptions timing;  // the device's default timing model
  timing.validate();

  Json kernels = Json::array();
  std::vector<Row> rows;
  std::array<long long, fpsp::kNumClockClasses> total_by_class{};
  long long total_icws = 0;
  double total_us = 0;
  for (const auto& p : progs) {
    const fpsp::KernelStats s = fpsp::static_profile(p, timing);
    const auto calls = fpsp::call_breakdown(p, timing);
    rows.push_back(row_of(s));
    total_icws += s.icws;
    total_us += s.device_time_us;
    for (size_t c = 0; c < total_by_class.size(); ++c) total_by_class[c] += s.icw_by_class[c];

    Json k = Json::object();
    k.set("name", p.name());
    k.set("icw_total", static_cast<long long>(s.icws));
    k.set("icw_by_class", by_class_json(s.icw_by_class));
    k.set("device_time_us", s.device_time_us);
    k.set("launch_us", timing.kernel_launch_us);
    k.set("frame_share", fpsp::frame_share(s.device_time_us, fps));
    k.set("digital_only", p.digital_only());
    Json w = Json::array();
    for (const auto& s2 : p.warnings()) w.push(s2);
    k.set("warnings", std::move(w));
    Json cj = Json::array();
    for (const auto& c : calls) {
      Json o = Json::object();
      o.set("call", c.origin.call);
      o.set("file", c.origin.file);
      o.set("line", c.origin.line);
      o.set("column", c.origin.column);
      o.set("icws", c.icws);
      o.set("icw_by_class", by_class_json(c.icw_by_class));
      o.set("device_time_us", c.device_time_us);
      cj.push(std::move(o));
    }
    k.set("calls", std::move(cj));
    kernels.push(std::move(k));
  }

  // The front end's whole frame, measured: kernels plus controller functions
  // and readout, which a static profile of the kernels cannot see.
  MeasuredFrame mf;
  Json frame = Json::object();
  if (fe) {
    mf = measure_frontend_frame(*fe);
    const double kernel_us = mf.profile.device_time_us - mf.profile.controller_time_us;
    frame.set("scene", "builtin");
    frame.set("device_time_us", mf.frame.cost.device_time_us);
    frame.set("kernel_time_us", kernel_us);
    frame.set("controller_time_us", mf.profile.controller_time_us);
    frame.set("readout_time_us", mf.frame.cost.readout_time_us);
    frame.set("icw_total", static_cast<long long>(mf.frame.cost.icw_total));
    frame.set("frame_share", fpsp::frame_share(mf.frame.cost.device_time_us, fps));
    frame.set("max_fps", mf.frame.cost.device_time_us > 0 ? 1e6 / mf.frame.cost.device_time_us : 0.0);
    frame.set("corners", static_cast<long long>(mf.frame.corners.size()));
    frame.set("corners_capped", mf.frame.corners_capped);
    frame.set("edge_pixels", static_cast<long long>(edge_pixels(mf.frame)));
  }

  Json r = Json::object();
  r.set("command", "profile");
  if (fe) {
    r.set("kernel_file", Json());
    r.set("source", "frontend");
    r.set("frontend", frontend_options_json(feo));
  } else {
    r.set("kernel_file", a.kernel);
    r.set("source", "file");
  }
  r.set("fps", fps);
  r.set("icw_total", total_icws);
  r.set("icw_by_class", by_class_json(total_by_class));
  r.set("device_time_us", total_us);
  r.set("frame_share", fpsp::frame_share(total_us, fps));
  r.set("program_store_icws", fpsp::kProgramStoreIcws);
  r.set("kernels", std::move(kernels));
  if (fe) r.set("frame", std::move(frame));
  r.set("warnings", warnings_json(progs));
  if (a.trace_given) r.set("trace", a.trace);
  const std::string text = r.dump();  // validates every number before anything is printed

  if (a.trace_given) {
    Json source = Json::object();
    if (fe) {
      source.set("frontend", frontend_options_json(feo));
    } else {
      source.set("kernel_file", a.kernel);
    }
    write_profile_trace(a.trace, progs, timing, fps, title, std::move(source));
  }

  if (a.json) {
    std::printf("%s\n", text.c_str());
    return 0;
  }
  if (fe)
    std::printf("BIT-VO front end (%s): %zu kernel%s, static profile at %g FPS (frame %.1f us)\n",
                frontend_options_text(feo).c_str(), progs.size(), progs.size() == 1 ? "" : "s", fps, 1e6 / fps);
  else
    std::printf("%s: %zu kernel%s, static profile at %g FPS (frame %.1f us)\n", a.kernel.c_str(), progs.size(),
                progs.size() == 1 ? "" : "s", fps, 1e6 / fps);
  print_table(rows, fps);
  std::printf("\nper frame: %lld ICWs, %.2f us, %.2f %% of the frame at %g FPS%s\n", total_icws, total_us,
              100 * fpsp::frame_share(total_us, fps), fps, fe ? " (kernels alone)" : "");
  if (fe) {
    const double d = mf.frame.cost.device_time_us;
    std::printf(
        "measured frame on the built-in scene: %.2f us device time = %.2f %% of the frame at %g FPS "
        "(kernels %.2f us, controller and readout %.2f us, of which readout %.2f us); at most %.0f FPS\n"
        "  %zu corners%s, %zu edge pixels\n",
        d, 100 * fpsp::frame_share(d, fps), fps, mf.profile.device_time_us - mf.profile.controller_time_us,
        mf.profile.controller_time_us, mf.frame.cost.readout_time_us, d > 0 ? 1e6 / d : 0.0, mf.frame.corners.size(),
        mf.frame.corners_capped ? " (capped)" : "", edge_pixels(mf.frame));
  }
  if (!a.per_line) return 0;
  for (const auto& p : progs) {
    // Calls at the same source position (a loop in a C++ kernel) add up to
    // one line: what a source line costs.
    struct Line {
      fpsp::Origin origin;
      int calls = 0, icws = 0;
      double us = 0;
    };
    std::vector<Line> lines;
    for (const auto& c : fpsp::call_breakdown(p, timing)) {
      auto it = std::find_if(lines.begin(), lines.end(), [&](const Line& l) {
        return l.origin.file == c.origin.file && l.origin.line == c.origin.line && l.origin.column == c.origin.column;
      });
      if (it == lines.end()) it = lines.insert(lines.end(), Line{c.origin, 0, 0, 0});
      it->calls += 1;
      it->icws += c.icws;
      it->us += c.device_time_us;
    }
    size_t w = 4;
    for (const auto& l : lines) w = std::max(w, l.origin.call.size() + (l.calls > 1 ? 8 : 0));
    const int wc = static_cast<int>(w);
    std::printf("\nkernel %s: %zu of %d ICWs of the program store%s\n", p.name().c_str(), p.size(),
                fpsp::kProgramStoreIcws, p.digital_only() ? " (digital only: high-speed mode)" : "");
    std::printf("  %-9s %-*s %6s %10s\n", "line:col", wc, "call", "ICWs", "time [us]");
    for (const auto& l : lines) {
      const std::string pos = std::to_string(l.origin.line) + ":" + std::to_string(l.origin.column);
      const std::string call = l.origin.call + (l.calls > 1 ? " (x" + std::to_string(l.calls) + ")" : "");
      std::printf("  %-9s %-*s %6d %10.2f\n", pos.c_str(), wc, call.c_str(), l.icws, l.us);
    }
    std::printf("  %-9s %-*s %6s %10.2f\n", "", wc, "(launch)", "", timing.kernel_launch_us);
  }
  if (a.trace_given) std::printf("\ntrace -> %s\n", a.trace.c_str());
  return 0;
}

// ------------------------------------------------------------------ run ---

struct RunArgs {
  std::string kernel;
  std::string image;
  std::string noise = "off";
  std::string seed = "1";
  std::vector<std::string> dump;
  std::string out = "fpsp-out";
  bool json = false;
  std::string rows = "256", cols = "256";
  // --sequence: the front end on an image sequence (cmd_run_sequence)
  std::string sequence;
  bool sequence_given = false;
  std::string max_frames;
  bool max_frames_given = false;
};

fpsp::NoiseOptions parse_noise(const std::string& text) {
  try {
    return fpsp::NoiseOptions::preset(trim(text));
  } catch (const std::exception& e) {
    throw CliError("--noise: " + std::string(e.what()) + " (expected off or device, got '" + text + "')");
  }
}

// Decoders (libpng, libjpeg) print their own messages on stderr, which would
// break the one-line error rule: load_image runs with stderr captured, and what
// they said joins the error message (or is dropped when the image loads).
fpsp::LoadedImage load_image_quietly(const std::string& path, int rows, int cols) {
  {
    // A file without read permission would read as "corrupt": say what it is.
    std::error_code ec;
    if (std::filesystem::is_regular_file(path, ec) && !std::ifstream(path, std::ios::binary))
      throw CliError(path + ": cannot open for reading");
  }
  std::fflush(stderr);
  std::FILE* tmp = std::tmpfile();
  const int saved = tmp ? dup(fileno(stderr)) : -1;
  if (saved < 0 || dup2(fileno(tmp), fileno(stderr)) < 0) {
    if (saved >= 0) close(saved);
    if (tmp) std::fclose(tmp);
    return fpsp::load_image(path, rows, cols);
  }
  auto restore = [&]() -> std::string {
    std::fflush(stderr);
    dup2(saved, fileno(stderr));
    close(saved);
    std::string said;
    std::rewind(tmp);
    char buf[512];
    size_t k;
    while ((k = std::fread(buf, 1, sizeof buf, tmp)) > 0 && said.size() < 2000) said.append(buf, k);
    std::fclose(tmp);
    return trim(said);
  };
  try {
    fpsp::LoadedImage img = fpsp::load_image(path, rows, cols);
    restore();
    return img;
  } catch (const std::exception& e) {
    std::string said = restore();
    std::replace(said.begin(), said.end(), '\n', ';');
    throw CliError(std::string(e.what()) + (said.empty() ? "" : " (decoder: " + said + ")"));
  }
}

bool dumpable(fpsp::Reg r) { return fpsp::is_digital(r) || (fpsp::is_analog(r) && !fpsp::is_neighbour(r)); }

std::vector<fpsp::Reg> parse_dumps(const std::vector<std::string>& names) {
  std::vector<fpsp::Reg> out;
  for (const auto& raw : names) {
    const std::string n = trim(raw);
    if (n.empty()) throw CliError("--dump: empty register name in the list");
    const auto r = fpsp::parse_reg(n);
    if (!r || *r == fpsp::Reg::None)
      throw CliError("--dump: unknown register '" + n + "' (A-F, NEWS, PIX, IN, R0-R12, FLAG, SELECT, RECT)");
    if (!dumpable(*r))
      throw CliError("--dump: register '" + n + "' is a neighbour view, not a stored plane; dump NEWS instead");
    if (std::find(out.begin(), out.end(), *r) == out.end()) out.push_back(*r);
  }
  return out;
}

void write_png(const std::string& path, const std::vector<uint8_t>& v, int rows, int cols) {
  const cv::Mat m(rows, cols, CV_8UC1, const_cast<uint8_t*>(v.data()));
  bool ok = false;
  try {
    ok = cv::imwrite(path, m);
  } catch (const cv::Exception& e) {
    throw CliError(path + ": cannot write PNG: " + e.what());
  }
  if (!ok) throw CliError(path + ": cannot write PNG");
}

int cmd_run(const RunArgs& a) {
  // Validate every argument before reading or writing anything.
  const int rows = parse_side("--rows", a.rows);
  const int cols = parse_side("--cols", a.cols);
  const uint64_t seed = parse_u64("--seed", a.seed);
  fpsp::NoiseOptions noise = parse_noise(a.noise);
  noise.seed = seed;
  const std::vector<fpsp::Reg> dumps = parse_dumps(a.dump);
  if (a.out.empty()) throw CliError("--out: empty directory name");

  const auto progs = load_kernel_file(a.kernel);
  print_warnings(progs);

  fpsp::DeviceOptions o;
  o.rows = rows;
  o.cols = cols;
  o.noise = noise;
  o.validate();

  {
    std::error_code ec;
    if (!std::filesystem::exists(a.image, ec)) throw CliError(a.image + ": no such image file");
    if (std::filesystem::is_directory(a.image, ec)) throw CliError(a.image + ": is a directory, not an image file");
  }
  const fpsp::LoadedImage img = load_image_quietly(a.image, rows, cols);
  for (const auto& n : img.notices) std::fprintf(stderr, "fpsp: %s: %s\n", a.image.c_str(), n.c_str());

  fpsp::Device dev(o);
  dev.expose(img.image);
  for (const auto& p : progs) dev.run(p);
  const fpsp::DeviceProfile& prof = dev.profile();

  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(a.out, ec);
  if (ec || !fs::is_directory(a.out)) throw CliError(a.out + ": cannot create output directory" + (ec ? ": " + ec.message() : ""));
  const fs::path dir(a.out);

  Json dj = Json::object();
  for (const fpsp::Reg r : dumps) {
    const std::string name(fpsp::reg_name(r));
    const std::string npy = name + ".npy", png = name + ".png";
    std::vector<uint8_t> view(static_cast<size_t>(rows) * static_cast<size_t>(cols));
    if (fpsp::is_digital(r)) {
      const std::vector<uint8_t> v = dev.digital(r);
      fpsp_cli::write_npy_u8((dir / npy).string(), v, rows, cols);
      for (size_t i = 0; i < v.size(); ++i) view[i] = v[i] ? 255 : 0;
    } else {
      const std::vector<float> v = dev.analog(r);
      fpsp_cli::write_npy_f32((dir / npy).string(), v, rows, cols);
      for (size_t i = 0; i < v.size(); ++i) {
        const float x = std::isfinite(v[i]) ? v[i] : 0.0f;
        view[i] = static_cast<uint8_t>(std::clamp(std::lround(x) + 128L, 0L, 255L));
      }
    }
    write_png((dir / png).string(), view, rows, cols);
    Json f = Json::object();
    f.set("npy", npy);
    f.set("png", png);
    f.set("kind", fpsp::is_digital(r) ? "digital" : "analog");
    f.set("dtype", fpsp::is_digital(r) ? "|u1" : "<f4");
    dj.set(name, std::move(f));
  }

  Json kernels = Json::array();
  std::vector<Row> table;
  for (const auto& s : prof.kernels) {
    Json k = Json::object();
    k.set("name", s.name);
    k.set("runs", static_cast<long long>(s.runs));
    k.set("icw_total", static_cast<long long>(s.icws));
    k.set("icw_by_class", by_class_json(s.icw_by_class));
    k.set("device_time_us", s.device_time_us);
    kernels.push(std::move(k));
    table.push_back(row_of(s));
  }
  Json im = Json::object();
  im.set("path", a.image);
  im.set("rows", img.image.rows);
  im.set("cols", img.image.cols);
  Json notices = Json::array();
  for (const auto& n : img.notices) notices.push(n);

  Json r = Json::object();
  r.set("command", "run");
  r.set("kernel_file", a.kernel);
  r.set("image", std::move(im));
  r.set("notices", std::move(notices));
  r.set("rows", rows);
  r.set("cols", cols);
  r.set("noise", trim(a.noise));
  r.set("seed", static_cast<unsigned long long>(seed));
  r.set("icw_total", static_cast<long long>(prof.icw_total));
  r.set("icw_by_class", by_class_json(prof.icw_by_class));
  r.set("device_time_us", prof.device_time_us);
  r.set("controller_time_us", prof.controller_time_us);
  r.set("kernels", std::move(kernels));
  r.set("out_dir", a.out);
  r.set("dumps", std::move(dj));
  r.set("report", "report.json");
  r.set("warnings", warnings_json(progs));
  const std::string text = r.dump();
  {
    const std::string path = (dir / "report.json").string();
    std::ofstream f(path, std::ios::trunc);
    if (!f) throw CliError(path + ": cannot open for writing");
    f << text << '\n';
    f.close();
    if (!f) throw CliError(path + ": write failed");
  }

  if (a.json) {
    std::printf("%s\n", text.c_str());
    return 0;
  }
  std::printf("ran %s on %s (%dx%d array, noise %s, seed %llu)\n", a.kernel.c_str(), a.image.c_str(), rows, cols,
              trim(a.noise).c_str(), static_cast<unsigned long long>(seed));
  std::vector<Row> extra;
  if (prof.controller_time_us > 0) extra.push_back({"(controller)", 0, {}, prof.controller_time_us});
  print_table(table, 0, extra);
  for (const fpsp::Reg reg : dumps) {
    const std::string name(fpsp::reg_name(reg));
    std::printf("dumped %-6s -> %s, %s\n", name.c_str(), (dir / (name + ".npy")).string().c_str(),
                (dir / (name + ".png")).string().c_str());
  }
  std::printf("report -> %s\n", (dir / "report.json").string().c_str());
  return 0;
}

// --------------------------------------------------------- run sequence ---

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string o = "\"";
  for (char c : s) {
    if (c == '"') o += '"';
    o += c;
  }
  return o + "\"";
}

void write_text_file(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) throw CliError(path + ": cannot open for writing");
  f << text;
  f.close();
  if (!f) throw CliError(path + ": write failed");
}

struct Stat {
  double sum = 0, min = 0, max = 0;
  size_t n = 0;
  void add(double v) {
    min = n ? std::min(min, v) : v;
    max = n ? std::max(max, v) : v;
    sum += v;
    ++n;
  }
  double mean() const { return n ? sum / static_cast<double>(n) : 0.0; }
  Json json(bool integral) const {
    Json j = Json::object();
    j.set("mean", mean());
    if (integral) {
      j.set("min", static_cast<long long>(std::llround(min)));
      j.set("max", static_cast<long long>(std::llround(max)));
      j.set("total", static_cast<long long>(std::llround(sum)));
    } else {
      j.set("min", min);
      j.set("max", max);
      j.set("total", sum);
    }
    return j;
  }
};

int cmd_run_sequence(const RunArgs& a, const FrontEndArgs& fa) {
  namespace fs = std::filesystem;
  using Clock = std::chrono::steady_clock;
  // Validate every argument before reading or writing anything.
  const uint64_t seed = parse_u64("--seed", a.seed);
  fpsp::NoiseOptions noise = parse_noise(a.noise);
  noise.seed = seed;
  const kernels::FrontEndOptions feo = frontend_options(fa);
  size_t max_frames = SIZE_MAX;
  if (a.max_frames_given) {
    const uint64_t k = parse_u64("--max-frames", a.max_frames);
    if (k < 1) throw CliError("--max-frames: expected a positive integer, got '" + a.max_frames + "'");
    max_frames = static_cast<size_t>(std::min<uint64_t>(k, SIZE_MAX));
  }
  if (a.out.empty()) throw CliError("--out: empty directory name");

  fpsp_cli::Sequence seq = fpsp_cli::find_sequence(a.sequence);
  const size_t in_sequence = seq.frames.size();
  if (seq.frames.size() > max_frames) seq.frames.resize(max_frames);
  const size_t n = seq.frames.size();
  for (size_t i = 0; i < n; ++i) {
    const auto& f = seq.frames[i];
    std::error_code ec;
    if (!fs::is_regular_file(f.path, ec))
      throw CliError("frame " + std::to_string(i) + " of " + std::to_string(n) + ": " + f.path +
                     (fs::exists(f.path, ec) ? ": not a regular file" : ": no such file") +
                     (f.csv_line ? " (listed at " + seq.csv + ":" + std::to_string(f.csv_line) + ")" : ""));
  }

  fpsp::DeviceOptions o;
  o.noise = noise;
  o.validate();
  fpsp::Device dev(o);
  const kernels::FrontEnd fe(feo);

  std::error_code ec;
  const fs::path dir(a.out), frames_dir = dir / "frames";
  fs::create_directories(frames_dir, ec);
  if (ec || !fs::is_directory(frames_dir))
    throw CliError(a.out + ": cannot create output directory" + (ec ? ": " + ec.message() : ""));

  tools_common::Progress progress("fpsp", n);
  std::vector<std::string> notices;  // distinct, each reported once
  Json notices_json = Json::array();
  Stat corners, edges, device_us, readout_us, icws, wall_ms, wall_total_ms;
  size_t capped = 0;
  std::string frames_csv = "index,t_ns,image,corners,capped,edge_pixels,device_time_us,wall_ms\n";
  const auto run_start = Clock::now();
  for (size_t i = 0; i < n; ++i) {
    const auto& fr = seq.frames[i];
    const std::string which = "frame " + std::to_string(i) + " of " + std::to_string(n) + ": ";
    const auto t0 = Clock::now();
    fpsp::LoadedImage img;
    try {
      img = load_image_quietly(fr.path, dev.rows(), dev.cols());
    } catch (const std::exception& e) {
      progress.clear();
      throw CliError(which + e.what());
    }
    for (const auto& note : img.notices)
      if (std::find(notices.begin(), notices.end(), note) == notices.end()) {
        notices.push_back(note);
        Json nj = Json::object();
        nj.set("notice", note);
        nj.set("first_frame", static_cast<long long>(i));
        notices_json.push(std::move(nj));
        progress.message("fpsp: " + a.sequence + ": " + note + " (from frame " + std::to_string(i) +
                         " on; shown once)");
      }
    const auto t1 = Clock::now();
    readout::SensorFrame f;
    try {
      f = fe.process(dev, img.image, fr.t_ns);
    } catch (const std::exception& e) {
      progress.clear();
      throw CliError(which + fr.path + ": front end failed: " + e.what());
    }
    const auto t2 = Clock::now();

    char stem[32];
    std::snprintf(stem, sizeof stem, "%06zu", i);
    std::string csv = "x,y\n";
    for (const auto& c : f.corners) csv += std::to_string(c.x) + "," + std::to_string(c.y) + "\n";
    write_text_file((frames_dir / (std::string(stem) + "_corners.csv")).string(), csv);
    std::vector<uint8_t> view(static_cast<size_t>(f.width) * static_cast<size_t>(f.height));
    const size_t ne = edge_pixels(f);
    for (int y = 0; y < f.height; ++y)
      for (int x = 0; x < f.width; ++x)
        view[static_cast<size_t>(y) * static_cast<size_t>(f.width) + static_cast<size_t>(x)] = f.edge(x, y) ? 255 : 0;
    write_png((frames_dir / (std::string(stem) + "_edges.png")).string(), view, f.height, f.width);
    const auto t3 = Clock::now();

    const double w_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
    corners.add(static_cast<double>(f.corners.size()));
    edges.add(static_cast<double>(ne));
    device_us.add(f.cost.device_time_us);
    readout_us.add(f.cost.readout_time_us);
    icws.add(static_cast<double>(f.cost.icw_total));
    wall_ms.add(w_ms);
    wall_total_ms.add(std::chrono::duration<double, std::milli>(t3 - t0).count());
    capped += f.corners_capped ? 1 : 0;
    char num[64];
    std::snprintf(num, sizeof num, ",%.3f,%.3f\n", f.cost.device_time_us, w_ms);
    frames_csv += std::to_string(i) + "," + std::to_string(fr.t_ns) + "," + csv_field(fr.path) + "," +
                  std::to_string(f.corners.size()) + "," + (f.corners_capped ? "1" : "0") + "," + std::to_string(ne) + num;
    progress.update(i + 1);
  }
  progress.finish();
  const double run_s = std::chrono::duration<double>(Clock::now() - run_start).count();
  write_text_file((dir / "frames.csv").string(), frames_csv);

  Json sj = Json::object();
  sj.set("path", a.sequence);
  sj.set("format", seq.format);
  sj.set("image_dir", seq.image_dir);
  sj.set("data_csv", seq.csv.empty() ? Json() : Json(seq.csv));
  sj.set("timestamps", seq.timestamps);
  sj.set("frames_in_sequence", static_cast<long long>(in_sequence));
  Json wall = Json::object();
  wall.set("mean_ms_per_frame", wall_ms.mean());
  wall.set("mean_ms_per_frame_with_io", wall_total_ms.mean());
  wall.set("total_s", run_s);
  Json r = Json::object();
  r.set("command", "run");
  r.set("mode", "sequence");
  r.set("sequence", std::move(sj));
  r.set("frames", static_cast<long long>(n));
  r.set("first_t_ns", static_cast<long long>(seq.frames.front().t_ns));
  r.set("last_t_ns", static_cast<long long>(seq.frames.back().t_ns));
  r.set("rows", dev.rows());
  r.set("cols", dev.cols());
  r.set("noise", trim(a.noise));
  r.set("seed", static_cast<unsigned long long>(seed));
  r.set("options", frontend_options_json(feo));
  r.set("corners", corners.json(true));
  r.set("capped_frames", static_cast<long long>(capped));
  r.set("edge_pixels", edges.json(true));
  r.set("device_time_us", device_us.json(false));
  r.set("readout_time_us", readout_us.json(false));
  r.set("icws_per_frame", icws.mean());
  r.set("device_max_fps", device_us.mean() > 0 ? 1e6 / device_us.mean() : 0.0);
  r.set("wall_time", std::move(wall));
  r.set("frames_per_s", wall_ms.mean() > 0 ? 1e3 / wall_ms.mean() : 0.0);
  r.set("frames_per_s_with_io", wall_total_ms.mean() > 0 ? 1e3 / wall_total_ms.mean() : 0.0);
  r.set("notices", std::move(notices_json));
  r.set("out_dir", a.out);
  r.set("frames_dir", "frames");
  r.set("frames_csv", "frames.csv");
  r.set("summary", "summary.json");
  const std::string text = r.dump();
  write_text_file((dir / "summary.json").string(), text + "\n");

  if (a.json) {
    std::printf("%s\n", text.c_str());
    return 0;
  }
  std::printf("ran the BIT-VO front end on %s: %zu frame%s (%s, timestamps from %s; %zu in the sequence)\n",
              a.sequence.c_str(), n, n == 1 ? "" : "s", seq.format == "euroc" ? "EuRoC cam0" : "folder of images",
              seq.timestamps.c_str(), in_sequence);
  std::printf("  options: %s; noise %s, seed %llu\n", frontend_options_text(feo).c_str(), trim(a.noise).c_str(),
              static_cast<unsigned long long>(seed));
  std::printf("  corners per frame: mean %.1f, min %.0f, max %.0f; %zu frame%s capped at %d\n", corners.mean(),
              corners.min, corners.max, capped, capped == 1 ? "" : "s", feo.max_corners);
  std::printf("  edge pixels per frame: mean %.1f, min %.0f, max %.0f\n", edges.mean(), edges.min, edges.max);
  std::printf("  device time per frame: mean %.2f us (readout %.2f us), %.2f %% of a 300 FPS frame; at most %.0f FPS\n",
              device_us.mean(), readout_us.mean(), 100 * fpsp::frame_share(device_us.mean(), 300),
              device_us.mean() > 0 ? 1e6 / device_us.mean() : 0.0);
  std::printf("  emulation: %.2f ms wall time per frame (%.1f frames/s; %.2f ms, %.1f frames/s with image I/O)\n",
              wall_ms.mean(), wall_ms.mean() > 0 ? 1e3 / wall_ms.mean() : 0.0, wall_total_ms.mean(),
              wall_total_ms.mean() > 0 ? 1e3 / wall_total_ms.mean() : 0.0);
  std::printf("frames -> %s/NNNNNN_corners.csv, NNNNNN_edges.png; per frame -> %s; summary -> %s\n",
              frames_dir.string().c_str(), (dir / "frames.csv").string().c_str(), (dir / "summary.json").string().c_str());
  return 0;
}

// ----------------------------------------------------------------- demo ---


// The main job on its built-in default: one frame of the BIT-VO front end
// on the built-in scene, with its budget per kernel and per frame.
int cmd_demo() {
  std::printf("demo: the BIT-VO front end (FAST corners, thinning, binary edges, readout) on the emulated\n"
              "      256 x 256 SCAMP-5, one frame of the built-in scene (fpsp profile --frontend)\n\n");
  ProfileArgs pa;
  pa.frontend = true;
  pa.per_line = false;
  const int rc = cmd_profile(pa, FrontEndArgs{});
  std::printf("\nper source line: fpsp profile --frontend; a Chrome trace: add --trace OUT.json\n");
  return rc;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fpsp: run and profile focal-plane kernels on an emulated SCAMP-5"};
  app.require_subcommand(1);
  app.failure_message([](const CLI::App*, const CLI::Error& e) {
    return std::string("fpsp: ") + e.what() + " (see fpsp --help)\n";
  });

  // The front end's options, shared by `run --sequence` and `profile --frontend`.
  FrontEndArgs fa;
  std::vector<CLI::Option*> fe_opts;
  auto add_frontend_options = [&](CLI::App* sc) {
    fe_opts.push_back(sc->add_option("--fast-threshold", fa.fast_threshold,
                                     "front end: FAST threshold t in 8-bit levels, 1..100 (default 20)")
                          ->type_name("T"));
    fe_opts.push_back(
        sc->add_option("--arc", fa.arc, "front end: contiguous FAST arc length N, 9..12 (default 9)")->type_name("N"));
    fe_opts.push_back(sc->add_option("--edge-threshold", fa.edge_threshold,
                                     "front end: edge threshold on |Gx| + |Gy|, 1..1000 (default 200)")
                          ->type_name("E"));
    fe_opts.push_back(sc->add_option("--max-corners", fa.max_corners,
                                     "front end: corner event-readout cap, 1..4000 (default 500)")
                          ->type_name("M"));
    fe_opts.push_back(sc->add_flag("--no-thinning", fa.no_thinning, "front end: keep corner blobs (no thinning)"));
  };

  RunArgs ra;
  auto* run = app.add_subcommand(
      "run", "run a text kernel file once on an image and dump registers, or the front end on an image sequence");
  run->add_option("kernel", ra.kernel, "text kernel file (kernel blocks run in order)")->type_name("FILE");
  auto* run_image =
      run->add_option("--image", ra.image, "image to expose (8/16-bit, grey or colour; fitted to the array)")
          ->type_name("FILE");
  auto* run_sequence = run->add_option("--sequence", ra.sequence,
                                       "run the BIT-VO front end on a folder of images or an EuRoC cam0/mav0/root folder")
                           ->type_name("PATH");
  auto* run_max = run->add_option("--max-frames", ra.max_frames, "--sequence: run only the first K frames")
                      ->type_name("K");
  run->add_option("--noise", ra.noise, "noise model: off or device (default off)")->type_name("off|device");
  run->add_option("--seed", ra.seed, "noise seed, a non-negative integer (default 1)")->type_name("N");
  auto* run_dump = run->add_option("--dump", ra.dump, "registers to dump, comma-separated (e.g. A,B,R5)")
                       ->delimiter(',')
                       ->type_name("REGS");
  run->add_option("--out", ra.out, "output directory (default fpsp-out)")->type_name("DIR");
  run->add_flag("--json", ra.json, "also print the report as JSON on stdout");
  auto* run_rows = run->add_option("--rows", ra.rows, "PE rows of the array, 1..4096 (default 256)")->type_name("N");
  auto* run_cols = run->add_option("--cols", ra.cols, "PE columns of the array, 1..4096 (default 256)")->type_name("N");
  add_frontend_options(run);
  const size_t run_fe_end = fe_opts.size();

  ProfileArgs pa;
  auto* profile = app.add_subcommand("profile", "static profile of a text kernel file or the front end, without running it");
  profile->add_option("kernel", pa.kernel, "text kernel file")->type_name("FILE");
  profile->add_flag("--frontend", pa.frontend, "profile the BIT-VO front end's kernels instead of a file");
  profile->add_option("--fps", pa.fps, "frame rate for the frame share (default 300)")->type_name("FPS");
  profile->add_flag("--json", pa.json, "print the report as JSON");
  auto* profile_trace =
      profile->add_option("--trace", pa.trace, "also write a Chrome trace-event JSON file (chrome://tracing, Perfetto)")
          ->type_name("OUT.json");
  add_frontend_options(profile);

  auto* isa = app.add_subcommand("isa", "print the instruction table");
  bool markdown = false;
  isa->add_flag("--markdown", markdown, "as the Markdown of docs/isa.md");

  auto* demo = app.add_subcommand("demo", "run the BIT-VO front end on a built-in image and print its budget");

  if (argc > 1 && argv[1][0] != '-') {
    const std::string_view cmd = argv[1];
    if (cmd != "run" && cmd != "profile" && cmd != "isa" && cmd != "demo") {
      std::fprintf(stderr, "fpsp: unknown command '%s' (expected run, profile, isa or demo; see fpsp --help)\n", argv[1]);
      return kExitError;
    }
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : kExitError;
  }

  try {
    // Front-end options given on the subcommand that ran.
    const size_t fe_begin = *run ? 0 : run_fe_end, fe_end = *run ? run_fe_end : fe_opts.size();
    std::string first_fe_option;
    for (size_t i = fe_begin; i < fe_end; ++i)
      if (fe_opts[i]->count() > 0) {
        fa.given.push_back(fe_opts[i]->get_name());
        if (first_fe_option.empty()) first_fe_option = fe_opts[i]->get_name();
      }
    if (*isa) return cmd_isa(markdown);
    if (*demo) return cmd_demo();
    if (*profile) {
      pa.trace_given = profile_trace->count() > 0;
      if (pa.frontend && !pa.kernel.empty())
        throw CliError("profile: give either a kernel file or --frontend, not both (got '" + pa.kernel + "')");
      if (!pa.frontend && pa.kernel.empty())
        throw CliError("profile: missing the kernel file argument KERNEL.txt (or --frontend)");
      if (!pa.frontend && !first_fe_option.empty())
        throw CliError(first_fe_option + ": only with --frontend");
      return cmd_profile(pa, fa);
    }
    if (*run) {
      ra.sequence_given = run_sequence->count() > 0;
      ra.max_frames_given = run_max->count() > 0;
      if (ra.sequence_given) {
        if (!ra.kernel.empty())
          throw CliError("run: give either KERNEL.txt --image FILE or --sequence PATH, not both (got '" + ra.kernel + "')");
        if (run_image->count()) throw CliError("--image: not with --sequence (the sequence gives the images)");
        if (run_dump->count()) throw CliError("--dump: not with --sequence (the front end writes corners and edges)");
        if (run_rows->count() || run_cols->count())
          throw CliError(std::string(run_rows->count() ? "--rows" : "--cols") +
                         ": not with --sequence (the front end runs on the 256 x 256 array)");
        return cmd_run_sequence(ra, fa);
      }
      if (ra.kernel.empty())
        throw CliError("run: missing the kernel file argument KERNEL.txt (or run the front end with --sequence PATH)");
      if (!run_image->count()) throw CliError("--image is required with a kernel file (or use --sequence PATH)");
      if (ra.max_frames_given) throw CliError("--max-frames: only with --sequence");
      if (!first_fe_option.empty()) throw CliError(first_fe_option + ": only with --sequence");
      return cmd_run(ra);
    }
  } catch (const std::exception& e) {
    std::string msg = e.what();
    std::replace(msg.begin(), msg.end(), '\n', ' ');
    std::fprintf(stderr, "fpsp: %s\n", msg.c_str());
    return kExitError;
  } catch (...) {
    std::fprintf(stderr, "fpsp: unknown internal error\n");
    return kExitError;
  }
  return 0;
}
