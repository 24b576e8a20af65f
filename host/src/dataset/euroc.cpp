#include "dataset/euroc.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <istream>
#include <iterator>
#include <limits>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <system_error>
#include <utility>

namespace dataset {
namespace fs = std::filesystem;

namespace {

// ---------------------------------------------------------------- text helpers

std::string trim(std::string_view s) {
  size_t a = 0, b = s.size();
  while (a < b && (s[a] == ' ' || s[a] == '\t' || s[a] == '\r' || s[a] == '\n')) ++a;
  while (b > a && (s[b - 1] == ' ' || s[b - 1] == '\t' || s[b - 1] == '\r' || s[b - 1] == '\n')) --b;
  return std::string(s.substr(a, b - a));
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  size_t start = 0;
  for (;;) {
    const size_t p = s.find(sep, start);
    out.push_back(trim(std::string_view(s).substr(start, p == std::string::npos ? std::string::npos : p - start)));
    if (p == std::string::npos) break;
    start = p + 1;
  }
  return out;
}

std::string where(const fs::path& file, int line) { return file.string() + ":" + std::to_string(line) + ": "; }

// A row-level problem: thrown, caught by the row loop, which either rethrows
// it as an Error or records it (lenient).
struct RowError {
  std::string reason;
};

int64_t parse_int64(const std::string& s, const char* what) {
  int64_t v = 0;
  const char* b = s.data();
  const char* e = b + s.size();
  const auto r = std::from_chars(b, e, v);
  if (s.empty() || r.ec != std::errc() || r.ptr != e)
    throw RowError{std::string(what) + ": '" + s + "' is not an integer"};
  return v;
}

double parse_double(const std::string& s, const char* what) {
  double v = 0;
  const char* b = s.data();
  const char* e = b + s.size();
  if (b != e && *b == '+') ++b;  // from_chars does not accept a leading '+'
  const auto r = std::from_chars(b, e, v);
  if (s.empty() || r.ec != std::errc() || r.ptr != e) throw RowError{std::string(what) + ": '" + s + "' is not a number"};
  if (!std::isfinite(v)) throw RowError{std::string(what) + ": non-finite value '" + s + "'"};
  return v;
}

std::ifstream open_or_throw(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) throw Error(file.string() + ": no such file");
  if (fs::is_directory(file, ec)) throw Error(file.string() + ": is a directory, expected a file");
  std::ifstream in(file, std::ios::binary);
  if (!in) throw Error(file.string() + ": cannot open for reading");
  return in;
}

// Reads an EuRoC CSV: an optional header line starting with '#', then rows of
// comma-separated fields, as many as one of `allowed` and the same number in
// every row (the first data row decides). Blank lines are ignored. `parse`
// turns the fields into a row (throwing RowError); timestamps (the first
// field) must be strictly increasing.
template <class T, class Parse>
CsvResult<T> read_csv(std::istream& in, const fs::path& file, std::vector<size_t> allowed, const ReadOptions& opt,
                      Parse parse) {
  CsvResult<T> out;
  std::string raw;
  int line = 0;
  bool have_prev = false;
  int64_t prev_t = 0;
  int prev_line = 0;
  bool seen_data = false;
  while (std::getline(in, raw)) {
    ++line;
    const std::string s = trim(raw);
    if (s.empty()) continue;
    if (s[0] == '#') {
      if (seen_data) {
        // A comment after data: EuRoC has none; treat as a bad row.
        const std::string msg = where(file, line) + "unexpected '#' line after the data started";
        if (!opt.lenient) throw Error(msg);
        out.skipped.push_back(msg);
      }
      continue;
    }
    seen_data = true;
    try {
      const std::vector<std::string> f = split(s, ',');
      if (std::find(allowed.begin(), allowed.end(), f.size()) == allowed.end()) {
        std::string want;
        for (size_t i = 0; i < allowed.size(); ++i)
          want += (i == 0 ? "" : i + 1 == allowed.size() ? " or " : ", ") + std::to_string(allowed[i]);
        throw RowError{"expected " + want + " comma-separated fields, got " + std::to_string(f.size())};
      }
      T row = parse(f, file);
      if (have_prev && row.t_ns == prev_t)
        throw RowError{"duplicate timestamp " + std::to_string(row.t_ns) + " (also at line " + std::to_string(prev_line) + ")"};
      if (have_prev && row.t_ns < prev_t)
        throw RowError{"timestamp " + std::to_string(row.t_ns) + " is before the previous one " + std::to_string(prev_t) +
                       " (line " + std::to_string(prev_line) + "): timestamps must increase"};
      if constexpr (requires { row.line; }) row.line = line;
      have_prev = true;
      prev_t = row.t_ns;
      prev_line = line;
      out.rows.push_back(std::move(row));
      if (allowed.size() > 1) allowed = {f.size()};  // the first good row decides: no mixing within a file
    } catch (const RowError& e) {
      const std::string msg = where(file, line) + e.reason;
      if (!opt.lenient) throw Error(msg);
      out.skipped.push_back(msg);
    }
  }
  if (in.bad()) throw Error(file.string() + ": read error");
  return out;
}

// Largest width or height a sensor.yaml may give [pixels].
constexpr int kMaxResolution = 1 << 16;

// ---------------------------------------------------------------- YAML subset

// The subset of YAML used by EuRoC's sensor.yaml: a "%YAML" directive,
// comments (# at line start or after a space), `key: scalar`,
// `key: [a, b, ...]` (may continue over lines until `]`), and one level of
// nesting (`key:` then indented `sub: value` lines).
struct YamlValue {
  std::string scalar;
  std::vector<std::string> list;
  bool is_list = false;
  int line = 0;
};

struct Yaml {
  fs::path file;
  std::map<std::string, YamlValue> values;  // nested keys as "parent.child"
  std::map<std::string, int> sections;      // "parent" -> line

