// Reliability inputs (docs/fuzzing.md): every file of fuzz/corpus/<target>/
// and fuzz/regressions/<target>/ replayed through the fuzz targets' own
// checks (fuzz/harness/checks.hpp), so that a finding dropped into
// fuzz/regressions/ is a test of the normal suite; then each past finding
// with the clear error (or the correct result) it must now give, and the
// in-memory readers against the path readers on the same text.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "dataset/euroc.hpp"
#include "eval/trajectory.hpp"
#include "fpsp/kernel.hpp"
#include "fpsp/text.hpp"
#include "harness/checks.hpp"

namespace {

namespace fs = std::filesystem;
using Catch::Matchers::Contains;
using Catch::Matchers::StartsWith;

const fs::path kFuzz = fs::path(BITVIO_SOURCE_DIR) / "fuzz";

std::string slurp(const fs::path& f) {
  std::ifstream in(f, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<fs::path> files_in(const fs::path& dir) {
  std::vector<fs::path> out;
  if (fs::is_directory(dir))
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_regular_file()) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

using Check = bool (*)(std::string_view);
struct Target {
  const char* name;
  Check check;
};
const Target kTargets[] = {{"kernel_text", reliability::check_kernel_text},
                           {"euroc_csv", reliability::check_euroc_csv},
                           {"euroc_yaml", reliability::check_euroc_yaml},
                           {"trajectory", reliability::check_trajectory}};

// A unique scratch directory, removed at the end of the scope.
struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("bitvio_reliability_" + std::to_string(::getpid()));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

std::string what_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("reliability: the seed corpora are valid examples, checked as the fuzzers check them", "[reliability]") {
  for (const Target& t : kTargets) {
    const std::vector<fs::path> seeds = files_in(kFuzz / "corpus" / t.name);
    INFO("target " << t.name);
    REQUIRE(seeds.size() >= 4);
    for (const fs::path& f : seeds) {
      INFO("seed " << f.string());
      const std::string text = slurp(f);
      CHECK(text.size() <= 8192);  // the fuzzers' -max_len
      bool accepted = false;
      REQUIRE_NOTHROW(accepted = t.check(text));
      // Each seed is accepted by at least one entry point (in strict or lenient mode).
      CHECK(accepted);
    }
  }
}

TEST_CASE("reliability: every regression input replays without a finding", "[reliability]") {
  size_t n = 0;
  for (const Target& t : kTargets) {
    for (const fs::path& f : files_in(kFuzz / "regressions" / t.name)) {
      INFO("regression " << f.string());
      const std::string text = slurp(f);
      REQUIRE_NOTHROW(t.check(text));
      ++n;
    }
  }
  CHECK(n >= 8);  // the findings listed in docs/fuzzing.md
}

TEST_CASE("reliability: past findings give a clear error or the right result", "[reliability]") {
  const fs::path reg = kFuzz / "regressions";

  SECTION("kernel text: an iteration count beyond the program store is a rule error, not a hang") {
    const std::string text = slurp(reg / "kernel_text" / "gauss_iterations_2147483647.txt");
    try {
      fpsp::parse_kernels(text, "g.txt", "g");
      FAIL("accepted");
    } catch (const fpsp::KernelError& e) {
      CHECK_THAT(std::string(e.what()), Contains("at g.txt:1") && Contains("(iterations) must be at most 1024"));
    }
    // The largest count the store allows still records (and then overflows the store at finish, as before).
    CHECK_THAT(what_of([] { fpsp::parse_kernels("gauss(A, B, 1024);", "g.txt", "g"); }),
               Contains("program of 2049 ICWs exceeds the device's 1024-ICW program store"));
    CHECK(fpsp::parse_kernels("gauss(A, B, 511);", "g.txt", "g")[0].size() == 1023);  // 2 n + 1
  }

  SECTION("camera yaml: a resolution beyond int is refused (was a float-to-int cast out of range)") {
    std::ifstream in(reg / "euroc_yaml" / "resolution_3e9.yaml");
    CHECK_THAT(what_of([&] { dataset::read_camera_yaml(in, "cam0/sensor.yaml"); }),
               StartsWith("cam0/sensor.yaml:6: resolution: expected two positive integers up to 65536"));
  }

  SECTION("T_BS rows: 1e300 is reported as written (was a float-to-int cast out of range)") {
    std::ifstream in(reg / "euroc_yaml" / "t_bs_rows_1e300.yaml");
    CHECK_THAT(what_of([&] { dataset::read_imu_yaml(in, "imu0/sensor.yaml"); }),
               StartsWith("imu0/sensor.yaml:1: T_BS: expected rows: 4 and cols: 4, got 1e300x4"));
  }

  SECTION("T_BS: a rotation part whose check overflows (inf and NaN) is refused") {
    // R^T R of these entries holds inf and inf - inf = NaN; the check is written so that NaN fails it.
    std::istringstream in(
        "T_BS:\n  cols: 4\n  rows: 4\n  data: [1e200, 1e200, 0, 0, 1e200, -1e200, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n"
        "rate_hz: 200\ngyroscope_noise_density: 1\ngyroscope_random_walk: 1\naccelerometer_noise_density: 1\n"
        "accelerometer_random_walk: 1\n");
    CHECK_THAT(what_of([&] { dataset::read_imu_yaml(in, "imu0/sensor.yaml"); }),
               StartsWith("imu0/sensor.yaml:4: T_BS: the rotation part is not a rotation"));
  }

  SECTION("IMU stamps of opposite sign far apart: the median interval saturates (was a signed overflow)") {
    std::ifstream in(reg / "euroc_csv" / "imu_stamps_far_apart.csv");
    const auto r = dataset::read_imu_csv(in, "imu0/data.csv");
    REQUIRE(r.rows.size() == 2);
    const dataset::ImuNoise n = dataset::default_imu_noise(r.rows);
    // The true interval 1.8e19 ns exceeds int64; it saturates at INT64_MAX ns.
    CHECK(n.rate_hz == Approx(1e9 / static_cast<double>(std::numeric_limits<int64_t>::max())));
  }

  SECTION("TUM: a stamp beyond int64 nanoseconds is refused (llround was out of range)") {
    std::ifstream in(reg / "trajectory" / "tum_stamp_1e10_s.txt");
    CHECK_THAT(what_of([&] { eval::read_trajectory(in, "t.txt"); }),
               StartsWith("t.txt:1: timestamp 10000000000.000000 s is out of range"));
    // Just inside the range still reads, to the nanosecond the double holds.
    std::istringstream ok("9000000000 0 0 0 0 0 0 1\n");
    CHECK(eval::read_trajectory(ok, "t.txt").poses[0].t_ns == 9000000000LL * 1000000000LL);
  }

  SECTION("TUM: huge quaternion components normalise") {
    // 1e200: the squared norm overflows (was zeroed); 1.5e308: Eigen's
    // stableNormalize overflows in sqrt(z) * max (zeroed again).
    for (const char* f : {"tum_huge_quaternion.txt", "tum_quaternion_1.5e308.txt"}) {
      INFO(f);
      std::ifstream in(reg / "trajectory" / f);
      const eval::ReadResult r = eval::read_trajectory(in, "t.txt");
      REQUIRE(r.poses.size() == 2);
      const Eigen::Quaterniond& q = r.poses[0].q_w_b;
      CHECK(q.x() == Approx(std::sqrt(0.5)));
      CHECK(q.y() == Approx(std::sqrt(0.5)));
      CHECK(q.z() == 0);
      CHECK(q.w() == 0);
    }
  }

  SECTION("KITTI: matrices that are no rotation are refused (were NaN or a made-up rotation)") {
    std::ifstream huge(reg / "trajectory" / "kitti_huge_matrix.txt");
    CHECK_THAT(what_of([&] { eval::read_trajectory(huge, "k.txt"); }),
               StartsWith("k.txt:1: the 3 x 3 part is not a rotation"));
    std::ifstream zero(reg / "trajectory" / "kitti_zero_matrix.txt");
    CHECK_THAT(what_of([&] { eval::read_trajectory(zero, "k.txt"); }),
               StartsWith("k.txt:1: the 3 x 3 part is not a rotation"));
    // Rounded rotations still read; in lenient mode a refused row keeps its frame index.
    std::istringstream mixed(
        "0.999999 0 0 0 0 1 0 0 0 0 1 0\n0 0 0 0 0 0 0 0 0 0 0 0\n0 -1 0 4 1 0 0 5 0 0 1 6\n");
    eval::ReadOptions o;
    o.lenient = true;
    const eval::ReadResult r = eval::read_trajectory(mixed, "k.txt", o);
    REQUIRE(r.poses.size() == 2);
    CHECK(r.skipped.size() == 1);
    CHECK(r.poses[1].t_ns == 200000000);  // pose 2 at 10 Hz
  }
}

TEST_CASE("reliability: the in-memory readers equal the path readers", "[reliability]") {
  TempDir tmp;
  const auto write = [&](const std::string& rel, const std::string& text) {
    const fs::path p = tmp.path / rel;
    fs::create_directories(p.parent_path());
    std::ofstream(p, std::ios::binary) << text;
    return p;
  };
  const std::string imu = "#t,wx,wy,wz,ax,ay,az\n1,0,0,0,0,0,9.8\n2,0.1,0,0,0,0,9.8\n2,0,0,0,0,0,9.8\n";
  const fs::path imu_file = write("imu0/data.csv", imu);
  dataset::ReadOptions lenient;
  lenient.lenient = true;
  std::istringstream imu_in(imu);
  const auto from_path = dataset::read_imu_csv(imu_file, lenient);
  const auto from_stream = dataset::read_imu_csv(imu_in, imu_file, lenient);
  REQUIRE(from_path.rows.size() == 2);
  REQUIRE(from_stream.rows.size() == 2);
  CHECK(from_stream.rows[1].gyro_rad_s == from_path.rows[1].gyro_rad_s);
  CHECK(from_stream.skipped == from_path.skipped);
  CHECK_THAT(from_path.skipped.at(0), StartsWith(imu_file.string() + ":4: duplicate timestamp 2"));
  // The strict error is the same text both ways.
  std::istringstream imu_in2(imu);
  CHECK(what_of([&] { dataset::read_imu_csv(imu_file); }) ==
        what_of([&] { dataset::read_imu_csv(imu_in2, imu_file); }));

  const std::string gt = "1,0,0,0,1,0,0,0\n2,0,0,0,2,0,0,0\n";
  const fs::path gt_file = write("gt0/data.csv", gt);
  std::istringstream gt_in(gt);
  CHECK(what_of([&] { dataset::read_ground_truth_csv(gt_file); }) ==
        what_of([&] { dataset::read_ground_truth_csv(gt_in, gt_file); }));
  CHECK_THAT(what_of([&] { dataset::read_ground_truth_csv(gt_file); }), StartsWith(gt_file.string() + ":2: quaternion"));

  const std::string list = "#t,filename\n5,a.png\n";
  const fs::path list_file = write("cam0/data.csv", list);
  std::istringstream list_in(list);
  dataset::ReadOptions no_stat;
  no_stat.check_images_exist = false;
  const auto entries = dataset::read_image_list_csv(list_in, list_file, no_stat);
  REQUIRE(entries.rows.size() == 1);
  CHECK(entries.rows[0].path == tmp.path / "cam0" / "data" / "a.png");
  CHECK(entries.rows[0].line == 2);
  std::istringstream list_in2(list);
  CHECK(what_of([&] { dataset::read_image_list_csv(list_file); }) ==
        what_of([&] { dataset::read_image_list_csv(list_in2, list_file); }));
  CHECK_THAT(what_of([&] { dataset::read_image_list_csv(list_file); }), Contains("a.png does not exist"));

  const std::string yaml = slurp(kFuzz / "corpus" / "euroc_yaml" / "cam0_sensor.yaml");
  const fs::path yaml_file = write("cam0/sensor.yaml", yaml);
  std::istringstream yaml_in(yaml);
  const dataset::CameraCalibration a = dataset::read_camera_yaml(yaml_file), b = dataset::read_camera_yaml(yaml_in, yaml_file);
  CHECK(a.camera.fx == b.camera.fx);
  CHECK(a.T_b_c == b.T_b_c);
  CHECK(a.camera.width == 752);
  const std::string bad_yaml = "rate_hz: [1, 2\nresolution: 3\n";
  const fs::path bad_file = write("imu0/sensor.yaml", bad_yaml);
  std::istringstream bad_in(bad_yaml);
  CHECK(what_of([&] { dataset::read_imu_yaml(bad_file); }) == what_of([&] { dataset::read_imu_yaml(bad_in, bad_file); }));
  CHECK_THAT(what_of([&] { dataset::read_imu_yaml(bad_file); }), StartsWith(bad_file.string() + ":1: 'rate_hz': list not closed"));
  // Only the path form can fail to open.
  CHECK_THAT(what_of([&] { dataset::read_imu_yaml(tmp.path / "none.yaml"); }), Contains("no such file"));

  const std::string tum = "1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n";
  const fs::path tum_file = write("t.txt", tum);
  std::istringstream tum_in(tum);
  CHECK(what_of([&] { eval::read_trajectory(tum_file.string()); }) ==
        what_of([&] { eval::read_trajectory(tum_in, tum_file.string()); }));
  CHECK_THAT(what_of([&] { eval::read_trajectory(tum_file.string()); }),
             StartsWith(tum_file.string() + ":2: timestamp goes back in time"));
  std::istringstream empty("# nothing\n");
  CHECK(what_of([&] { eval::read_trajectory(empty, "e.txt"); }) == "e.txt: no poses");
}
