#include "eval/trajectory.hpp"

#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <istream>
#include <sstream>

namespace eval {

const char* format_name(Format f) {
  switch (f) {
    case Format::Auto: return "auto";
    case Format::Tum: return "tum";
    case Format::EurocCsv: return "euroc";
    case Format::Kitti: return "kitti";
  }
  return "?";
}

Format parse_format(const std::string& name) {
  for (Format f : {Format::Auto, Format::Tum, Format::EurocCsv, Format::Kitti})
    if (name == format_name(f)) return f;
  throw Error("format '" + name + "' is not one of auto, tum, euroc, kitti");
}

void ReadOptions::validate() const {
  if (!(kitti_rate_hz > 0) || !std::isfinite(kitti_rate_hz))
    throw Error("ReadOptions: kitti_rate_hz must be positive and finite");
}

namespace {

// The numbers of a line, split at commas, spaces and tabs. False on a token
// that is not a number.
bool numbers(const std::string& line, std::vector<double>& out, std::string& bad) {
  out.clear();
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ',' || std::isspace(static_cast<unsigned char>(line[i])))) ++i;
    if (i >= line.size()) break;
    size_t j = i;
    while (j < line.size() && line[j] != ',' && !std::isspace(static_cast<unsigned char>(line[j]))) ++j;
    const std::string tok = line.substr(i, j - i);
    char* end = nullptr;
    const double v = std::strtod(tok.c_str(), &end);
    if (end != tok.c_str() + tok.size()) {
      bad = tok;
      return false;
    }
    out.push_back(v);
    i = j;
  }
  return true;
}

bool is_blank_or_comment(const std::string& line) {
  for (char c : line) {
    if (c == '#') return true;
    if (!std::isspace(static_cast<unsigned char>(c))) return false;
  }
  return true;
}

Format detect(const std::string& line, size_t n_numbers) {
  if (line.find(',') != std::string::npos && n_numbers >= 8) return Format::EurocCsv;
  if (n_numbers == 12) return Format::Kitti;
  if (n_numbers == 8) return Format::Tum;
  return Format::Auto;
}

// Whether a stamp in nanoseconds (as a double) rounds into int64's range:
// beyond it llround's result is unspecified.
bool stamp_in_range(double t_ns) { return std::abs(t_ns) < 9.2e18; }

// Largest |R^T R - I| entry a KITTI rotation may have: generous for rounded
// files (6 digits give about 1e-6), strict enough to refuse a matrix that is
// no rotation at all (which Eigen would still turn into some quaternion).
constexpr double kKittiOrthoTol = 1e-2;

}  // namespace

ReadResult read_trajectory(const std::string& path, const ReadOptions& o) {
  o.validate();
  std::ifstream in(path);
  if (!in) throw Error(path + ": cannot open trajectory file");
  return read_trajectory(in, path, o);
}