  const YamlValue& get(const std::string& key) const {
    const auto it = values.find(key);
    if (it == values.end()) throw Error(file.string() + ": missing key '" + key + "'");
    return it->second;
  }
  bool has(const std::string& key) const { return values.count(key) != 0; }

  double number(const std::string& key) const {
    const YamlValue& v = get(key);
    if (v.is_list) throw Error(where(file, v.line) + key + ": expected a number, got a list");
    try {
      return parse_double(v.scalar, key.c_str());
    } catch (const RowError& e) {
      throw Error(where(file, v.line) + e.reason);
    }
  }
  std::string text(const std::string& key) const {
    const YamlValue& v = get(key);
    if (v.is_list) throw Error(where(file, v.line) + key + ": expected a scalar, got a list");
    return v.scalar;
  }
  std::vector<double> numbers(const std::string& key, size_t n) const {
    const YamlValue& v = get(key);
    if (!v.is_list) throw Error(where(file, v.line) + key + ": expected a list [ ... ], got '" + v.scalar + "'");
    if (v.list.size() != n)
      throw Error(where(file, v.line) + key + ": expected " + std::to_string(n) + " values, got " +
                  std::to_string(v.list.size()));
    std::vector<double> out;
    for (const std::string& s : v.list) {
      try {
        out.push_back(parse_double(s, key.c_str()));
      } catch (const RowError& e) {
        throw Error(where(file, v.line) + e.reason);
      }
    }
    return out;
  }
};

std::string strip_comment(const std::string& s) {
  for (size_t i = 0; i < s.size(); ++i)
    if (s[i] == '#' && (i == 0 || s[i - 1] == ' ' || s[i - 1] == '\t')) return s.substr(0, i);
  return s;
}

void parse_list_items(const std::string& body, std::vector<std::string>& items, const fs::path& file, int line) {
  if (trim(body).empty()) return;
  for (const std::string& item : split(body, ',')) {
    if (item.empty()) throw Error(where(file, line) + "empty item in list");
    items.push_back(item);
  }
}

Yaml parse_yaml(std::istream& in, const fs::path& file) {
  Yaml y;
  y.file = file;
  std::string raw;
  int line = 0;
  std::string section;  // current parent key with nested entries
  int section_indent = -1;
  // An open list: its key, and the text collected so far.
  std::string list_key;
  int list_line = 0;
  std::string list_text;
  bool in_list = false;
  while (std::getline(in, raw)) {
    ++line;
    if (!raw.empty() && raw.back() == '\r') raw.pop_back();
    if (line == 1 && raw.rfind("%YAML", 0) == 0) continue;
    if (raw.find('\t') != std::string::npos && !in_list)
      throw Error(where(file, line) + "tab character (YAML indentation must use spaces)");
    const std::string s = strip_comment(raw);
    if (trim(s).empty()) continue;
    if (in_list) {
      if (s.find(':') != std::string::npos || s.find('[') != std::string::npos)
        throw Error(where(file, list_line) + "'" + list_key + "': list not closed with ']' before line " +
                    std::to_string(line));
      list_text += " " + s;
      const size_t close = list_text.find(']');
      if (close != std::string::npos) {
        if (!trim(std::string_view(list_text).substr(close + 1)).empty())
          throw Error(where(file, line) + "unexpected text after ']'");
        YamlValue v;
        v.is_list = true;
        v.line = list_line;
        parse_list_items(list_text.substr(0, close), v.list, file, list_line);
        y.values[list_key] = std::move(v);
        in_list = false;
      }
      continue;
    }
    const int indent = static_cast<int>(s.find_first_not_of(' '));
    const std::string body = trim(s);
    if (body.rfind("---", 0) == 0 || body.rfind("...", 0) == 0) continue;  // document markers
    const size_t colon = body.find(':');
    if (colon == std::string::npos || colon == 0)
      throw Error(where(file, line) + "expected 'key: value', got '" + body + "'");
    const std::string key = trim(std::string_view(body).substr(0, colon));
    const std::string value = trim(std::string_view(body).substr(colon + 1));
    std::string full;
    if (indent == 0) {
      section.clear();
      section_indent = -1;
      full = key;
    } else {
      if (section.empty()) throw Error(where(file, line) + "unexpected indentation (no parent key)");
      if (section_indent < 0) section_indent = indent;
      if (indent != section_indent) throw Error(where(file, line) + "inconsistent indentation under '" + section + "'");
      full = section + "." + key;
    }
    if (y.values.count(full) || y.sections.count(full)) throw Error(where(file, line) + "duplicate key '" + full + "'");
    if (value.empty()) {
      if (indent != 0) throw Error(where(file, line) + "'" + full + "': empty value (only one level of nesting is read)");
      section = key;
      y.sections[key] = line;
      continue;
    }
    if (value[0] == '[') {
      const size_t close = value.find(']');
      if (close == std::string::npos) {
        in_list = true;
        list_key = full;
        list_line = line;
        list_text = value.substr(1);
      } else {
        if (!trim(std::string_view(value).substr(close + 1)).empty())
          throw Error(where(file, line) + "unexpected text after ']'");
        YamlValue v;
        v.is_list = true;
        v.line = line;
        parse_list_items(value.substr(1, close - 1), v.list, file, line);
        y.values[full] = std::move(v);
      }
      continue;
    }
    if (value[0] == '{' || value[0] == '&' || value[0] == '*' || value[0] == '|' || value[0] == '>')
      throw Error(where(file, line) + "'" + full + "': unsupported YAML construct '" + value.substr(0, 1) + "'");
    YamlValue v;
    v.scalar = value;
    if (v.scalar.size() >= 2 && (v.scalar.front() == '"' || v.scalar.front() == '\'') && v.scalar.back() == v.scalar.front())
      v.scalar = v.scalar.substr(1, v.scalar.size() - 2);
    v.line = line;
    y.values[full] = std::move(v);
  }
  if (in_list) throw Error(where(file, list_line) + "'" + list_key + "': list not closed with ']' before the end of the file");
  if (in.bad()) throw Error(file.string() + ": read error");
  return y;
}

Eigen::Matrix4d read_T_BS(const Yaml& y) {
  if (!y.sections.count("T_BS")) throw Error(y.file.string() + ": missing key 'T_BS'");
  const int line = y.sections.at("T_BS");
  const double rows = y.number("T_BS.rows"), cols = y.number("T_BS.cols");
  if (rows != 4 || cols != 4)
    throw Error(where(y.file, line) + "T_BS: expected rows: 4 and cols: 4, got " + y.text("T_BS.rows") + "x" +
                y.text("T_BS.cols"));
  const std::vector<double> d = y.numbers("T_BS.data", 16);
  Eigen::Matrix4d T;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T(r, c) = d[static_cast<size_t>(r * 4 + c)];  // row-major
  const int dl = y.get("T_BS.data").line;
  if (T(3, 0) != 0 || T(3, 1) != 0 || T(3, 2) != 0 || T(3, 3) != 1)
    throw Error(where(y.file, dl) + "T_BS: last row must be 0 0 0 1");
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const double orth = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  // Negated tests so that a NaN (from overflowing huge entries) is rejected too.
  if (!(orth <= 1e-6) || !(R.determinant() > 0))
    throw Error(where(y.file, dl) + "T_BS: the rotation part is not a rotation (|R^T R - I| = " + std::to_string(orth) +
                ", det " + std::to_string(R.determinant()) + ")");
  return T;
}

}  // namespace

