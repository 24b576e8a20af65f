// What every fuzz target checks on one input, shared by the libFuzzer
// targets (fuzz/fuzz_*.cpp) and the replay test of the normal suite
// (tests/test_reliability_inputs.cpp), so that a crashing input dropped into
// fuzz/regressions/<target>/ is checked the same way in both.
//
// Conventions: each check_* takes the raw bytes of one input and returns
// whether at least one entry point accepted it. The documented error type of
// an entry point (fpsp::ParseError / KernelError, dataset::Error, eval::Error)
// counts as a clean rejection; any other exception propagates (a finding:
// libFuzzer reports it as a crash, Catch2 as a failed REQUIRE_NOTHROW). A
// broken property of an accepted result (a NaN, a non-unit quaternion,
// stamps out of order, an error message that does not name the file, the
// two executors disagreeing) calls finding(), which prints what and aborts;
// its message is only built on failure (the checks run on every PE).
// Messages go to stderr: this is a test harness, not a library.
#pragma once

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "dataset/euroc.hpp"
#include "eval/trajectory.hpp"
#include "fpsp/device.hpp"
#include "fpsp/kernel.hpp"
#include "fpsp/program.hpp"
#include "fpsp/text.hpp"

namespace reliability {

[[noreturn]] inline void finding(const std::string& what) {
  std::fprintf(stderr, "reliability finding: %s\n", what.c_str());
  std::fflush(stderr);
  std::abort();
}
inline bool starts_with(std::string_view s, std::string_view prefix) { return s.substr(0, prefix.size()) == prefix; }

// Inputs above this size are skipped: the readers are line-based, and larger
// inputs only slow the fuzzer down without reaching new code.
inline constexpr size_t kMaxInputBytes = 1 << 16;

// ---------------------------------------------------------------- text kernels

// Names given to the parser, checked in its error messages.
inline const std::string kKernelFile = "fuzz.txt";
inline const std::string kKernelDefault = "fuzz";

// Fills a device with a fixed pattern, so that the programs compute on
// something other than zeros; both executors start from it.
inline void fill_device(fpsp::Device& d) {
  const size_t n = static_cast<size_t>(d.rows()) * static_cast<size_t>(d.cols());
  using fpsp::Reg;
  int plane = 0;
  for (Reg r : {Reg::A, Reg::B, Reg::C, Reg::D, Reg::E, Reg::F, Reg::NEWS, Reg::PIX}) {
    std::vector<float> v(n);
    for (size_t i = 0; i < n; ++i)
      v[i] = static_cast<float>(static_cast<int>((i * 37 + static_cast<size_t>(plane) * 101) % 255) - 127);
    d.set_analog(r, v);
    ++plane;
  }
  for (int k = 0; k <= 12; ++k) {
    std::vector<uint8_t> v(n);
    for (size_t i = 0; i < n; ++i) v[i] = static_cast<uint8_t>(((i * 2654435761u) >> (k + 3)) & 1u);
    d.set_digital(fpsp::dreg(k), v);
  }
}

// The state two runs must agree on: every analog and digital plane.
inline void compare_devices(const fpsp::Device& a, const fpsp::Device& b, const fpsp::Program& p) {
  using fpsp::Reg;
  const float lo = a.options().analog_min, hi = a.options().analog_max;
  for (Reg r : {Reg::A, Reg::B, Reg::C, Reg::D, Reg::E, Reg::F, Reg::NEWS, Reg::PIX, Reg::IN}) {
    const std::vector<float> va = a.analog(r), vb = b.analog(r);
    for (size_t i = 0; i < va.size(); ++i) {
      if (!(std::isfinite(va[i]) && va[i] >= lo && va[i] <= hi))
        finding("kernel '" + p.name() + "': register " + std::string(fpsp::reg_name(r)) + " holds " +
                std::to_string(va[i]) + ", outside the analog range");
      if (va[i] != vb[i])
        finding("kernel '" + p.name() + "': the wavefront and the in-order executor disagree on " +
                std::string(fpsp::reg_name(r)) + "\n" + fpsp::disassemble(p));
    }
  }
  for (int k = 0; k < fpsp::kNumDigitalPlanes; ++k) {
    const Reg r = fpsp::dreg(k);
    if (a.digital(r) != b.digital(r))
      finding("kernel '" + p.name() + "': the executors disagree on " + std::string(fpsp::reg_name(r)) + "\n" +
              fpsp::disassemble(p));
  }
}

// Parses; for each program: structural properties, the text round trip
// (to_text parses back to the same code), and a run on a small device by the
// wavefront executor (the whole program) against the in-order one (one ICW
// at a time), which must agree bit for bit and stay in the analog range.
inline bool check_kernel_text(std::string_view text) {
  if (text.size() > kMaxInputBytes) return false;
  std::vector<fpsp::Program> progs;
  try {
    progs = fpsp::parse_kernels(text, kKernelFile, kKernelDefault);
  } catch (const fpsp::ParseError& e) {
    if (!(e.file == kKernelFile && e.line >= 1 && e.column >= 1 && starts_with(e.what(), kKernelFile + ":")))
      finding(std::string("ParseError without file:line:column: ") + e.what());
    return false;
  } catch (const fpsp::KernelError& e) {
    if (e.rule.empty()) finding(std::string("KernelError without a rule: ") + e.what());
    return false;
  }
  if (progs.empty()) finding("parse_kernels accepted a text with no program");
  for (size_t i = 0; i < progs.size(); ++i) {
    const fpsp::Program& p = progs[i];
    if (p.name().empty()) finding("a program without a name");
    for (size_t j = 0; j < i; ++j)
      if (progs[j].name() == p.name()) finding("two programs named '" + p.name() + "'");
    if (p.size() > static_cast<size_t>(fpsp::kProgramStoreIcws))
      finding("program '" + p.name() + "' exceeds the store");
    for (const fpsp::Icw& icw : p.icws()) {
      if (icw.origin >= p.origins().size()) finding("an ICW whose origin is out of range");
      if (icw.ndst + icw.nsrc > 5) finding("an ICW with more than 5 operands");
      for (int k = 0; k < icw.ndst + icw.nsrc; ++k)
        if (icw.arg[static_cast<size_t>(k)] == fpsp::Reg::None) finding("an ICW with an empty operand");
    }
    // The round trip through the text form.
    const std::string again = fpsp::to_text(p, "round trip");
    std::vector<fpsp::Program> back;
    try {
      back = fpsp::parse_kernels(again, "roundtrip.txt", "roundtrip");
    } catch (const std::exception& e) {
      finding("to_text output does not parse back: " + std::string(e.what()) + "\n" + again);
    }
    if (!(back.size() == 1 && back[0].same_code(p))) finding("to_text does not parse back to the same code\n" + again);

    // A 32-row array takes the wavefront path; 70 columns span two 64-bit words.
    fpsp::DeviceOptions o;
    o.rows = 32;
    o.cols = 70;
    fpsp::Device wave(o), plain(o);
    fill_device(wave);
    fill_device(plain);
    wave.run(p);
    for (const fpsp::Icw& icw : p.icws()) {
      fpsp::Icw one = icw;
      one.origin = 0;
      plain.run(fpsp::Program(p.name(), {one}, {p.origins()[icw.origin]}, {}));
    }
    compare_devices(wave, plain, p);
  }
  return true;
}

// ---------------------------------------------------------------- EuRoC CSV

inline bool finite3(const Eigen::Vector3d& v) { return v.allFinite(); }

template <class Row>
void check_csv_common(const dataset::CsvResult<Row>& r, const std::string& name, bool lenient) {
  for (size_t i = 1; i < r.rows.size(); ++i)
    if (r.rows[i].t_ns <= r.rows[i - 1].t_ns) finding(name + ": accepted timestamps that do not increase");
  if (!lenient && !r.skipped.empty()) finding(name + ": strict mode skipped rows");
  for (const std::string& s : r.skipped)
    if (!starts_with(s, name + ":")) finding("a skipped-row message without the file: " + s);
}

inline void check_dataset_error(const dataset::Error& e, const std::string& name) {
  if (!starts_with(e.what(), name + ":"))
    finding("dataset::Error that does not name the file: " + std::string(e.what()));
}

// One reader in strict and lenient mode: lenient must accept whatever
// strict accepts, with the same rows.
template <class Row, class Read, class Same>
bool csv_both_modes(std::string_view data, const std::string& name, Read read, Same same) {
  bool strict_ok = false, lenient_ok = false;
  dataset::CsvResult<Row> strict, lenient;
  for (bool len : {false, true}) {
    dataset::ReadOptions opt;
    opt.lenient = len;
    opt.check_images_exist = false;  // in memory: no image files
    std::istringstream in{std::string(data)};
    try {
      (len ? lenient : strict) = read(in, name, opt);
      (len ? lenient_ok : strict_ok) = true;
    } catch (const dataset::Error& e) {
      check_dataset_error(e, name);
    }
  }
  if (strict_ok) check_csv_common(strict, name, false);
  if (lenient_ok) check_csv_common(lenient, name, true);
  if (strict_ok) {
    if (!lenient_ok) finding(name + ": lenient mode rejects a file strict mode accepts");
    if (!(lenient.rows.size() == strict.rows.size() && lenient.skipped.empty()))
      finding(name + ": lenient and strict mode read a good file differently");
    for (size_t i = 0; i < strict.rows.size(); ++i)
      if (!same(strict.rows[i], lenient.rows[i])) finding(name + ": lenient and strict rows differ");
  }
  return strict_ok || lenient_ok;
}

// The three EuRoC CSV readers, each in both modes, on the same bytes.
inline bool check_euroc_csv(std::string_view data) {
  if (data.size() > kMaxInputBytes) return false;
  bool any = false;
  {
    const std::string name = "fuzz/imu0/data.csv";
    any |= csv_both_modes<dataset::ImuSample>(
        data, name,
        [&](std::istream& in, const std::string& n, const dataset::ReadOptions& o) {
          auto r = dataset::read_imu_csv(in, n, o);
          for (const dataset::ImuSample& s : r.rows)
            if (!(finite3(s.gyro_rad_s) && finite3(s.accel_m_s2))) finding(n + ": accepted a non-finite IMU sample");
          const dataset::ImuNoise noise = dataset::default_imu_noise(r.rows);
          if (!(std::isfinite(noise.rate_hz) && noise.rate_hz >= 0)) finding(n + ": default_imu_noise gave a bad rate");
          return r;
        },
        [](const dataset::ImuSample& a, const dataset::ImuSample& b) {
          return a.t_ns == b.t_ns && a.gyro_rad_s == b.gyro_rad_s && a.accel_m_s2 == b.accel_m_s2;
        });
  }
  {
    const std::string name = "fuzz/state_groundtruth_estimate0/data.csv";
    any |= csv_both_modes<dataset::GroundTruthState>(
        data, name,
        [&](std::istream& in, const std::string& n, const dataset::ReadOptions& o) {
          auto r = dataset::read_ground_truth_csv(in, n, o);
          for (const dataset::GroundTruthState& g : r.rows) {
            if (!(finite3(g.p_w_b) && finite3(g.v_w_b) && finite3(g.bias_gyro) && finite3(g.bias_accel)))
              finding(n + ": accepted a non-finite state");
            if (!(g.q_w_b.coeffs().allFinite() && std::abs(g.q_w_b.norm() - 1.0) < 1e-12))
              finding(n + ": accepted a quaternion that is not unit");
            if (!g.has_velocity_and_biases)
              if (!(g.v_w_b.isZero(0) && g.bias_gyro.isZero(0) && g.bias_accel.isZero(0)))
                finding(n + ": pose-only row with velocity or biases");
          }
          for (size_t i = 1; i < r.rows.size(); ++i)
            if (r.rows[i].has_velocity_and_biases != r.rows[0].has_velocity_and_biases)
              finding(n + ": 8- and 17-column rows mixed in one file");
          return r;
        },
        [](const dataset::GroundTruthState& a, const dataset::GroundTruthState& b) {
          return a.t_ns == b.t_ns && a.p_w_b == b.p_w_b && a.q_w_b.coeffs() == b.q_w_b.coeffs();
        });
  }
  {
    const std::string name = "fuzz/cam0/data.csv";
    any |= csv_both_modes<dataset::ImageEntry>(
        data, name,
        [&](std::istream& in, const std::string& n, const dataset::ReadOptions& o) {
          auto r = dataset::read_image_list_csv(in, n, o);
          for (size_t i = 0; i < r.rows.size(); ++i) {
            const dataset::ImageEntry& e = r.rows[i];
            if (!(e.list_file == n && e.line >= 1)) finding(n + ": an image entry without its list file and line");
            if (e.path.empty()) finding(n + ": an image entry without a path");
            if (i > 0 && e.line <= r.rows[i - 1].line) finding(n + ": image entries out of line order");
          }
          return r;
        },
        [](const dataset::ImageEntry& a, const dataset::ImageEntry& b) {
          return a.t_ns == b.t_ns && a.path == b.path && a.line == b.line;
        });
  }
  return any;
}

// ---------------------------------------------------------------- EuRoC YAML

inline void check_T(const Eigen::Matrix4d& T, const std::string& name) {
  if (!T.allFinite()) finding(name + ": non-finite T_BS");
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  if (!((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <= 1e-6 && R.determinant() > 0))
    finding(name + ": accepted a T_BS whose rotation is not a rotation");
  if (!(T(3, 0) == 0 && T(3, 1) == 0 && T(3, 2) == 0 && T(3, 3) == 1)) finding(name + ": T_BS last row not 0 0 0 1");
}

// read_camera_yaml and read_imu_yaml on the same bytes.
inline bool check_euroc_yaml(std::string_view data) {
  if (data.size() > kMaxInputBytes) return false;
  bool any = false;
  {
    const std::string name = "fuzz/cam0/sensor.yaml";
    std::istringstream in{std::string(data)};
    try {
      const dataset::CameraCalibration c = dataset::read_camera_yaml(in, name);
      const dataset::PinholeRadTan& k = c.camera;
      if (!(k.width >= 1 && k.height >= 1)) finding(name + ": accepted a resolution below 1");
      if (!(std::isfinite(k.fx) && std::isfinite(k.fy) && k.fx > 0 && k.fy > 0 && std::isfinite(k.cx) &&
            std::isfinite(k.cy) && std::isfinite(k.k1) && std::isfinite(k.k2) && std::isfinite(k.p1) &&
            std::isfinite(k.p2)))
        finding(name + ": accepted bad intrinsics");
      if (!(std::isfinite(c.rate_hz) && c.rate_hz > 0)) finding(name + ": accepted a bad rate");
      if (c.camera_model != "pinhole") finding(name + ": accepted camera model " + c.camera_model);
      check_T(c.T_b_c, name);
      any = true;
    } catch (const dataset::Error& e) {
      check_dataset_error(e, name);
    }
  }
  {
    const std::string name = "fuzz/imu0/sensor.yaml";
    std::istringstream in{std::string(data)};
    try {
      const dataset::ImuNoise n = dataset::read_imu_yaml(in, name);
      for (double v : {n.gyro_noise_density, n.gyro_random_walk, n.accel_noise_density, n.accel_random_walk, n.rate_hz})
        if (!(std::isfinite(v) && v > 0)) finding(name + ": accepted a noise figure that is not positive and finite");
      check_T(n.T_b_i, name);
      any = true;
    } catch (const dataset::Error& e) {
      check_dataset_error(e, name);
    }
  }
  return any;
}

// ---------------------------------------------------------------- trajectories

inline void check_trajectory_result(const eval::ReadResult& r, const std::string& name, const eval::ReadOptions& o) {
  if (r.poses.empty()) finding(name + ": accepted a trajectory with no poses");
  if (r.format == eval::Format::Auto) finding(name + ": accepted a trajectory without a format");
  if (o.format != eval::Format::Auto && r.format != o.format)
    finding(name + ": read a format other than the one asked");
  if (!o.lenient && !r.skipped.empty()) finding(name + ": strict mode skipped rows");
  for (const std::string& s : r.skipped)
    if (!starts_with(s, name + ":")) finding("a skipped-row message without the file: " + s);
  for (size_t i = 0; i < r.poses.size(); ++i) {
    const eval::Pose& p = r.poses[i];
    if (!p.p_w_b.allFinite()) finding(name + ": accepted a non-finite position");
    if (!(p.q_w_b.coeffs().allFinite() && std::abs(p.q_w_b.norm() - 1.0) < 1e-9))
      finding(name + ": accepted a quaternion that is not unit (norm " + std::to_string(p.q_w_b.norm()) + ")");
    if (i > 0) {
      const int64_t a = r.poses[i - 1].t_ns, b = p.t_ns;
      if (!(o.keep_duplicate_stamps ? b >= a : b > a)) finding(name + ": accepted stamps out of order");
    }
  }
}

// read_trajectory with every format, strict and lenient, with and without
// duplicate stamps.
inline bool check_trajectory(std::string_view data) {
  if (data.size() > kMaxInputBytes) return false;
  const std::string name = "fuzz/trajectory.txt";
  bool any = false;
  for (eval::Format f : {eval::Format::Auto, eval::Format::Tum, eval::Format::EurocCsv, eval::Format::Kitti}) {
    size_t strict_n = 0;
    bool strict_ok = false;
    for (int mode = 0; mode < 3; ++mode) {
      eval::ReadOptions o;
      o.format = f;
      o.lenient = mode >= 1;
      o.keep_duplicate_stamps = mode == 2;
      std::istringstream in{std::string(data)};
      try {
        const eval::ReadResult r = eval::read_trajectory(in, name, o);
        check_trajectory_result(r, name, o);
        if (mode == 0) {
          strict_ok = true;
          strict_n = r.poses.size();
        } else if (mode == 1 && strict_ok) {
          if (!(r.poses.size() == strict_n && r.skipped.empty()))
            finding(name + ": lenient and strict mode read a good file differently");
        }
        any = true;
      } catch (const eval::Error& e) {
        if (!starts_with(e.what(), name + ":"))
          finding("eval::Error that does not name the file: " + std::string(e.what()));
        if (mode == 1 && strict_ok) finding(name + ": lenient mode rejects a file strict mode accepts");
      }
    }
  }
  return any;
}

}  // namespace reliability