ReadResult read_trajectory(std::istream& in, const std::string& path, const ReadOptions& o) {
  o.validate();
  ReadResult r;
  r.format = o.format;
  std::string line, bad;
  std::vector<double> v;
  int lineno = 0;
  size_t kitti_index = 0;
  const auto reject = [&](const std::string& why) {
    const std::string msg = path + ":" + std::to_string(lineno) + ": " + why;
    if (!o.lenient) throw Error(msg);
    r.skipped.push_back(msg);
  };
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (is_blank_or_comment(line)) continue;
    if (!numbers(line, v, bad)) {
      reject("'" + bad + "' is not a number");
      continue;
    }
    if (r.format == Format::Auto) {
      r.format = detect(line, v.size());
      if (r.format == Format::Auto)
        throw Error(path + ":" + std::to_string(lineno) + ": cannot tell the format from a row of " +
                    std::to_string(v.size()) + " numbers (TUM has 8, KITTI 12, EuRoC CSV 8 or more, comma-separated)");
    }
    Pose p;
    bool finite = true;
    for (double x : v) finite = finite && std::isfinite(x);
    if (!finite) {
      reject("a value is not finite");
      continue;
    }
    switch (r.format) {
      case Format::Tum:
        if (v.size() != 8) {
          reject("a TUM row has 8 numbers (t tx ty tz qx qy qz qw), this one " + std::to_string(v.size()));
          continue;
        }
        if (!stamp_in_range(v[0] * 1e9)) {
          reject("timestamp " + std::to_string(v[0]) + " s is out of range");
          continue;
        }
        p.t_ns = std::llround(v[0] * 1e9);
        p.p_w_b = {v[1], v[2], v[3]};
        p.q_w_b = Eigen::Quaterniond(v[7], v[4], v[5], v[6]);
        break;
      case Format::EurocCsv:
        if (v.size() < 8) {
          reject("a EuRoC row has at least 8 numbers (t_ns, p xyz, q wxyz), this one " + std::to_string(v.size()));
          continue;
        }
        if (!stamp_in_range(v[0])) {
          reject("timestamp " + std::to_string(v[0]) + " ns is out of range");
          continue;
        }
        p.t_ns = std::llround(v[0]);
        p.p_w_b = {v[1], v[2], v[3]};
        p.q_w_b = Eigen::Quaterniond(v[4], v[5], v[6], v[7]);
        break;
      case Format::Kitti: {
        if (v.size() != 12) {
          reject("a KITTI row has 12 numbers (3 x 4 matrix), this one " + std::to_string(v.size()));
          continue;
        }
        Eigen::Matrix3d R;
        R << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
        // Every row of 12 finite numbers is a frame, kept or not.
        const size_t index = kitti_index++;
        const double t_ns = static_cast<double>(index) / o.kitti_rate_hz * 1e9;
        if (!stamp_in_range(t_ns)) {
          reject("pose " + std::to_string(index) + " at " + std::to_string(o.kitti_rate_hz) +
                 " Hz has a timestamp out of range");
          continue;
        }
        // Negated so that NaN (from overflowing huge entries) is refused too.
        const double ortho = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
        if (!(ortho <= kKittiOrthoTol) || !(R.determinant() > 0)) {
          reject("the 3 x 3 part is not a rotation (|R^T R - I| = " + std::to_string(ortho) + ", det " +
                 std::to_string(R.determinant()) + ")");
          continue;
        }
        p.t_ns = std::llround(t_ns);
        p.p_w_b = {v[3], v[7], v[11]};
        p.q_w_b = Eigen::Quaterniond(R);
        break;
      }
      case Format::Auto: break;
    }
    if (p.q_w_b.norm() < 1e-9) {
      reject("the quaternion is zero");
      continue;
    }
    // Divided by the largest component first, so huge components (finite,
    // but whose squares overflow) still normalise. Not Eigen's
    // stableNormalize: it divides by sqrt(z) * max, which overflows to
    // infinity near DBL_MAX and zeroes the quaternion.
    p.q_w_b.coeffs() /= p.q_w_b.coeffs().cwiseAbs().maxCoeff();
    p.q_w_b.normalize();
    if (!r.poses.empty() && p.t_ns < r.poses.back().t_ns) {
      reject("timestamp goes back in time");
      continue;
    }
    if (!r.poses.empty() && p.t_ns == r.poses.back().t_ns && !o.keep_duplicate_stamps) {
      reject("duplicate timestamp (keep such rows as evo does with --keep-duplicates)");
      continue;
    }
    r.poses.push_back(p);
  }
  if (in.bad()) throw Error(path + ": read error");
  if (r.poses.empty()) throw Error(path + ": no poses");
  return r;
}

void write_tum(const std::string& path, const Trajectory& t) {
  std::ofstream out(path);
  if (!out) throw Error(path + ": cannot write");
  out << "# timestamp tx ty tz qx qy qz qw\n" << std::setprecision(9) << std::fixed;
  for (const Pose& p : t) {
    out << static_cast<double>(p.t_ns) * 1e-9 << ' ' << p.p_w_b.x() << ' ' << p.p_w_b.y() << ' ' << p.p_w_b.z() << ' '
        << p.q_w_b.x() << ' ' << p.q_w_b.y() << ' ' << p.q_w_b.z() << ' ' << p.q_w_b.w() << '\n';
  }
  if (!out) throw Error(path + ": write failed");
}

}  // namespace eval