// ---------------------------------------------------------------- files

CsvResult<ImuSample> read_imu_csv(const fs::path& file, const ReadOptions& opt) {
  std::ifstream in = open_or_throw(file);
  return read_imu_csv(in, file, opt);
}

CsvResult<ImuSample> read_imu_csv(std::istream& in, const fs::path& file, const ReadOptions& opt) {
  return read_csv<ImuSample>(in, file, {7}, opt, [](const std::vector<std::string>& f, const fs::path&) {
    ImuSample s;
    s.t_ns = parse_int64(f[0], "timestamp");
    static const char* names[6] = {"w_RS_S_x", "w_RS_S_y", "w_RS_S_z", "a_RS_S_x", "a_RS_S_y", "a_RS_S_z"};
    double v[6];
    for (size_t i = 0; i < 6; ++i) v[i] = parse_double(f[i + 1], names[i]);
    s.gyro_rad_s = Eigen::Vector3d(v[0], v[1], v[2]);
    s.accel_m_s2 = Eigen::Vector3d(v[3], v[4], v[5]);
    return s;
  });
}

CsvResult<GroundTruthState> read_ground_truth_csv(const fs::path& file, const ReadOptions& opt) {
  std::ifstream in = open_or_throw(file);
  return read_ground_truth_csv(in, file, opt);
}

CsvResult<GroundTruthState> read_ground_truth_csv(std::istream& in, const fs::path& file, const ReadOptions& opt) {
  return read_csv<GroundTruthState>(in, file, {17, 8}, opt, [](const std::vector<std::string>& f, const fs::path&) {
    static const char* names[16] = {"p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z", "v_x",
                                    "v_y", "v_z", "b_w_x", "b_w_y", "b_w_z", "b_a_x", "b_a_y", "b_a_z"};
    GroundTruthState g;
    g.t_ns = parse_int64(f[0], "timestamp");
    double v[16] = {};
    for (size_t i = 0; i + 1 < f.size(); ++i) v[i] = parse_double(f[i + 1], names[i]);
    g.has_velocity_and_biases = f.size() == 17;
    g.p_w_b = Eigen::Vector3d(v[0], v[1], v[2]);
    Eigen::Quaterniond q(v[3], v[4], v[5], v[6]);  // EuRoC: w first
    const double n = q.norm();
    if (std::abs(n - 1.0) > 1e-3)
      throw RowError{"quaternion (w x y z) has norm " + std::to_string(n) + ", expected 1 (within 1e-3)"};
    q.normalize();
    g.q_w_b = q;
    g.v_w_b = Eigen::Vector3d(v[7], v[8], v[9]);
    g.bias_gyro = Eigen::Vector3d(v[10], v[11], v[12]);
    g.bias_accel = Eigen::Vector3d(v[13], v[14], v[15]);
    return g;
  });
}

CsvResult<ImageEntry> read_image_list_csv(const fs::path& file, const ReadOptions& opt) {
  std::ifstream in = open_or_throw(file);
  return read_image_list_csv(in, file, opt);
}

CsvResult<ImageEntry> read_image_list_csv(std::istream& in, const fs::path& file, const ReadOptions& opt) {
  const fs::path dir = file.parent_path() / "data";
  return read_csv<ImageEntry>(in, file, {2}, opt, [&](const std::vector<std::string>& f, const fs::path& csv) {
    ImageEntry e;
    e.t_ns = parse_int64(f[0], "timestamp");
    if (f[1].empty()) throw RowError{"empty filename"};
    e.path = dir / f[1];
    e.list_file = csv;
    if (opt.check_images_exist) {
      std::error_code ec;
      if (!fs::is_regular_file(e.path, ec))
        throw RowError{"image " + e.path.string() + (fs::exists(e.path, ec) ? " is not a regular file" : " does not exist")};
    }
    return e;
  });
}

CameraCalibration read_camera_yaml(const fs::path& file) {
  std::ifstream in = open_or_throw(file);
  return read_camera_yaml(in, file);
}

CameraCalibration read_camera_yaml(std::istream& in, const fs::path& file) {
  const Yaml y = parse_yaml(in, file);
  CameraCalibration c;
  c.camera_model = y.text("camera_model");
  if (c.camera_model != "pinhole")
    throw Error(where(file, y.get("camera_model").line) + "camera_model '" + c.camera_model +
                "' is not supported (only pinhole)");
  c.distortion_model = y.text("distortion_model");
  if (c.distortion_model != "radial-tangential" && c.distortion_model != "radtan")
    throw Error(where(file, y.get("distortion_model").line) + "distortion_model '" + c.distortion_model +
                "' is not supported (only radial-tangential)");
  const std::vector<double> res = y.numbers("resolution", 2);
  const int res_line = y.get("resolution").line;
  // The upper bound keeps the conversion to int defined (any real camera is far below it).
  if (res[0] < 1 || res[1] < 1 || res[0] > kMaxResolution || res[1] > kMaxResolution || res[0] != std::floor(res[0]) ||
      res[1] != std::floor(res[1]))
    throw Error(where(file, res_line) + "resolution: expected two positive integers up to " +
                std::to_string(kMaxResolution));
  c.camera.width = static_cast<int>(res[0]);
  c.camera.height = static_cast<int>(res[1]);
  const std::vector<double> k = y.numbers("intrinsics", 4);
  if (k[0] <= 0 || k[1] <= 0) throw Error(where(file, y.get("intrinsics").line) + "intrinsics: fu and fv must be positive");
  c.camera.fx = k[0];
  c.camera.fy = k[1];
  c.camera.cx = k[2];
  c.camera.cy = k[3];
  const std::vector<double> d = y.numbers("distortion_coefficients", 4);
  c.camera.k1 = d[0];
  c.camera.k2 = d[1];
  c.camera.p1 = d[2];
  c.camera.p2 = d[3];
  c.rate_hz = y.number("rate_hz");
  if (c.rate_hz <= 0) throw Error(where(file, y.get("rate_hz").line) + "rate_hz must be positive");
  c.T_b_c = read_T_BS(y);
  return c;
}

namespace {
// b - a, saturated to int64's range: stamps far apart (valid int64 values of
// opposite sign) would overflow the plain difference.
int64_t saturating_diff(int64_t b, int64_t a) {
  constexpr int64_t hi = std::numeric_limits<int64_t>::max(), lo = std::numeric_limits<int64_t>::min();
  if (a < 0 && b > hi + a) return hi;
  if (a > 0 && b < lo + a) return lo;
  return b - a;
}
}  // namespace

ImuNoise default_imu_noise(const std::vector<ImuSample>& imu) {
  ImuNoise n;
  n.gyro_noise_density = 1.6968e-04;
  n.gyro_random_walk = 1.9393e-05;
  n.accel_noise_density = 2.0e-3;
  n.accel_random_walk = 3.0e-3;
  std::vector<int64_t> dts;
  for (size_t i = 1; i < imu.size(); ++i) dts.push_back(saturating_diff(imu[i].t_ns, imu[i - 1].t_ns));
  if (!dts.empty()) {
    std::nth_element(dts.begin(), dts.begin() + static_cast<std::ptrdiff_t>(dts.size() / 2), dts.end());
    if (dts[dts.size() / 2] > 0) n.rate_hz = 1e9 / static_cast<double>(dts[dts.size() / 2]);
  }
  return n;
}

namespace {
// 1.4826 * the median absolute deviation: the standard deviation of normal
// data, unmoved by a few wild values. Reorders `v`.
double robust_sigma(std::vector<double>& v) {
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  const double med = *mid;
  for (double& x : v) x = std::abs(x - med);
  std::nth_element(v.begin(), mid, v.end());
  return 1.4826 * *mid;
}
}  // namespace

MeasuredImuNoise measure_imu_noise(const std::vector<ImuSample>& imu) {
  MeasuredImuNoise m;
  const double rate = default_imu_noise(imu).rate_hz;
  if (imu.size() < 3 || !(rate > 0)) return m;
  std::vector<double> d(imu.size() - 1);
  const auto density = [&](auto value) {
    double sum_sq = 0;
    for (int k = 0; k < 3; ++k) {
      for (size_t i = 1; i < imu.size(); ++i) d[i - 1] = value(imu[i])[k] - value(imu[i - 1])[k];
      const double s = robust_sigma(d) / std::sqrt(2.0);
      sum_sq += s * s;
    }
    return std::sqrt(sum_sq / 3.0) / std::sqrt(rate);
  };
  m.gyro_noise_density = density([](const ImuSample& x) -> const Eigen::Vector3d& { return x.gyro_rad_s; });
  m.accel_noise_density = density([](const ImuSample& x) -> const Eigen::Vector3d& { return x.accel_m_s2; });
  return m;
}

ImuNoise at_least_measured(ImuNoise stated, const std::vector<ImuSample>& imu) {
  const MeasuredImuNoise m = measure_imu_noise(imu);
  stated.gyro_noise_density = std::max(stated.gyro_noise_density, m.gyro_noise_density);
  stated.accel_noise_density = std::max(stated.accel_noise_density, m.accel_noise_density);
  return stated;
}

ImuNoise EurocSequence::filter_imu_noise() const {
  return at_least_measured(imu_noise ? *imu_noise : default_imu_noise(imu), imu);
}

ImuNoise read_imu_yaml(const fs::path& file) {
  std::ifstream in = open_or_throw(file);
  return read_imu_yaml(in, file);
}

ImuNoise read_imu_yaml(std::istream& in, const fs::path& file) {
  const Yaml y = parse_yaml(in, file);
  ImuNoise n;
  auto positive = [&](const char* key) {
    const double v = y.number(key);
    if (v <= 0) throw Error(where(file, y.get(key).line) + key + " must be positive");
    return v;
  };
  n.gyro_noise_density = positive("gyroscope_noise_density");
  n.gyro_random_walk = positive("gyroscope_random_walk");
  n.accel_noise_density = positive("accelerometer_noise_density");
  n.accel_random_walk = positive("accelerometer_random_walk");
  n.rate_hz = positive("rate_hz");
  n.T_b_i = read_T_BS(y);
  return n;
}

namespace {

// CRC-32 as PNG uses it (ISO 3309, reflected polynomial 0xEDB88320), four
// bytes a step ("slicing by 4": a quarter of the byte-wise time, about 0.5 ms
// for a 360 kB EuRoC frame against about 4 ms to decode it).
uint32_t png_crc(const uint8_t* p, size_t n) {
  static constexpr auto tab = [] {
    std::array<std::array<uint32_t, 256>, 4> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[0][i] = c;
    }
    for (size_t k = 1; k < 4; ++k)
      for (size_t i = 0; i < 256; ++i) t[k][i] = (t[k - 1][i] >> 8) ^ t[0][t[k - 1][i] & 0xFFu];
    return t;
  }();
  uint32_t c = 0xFFFFFFFFu;
  size_t i = 0;
  for (; i + 4 <= n; i += 4) {
    c ^= uint32_t{p[i]} | uint32_t{p[i + 1]} << 8 | uint32_t{p[i + 2]} << 16 | uint32_t{p[i + 3]} << 24;
    c = tab[3][c & 0xFFu] ^ tab[2][(c >> 8) & 0xFFu] ^ tab[1][(c >> 16) & 0xFFu] ^ tab[0][c >> 24];
  }
  for (; i < n; ++i) c = tab[0][(c ^ p[i]) & 0xFFu] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

// libpng reports a truncated or damaged file on stderr itself before OpenCV
// returns an empty image, which would give the tools' one-line errors a
// second line naming no file. So a PNG's chunks (lengths, CRCs, the closing
// IEND) are checked before it is decoded. "" when sound, or when the bytes
// are not a PNG at all (OpenCV then decides).
std::string png_problem(const std::vector<uint8_t>& b) {
  static constexpr uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (b.size() < 8 || !std::equal(kSignature, kSignature + 8, b.begin())) return "";
  auto be32 = [&](size_t at) {
    return uint32_t{b[at]} << 24 | uint32_t{b[at + 1]} << 16 | uint32_t{b[at + 2]} << 8 | uint32_t{b[at + 3]};
  };
  for (size_t at = 8;;) {
    if (b.size() - at < 12)
      return "truncated PNG: the file ends at byte " + std::to_string(b.size()) + ", before its IEND chunk";
    const uint32_t len = be32(at);
    std::string type(reinterpret_cast<const char*>(&b[at + 4]), 4);
    if (!std::all_of(type.begin(), type.end(), [](char c) { return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z'); }))
      type = "?";  // damaged: not a chunk name worth printing
    const std::string chunk = "chunk '" + type + "' at byte " + std::to_string(at);
    if (len > b.size() - at - 12)
      return "truncated PNG: " + chunk + " holds " + std::to_string(len) + " bytes, the file ends at byte " +
             std::to_string(b.size());
    if (png_crc(&b[at + 4], size_t{len} + 4) != be32(at + 8 + len)) return "damaged PNG: " + chunk + " fails its CRC check";
    if (type == "IEND") return "";
    at += 12 + size_t{len};
  }
}

}  // namespace

GreyImage load_grey(const fs::path& file) {
  std::error_code ec;
  if (!fs::is_regular_file(file, ec))
    throw Error(file.string() + (fs::exists(file, ec) ? ": not a regular file" : ": no such image file"));
  std::vector<uint8_t> bytes;
  {
    std::ifstream in(file, std::ios::binary);
    if (!in) throw Error(file.string() + ": cannot open for reading");
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    if (in.bad()) throw Error(file.string() + ": read error");
  }
  const std::string problem = png_problem(bytes);
  if (!problem.empty()) throw Error(file.string() + ": cannot decode image (unreadable or corrupt): " + problem);
  if (bytes.size() > static_cast<size_t>(std::numeric_limits<int>::max()))
    throw Error(file.string() + ": image file too large (over 2 GiB)");
  cv::Mat m;
  if (!bytes.empty()) m = cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, bytes.data()), cv::IMREAD_UNCHANGED);
  if (m.empty()) throw Error(file.string() + ": cannot decode image (unreadable or corrupt)");
  if (m.channels() == 3 || m.channels() == 4) {
    cv::Mat g;
    cv::cvtColor(m, g, m.channels() == 3 ? cv::COLOR_BGR2GRAY : cv::COLOR_BGRA2GRAY);
    m = g;
  } else if (m.channels() != 1) {
    throw Error(file.string() + ": unsupported image with " + std::to_string(m.channels()) + " channels");
  }
  if (m.depth() == CV_16U) {
    cv::Mat e;
    m.convertTo(e, CV_8U, 1.0 / 257.0);
    m = e;
  } else if (m.depth() != CV_8U) {
    throw Error(file.string() + ": unsupported pixel depth (expected 8- or 16-bit)");
  }
  GreyImage out;
  out.rows = m.rows;
  out.cols = m.cols;
  out.data.resize(static_cast<size_t>(m.rows) * static_cast<size_t>(m.cols));
  for (int r = 0; r < m.rows; ++r)
    std::copy_n(m.ptr<uint8_t>(r), m.cols, out.data.data() + static_cast<size_t>(r) * static_cast<size_t>(m.cols));
  return out;
}

// ---------------------------------------------------------------- sequences

namespace {
template <class T>
const T& require(const std::optional<T>& v, const fs::path& file) {
  if (!v) throw Error(file.string() + ": no such file (required here)");
  return *v;
}
template <class T>
const std::vector<T>& require(const std::vector<T>& v, const fs::path& file) {
  std::error_code ec;
  if (v.empty()) throw Error(file.string() + (fs::exists(file, ec) ? ": no data rows" : ": no such file (required here)"));
  return v;
}
}  // namespace

const CameraCalibration& EurocSequence::require_camera() const { return require(camera, mav0 / "cam0" / "sensor.yaml"); }
const ImuNoise& EurocSequence::require_imu_noise() const { return require(imu_noise, mav0 / "imu0" / "sensor.yaml"); }
const std::vector<ImageEntry>& EurocSequence::require_images() const { return require(images, mav0 / "cam0" / "data.csv"); }
const std::vector<ImuSample>& EurocSequence::require_imu() const { return require(imu, mav0 / "imu0" / "data.csv"); }
const std::vector<GroundTruthState>& EurocSequence::require_ground_truth() const {
  return require(ground_truth, ground_truth_file.empty() ? mav0 / "state_groundtruth_estimate0" / "data.csv" : ground_truth_file);
}

EurocSequence read_euroc(const fs::path& root, const ReadOptions& opt) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) throw Error(root.string() + ": no such directory (expected a EuRoC sequence or its mav0 folder)");
  EurocSequence seq;
  if (fs::is_directory(root / "mav0", ec))
    seq.mav0 = root / "mav0";
  else if (fs::is_directory(root / "cam0", ec) || fs::is_directory(root / "imu0", ec) ||
           fs::is_directory(root / "state_groundtruth_estimate0", ec) || fs::is_directory(root / "gt0", ec))
    seq.mav0 = root;
  else
    throw Error(root.string() + ": not a EuRoC folder (no mav0/, cam0/, imu0/, state_groundtruth_estimate0/ or gt0/)");
  const fs::path& m = seq.mav0;
  auto append = [&](const std::vector<std::string>& s) { seq.skipped.insert(seq.skipped.end(), s.begin(), s.end()); };
  bool any = false;
  if (fs::exists(m / "cam0" / "data.csv", ec)) {
    auto r = read_image_list_csv(m / "cam0" / "data.csv", opt);
    seq.images = std::move(r.rows);
    append(r.skipped);
    any = true;
  }
  if (fs::exists(m / "cam0" / "sensor.yaml", ec)) seq.camera = read_camera_yaml(m / "cam0" / "sensor.yaml");
  if (fs::exists(m / "imu0" / "data.csv", ec)) {
    auto r = read_imu_csv(m / "imu0" / "data.csv", opt);
    seq.imu = std::move(r.rows);
    append(r.skipped);
    any = true;
  }
  if (fs::exists(m / "imu0" / "sensor.yaml", ec)) seq.imu_noise = read_imu_yaml(m / "imu0" / "sensor.yaml");
  for (const char* gt : {"state_groundtruth_estimate0", "gt0"}) {
    const fs::path f = m / gt / "data.csv";
    if (fs::exists(f, ec)) {
      auto r = read_ground_truth_csv(f, opt);
      seq.ground_truth = std::move(r.rows);
      seq.ground_truth_file = f;
      append(r.skipped);
      any = true;
      break;
    }
  }
  if (!any)
    throw Error(m.string() + ": no data (none of cam0/data.csv, imu0/data.csv, state_groundtruth_estimate0/data.csv, gt0/data.csv)");
  return seq;
}

ImageStream::ImageStream(std::vector<ImageEntry> entries, std::optional<SensorFit> fit)
    : entries_(std::move(entries)), fit_(fit) {}

std::optional<Frame> ImageStream::next() {
  if (pos_ >= entries_.size()) return std::nullopt;
  const ImageEntry& e = entries_[pos_];
  const std::string listed =
      e.list_file.empty() ? std::string() : " (listed at " + e.list_file.string() + ":" + std::to_string(e.line) + ")";
  Frame f;
  f.index = pos_;
  f.t_ns = e.t_ns;
  f.path = e.path;
  try {
    f.image = load_grey(e.path);
    if (fit_) {
      if (f.image.cols != fit_->src_w || f.image.rows != fit_->src_h)
        throw Error(e.path.string() + ": image is " + std::to_string(f.image.cols) + "x" + std::to_string(f.image.rows) +
                    ", expected " + std::to_string(fit_->src_w) + "x" + std::to_string(fit_->src_h));
      f.image = fit_image(f.image, *fit_);
    }
  } catch (const Error& err) {
    throw Error(err.what() + listed);
  }
  ++pos_;
  return f;
}

}  // namespace dataset
