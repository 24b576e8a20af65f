// The dataset library (host/include/dataset/, docs/datasets.md): EuRoC
// reading on the real excerpts in ../shared/data/euroc (V1_01 head with
// images, V1_02 IMU + ground truth), the camera model against numerical
// derivatives and OpenCV, the fitting to the 256x256 sensor against the
// pixels it produces (and fpsp::load_image), and bad input.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <Eigen/Dense>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <vector>

#include "dataset/camera.hpp"
#include "dataset/euroc.hpp"
#include "fpsp/image.hpp"

namespace {

namespace fs = std::filesystem;
using Catch::Matchers::Contains;

fs::path euroc_dir(const char* name) {
  const fs::path p = fs::path(BITVIO_SOURCE_DIR) / ".." / "shared" / "data" / "euroc" / name;
  if (!fs::is_directory(p / "mav0"))
    FAIL("EuRoC data missing: expected " << p.string() << "/mav0 (../shared/data/euroc beside the repository)");
  return p;
}

// Data lines of a CSV counted independently of the library.
size_t count_data_lines(const fs::path& f) {
  std::ifstream in(f);
  std::string s;
  size_t n = 0;
  while (std::getline(in, s))
    if (!s.empty() && s[0] != '#') ++n;
  return n;
}

// Throws, and the message contains every part.
void expect_error(const std::function<void()>& fn, std::initializer_list<std::string> parts) {
  bool threw = false;
  try {
    fn();
  } catch (const dataset::Error& e) {
    threw = true;
    const std::string msg = e.what();
    INFO("message: " << msg);
    for (const std::string& p : parts) CHECK_THAT(msg, Contains(p));
  }
  INFO("expected a dataset::Error containing " << *parts.begin());
  CHECK(threw);
}

struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("bitvio_test_dataset_" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  fs::path write(const std::string& rel, const std::string& text) const {
    const fs::path p = path / rel;
    fs::create_directories(p.parent_path());
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
};

const char* kImuHeader =
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m "
    "s^-2],a_RS_S_z [m s^-2]\n";

dataset::PinholeRadTan euroc_cam0() {
  dataset::PinholeRadTan c;
  c.width = 752;
  c.height = 480;
  c.fx = 458.654;
  c.fy = 457.296;
  c.cx = 367.215;
  c.cy = 248.375;
  c.k1 = -0.28340811;
  c.k2 = 0.07395907;
  c.p1 = 0.00019359;
  c.p2 = 1.76187114e-05;
  return c;
}

}  // namespace

// ------------------------------------------------------------------ real data

TEST_CASE("EuRoC V1_01 head: image list, streamed frames and calibration", "[dataset]") {
  const fs::path root = euroc_dir("V1_01_easy_head");
  const dataset::EurocSequence seq = dataset::read_euroc(root);
  CHECK(seq.skipped.empty());

  // Images: as many as data.csv lines and PNG files.
  const size_t lines = count_data_lines(root / "mav0" / "cam0" / "data.csv");
  size_t pngs = 0;
  for (const auto& e : fs::directory_iterator(root / "mav0" / "cam0" / "data"))
    if (e.path().extension() == ".png") ++pngs;
  REQUIRE(lines == 40);
  REQUIRE(seq.images.size() == lines);
  CHECK(pngs == lines);
  CHECK(seq.images.front().t_ns == 1403715273262142976LL);
  CHECK(seq.images.front().path.filename() == "1403715273262142976.png");
  CHECK(seq.images.front().line == 2);
  CHECK(seq.images.back().t_ns == 1403715275212143104LL);

  dataset::ImageStream stream(seq.images);
  size_t n = 0;
  while (auto f = stream.next()) {
    CHECK(f->index == n);
    CHECK(f->t_ns == seq.images[n].t_ns);
    REQUIRE(f->image.cols == 752);
    REQUIRE(f->image.rows == 480);
    REQUIRE(f->image.data.size() == 752u * 480u);
    ++n;
  }
  CHECK(n == lines);
  CHECK(!stream.next());

  // cam0/sensor.yaml.
  const dataset::CameraCalibration& cal = seq.require_camera();
  CHECK(cal.camera_model == "pinhole");
  CHECK(cal.distortion_model == "radial-tangential");
  CHECK(cal.camera.width == 752);
  CHECK(cal.camera.height == 480);
  CHECK(cal.camera.fx == 458.654);
  CHECK(cal.camera.fy == 457.296);
  CHECK(cal.camera.cx == 367.215);
  CHECK(cal.camera.cy == 248.375);
  CHECK(cal.camera.k1 == -0.28340811);
  CHECK(cal.camera.k2 == 0.07395907);
  CHECK(cal.camera.p1 == 0.00019359);
  CHECK(cal.camera.p2 == 1.76187114e-05);
  CHECK(cal.rate_hz == 20);
  // T_BS row-major.
  CHECK(cal.T_b_c(0, 0) == 0.0148655429818);
  CHECK(cal.T_b_c(0, 1) == -0.999880929698);
  CHECK(cal.T_b_c(0, 3) == -0.0216401454975);
  CHECK(cal.T_b_c(1, 0) == 0.999557249008);
  CHECK(cal.T_b_c(1, 3) == -0.064676986768);
  CHECK(cal.T_b_c(2, 0) == -0.0257744366974);
  CHECK(cal.T_b_c(2, 3) == 0.00981073058949);
  CHECK(cal.T_b_c.row(3) == Eigen::RowVector4d(0, 0, 0, 1));

  // imu0/sensor.yaml.
  const dataset::ImuNoise& noise = seq.require_imu_noise();
  CHECK(noise.gyro_noise_density == 1.6968e-04);
  CHECK(noise.gyro_random_walk == 1.9393e-05);
  CHECK(noise.accel_noise_density == 2.0000e-3);
  CHECK(noise.accel_random_walk == 3.0000e-3);
  CHECK(noise.rate_hz == 200);
  CHECK(noise.T_b_i == Eigen::Matrix4d::Identity());

  // IMU and ground truth of the head excerpt.
  CHECK(seq.imu.size() == count_data_lines(root / "mav0" / "imu0" / "data.csv"));
  CHECK(seq.imu.size() == 6000);
  CHECK(seq.ground_truth_file.filename() == "data.csv");
  CHECK(seq.ground_truth_file.parent_path().filename() == "state_groundtruth_estimate0");
  CHECK(seq.ground_truth.size() == 2895);
  const dataset::GroundTruthState& g = seq.ground_truth.front();
  CHECK(g.t_ns == 1403715273262142976LL);
  CHECK(g.p_w_b.x() == 0.878895);
  CHECK(g.q_w_b.w() == Approx(0.069433).margin(1e-5));
  CHECK(g.q_w_b.x() == Approx(-0.824237).margin(1e-5));

  // The mav0 folder is accepted too.
  const dataset::EurocSequence seq2 = dataset::read_euroc(root / "mav0");
  CHECK(seq2.images.size() == seq.images.size());
  CHECK(seq2.mav0 == seq.mav0);
}

TEST_CASE("IMU noise: measured from successive differences against a known density", "[dataset]") {
  // 200 Hz samples: white noise of known density on a slow motion (a
  // sinusoid whose change per sample is well below the noise), plus a few
  // spikes the robust spread must ignore.
  constexpr double rate = 200.0, gyro_n = 2.5e-3, acc_n = 7e-2;  // densities per sqrt(Hz)
  std::mt19937 rng(17);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<dataset::ImuSample> imu(20000);
  for (size_t i = 0; i < imu.size(); ++i) {
    const double t = static_cast<double>(i) / rate;
    imu[i].t_ns = static_cast<int64_t>(i) * 5'000'000;
    for (int k = 0; k < 3; ++k) {
      imu[i].gyro_rad_s[k] = 0.3 * std::sin(0.5 * t + k) + gyro_n * std::sqrt(rate) * g(rng);
      imu[i].accel_m_s2[k] = 9.81 * (k == 2) + 0.5 * std::sin(0.7 * t + k) + acc_n * std::sqrt(rate) * g(rng);
    }
    if (i % 997 == 0) imu[i].accel_m_s2[0] += 50.0;  // spikes: 20 of 20,000
  }
  const dataset::MeasuredImuNoise m = dataset::measure_imu_noise(imu);
  CHECK(m.gyro_noise_density == Approx(gyro_n).epsilon(0.03));
  CHECK(m.accel_noise_density == Approx(acc_n).epsilon(0.03));
  // The floor raises only what is below the measurement.
  dataset::ImuNoise stated = dataset::default_imu_noise(imu);
  CHECK(stated.rate_hz == Approx(rate));
  stated.gyro_noise_density = 1e-2;  // above the measurement: kept
  const dataset::ImuNoise n = dataset::at_least_measured(stated, imu);
  CHECK(n.gyro_noise_density == 1e-2);
  CHECK(n.accel_noise_density == m.accel_noise_density);  // the datasheet's 2e-3 raised
  CHECK(n.accel_random_walk == stated.accel_random_walk);
  CHECK(n.gyro_random_walk == stated.gyro_random_walk);
  CHECK(n.rate_hz == stated.rate_hz);
  // Too few samples: nothing measured, nothing raised.
  const std::vector<dataset::ImuSample> two(imu.begin(), imu.begin() + 2);
  CHECK(dataset::measure_imu_noise(two).accel_noise_density == 0);
  CHECK(dataset::at_least_measured(stated, two).accel_noise_density == stated.accel_noise_density);
}

TEST_CASE("EuRoC V1_02 excerpt: IMU and gt0 ground truth", "[dataset]") {
  const fs::path root = euroc_dir("V1_02_medium_imu_gt");
  const dataset::EurocSequence seq = dataset::read_euroc(root);
  CHECK(seq.skipped.empty());
  CHECK(seq.images.empty());
  CHECK(!seq.camera);
  CHECK(!seq.imu_noise);  // this excerpt has no imu0/sensor.yaml
  expect_error([&] { seq.require_camera(); }, {"cam0", "sensor.yaml", "no such file"});
  expect_error([&] { seq.require_images(); }, {"cam0", "data.csv"});

  // IMU.
  const auto& imu = seq.require_imu();
  REQUIRE(imu.size() == count_data_lines(root / "mav0" / "imu0" / "data.csv"));
  REQUIRE(imu.size() == 7999);
  CHECK(imu[0].t_ns == 1403715523912140000LL);
  CHECK(imu[0].gyro_rad_s == Eigen::Vector3d(-0.0006981317, 0.0195476876, 0.0767944871));
  CHECK(imu[0].accel_m_s2 == Eigen::Vector3d(9.218251, 0.3023717083, -3.1544724167));
  CHECK(imu[1].t_ns == 1403715523917140000LL);
  CHECK(imu.back().t_ns == 1403715563902140000LL);
  for (size_t i = 1; i < imu.size(); ++i) REQUIRE(imu[i].t_ns > imu[i - 1].t_ns);
  const double rate = static_cast<double>(imu.size() - 1) / (static_cast<double>(imu.back().t_ns - imu.front().t_ns) * 1e-9);
  CHECK(rate == Approx(200.0).margin(0.5));
  // Still at the start: the specific force is about g.
  CHECK(imu[0].accel_m_s2.norm() == Approx(9.81).margin(0.3));
  // The flight's vibration, measured: far above the ADIS16448 datasheet's
  // white noise (gyro 1.7e-4, accel 2e-3), as the rotors shake the IMU.
  const dataset::MeasuredImuNoise vib = dataset::measure_imu_noise(imu);
  CHECK(vib.gyro_noise_density == Approx(2.57e-3).epsilon(0.02));
  CHECK(vib.accel_noise_density == Approx(7.27e-2).epsilon(0.02));

  // Ground truth from gt0/.
  CHECK(seq.ground_truth_file.parent_path().filename() == "gt0");
  const auto& gt = seq.require_ground_truth();
  REQUIRE(gt.size() == count_data_lines(root / "mav0" / "gt0" / "data.csv"));
  REQUIRE(gt.size() == 3340);
  const dataset::GroundTruthState& g = gt[0];
  CHECK(g.t_ns == 1403715524922140000LL);
  CHECK(g.p_w_b == Eigen::Vector3d(0.515292, 1.996597, 0.971028));
  // Stored w x y z; normalised (the file's norm is 1 to ~1e-6).
  const Eigen::Quaterniond q_file(0.161869, 0.790012, -0.205215, 0.554587);
  CHECK(g.q_w_b.w() == Approx(q_file.w() / q_file.norm()).epsilon(1e-12));
  CHECK(g.q_w_b.x() == Approx(q_file.x() / q_file.norm()).epsilon(1e-12));
  CHECK(g.q_w_b.y() == Approx(q_file.y() / q_file.norm()).epsilon(1e-12));
  CHECK(g.q_w_b.z() == Approx(q_file.z() / q_file.norm()).epsilon(1e-12));
  CHECK(g.v_w_b == Eigen::Vector3d(-0.006748, -0.01478, -0.00455));
  CHECK(g.bias_gyro == Eigen::Vector3d(-0.002153, 0.020744, 0.075806));
  CHECK(g.bias_accel == Eigen::Vector3d(-0.013337, 0.103464, 0.093086));
  CHECK(gt.back().t_ns == 1403715608397140000LL);
  for (size_t i = 0; i < gt.size(); ++i) {
    REQUIRE(std::abs(gt[i].q_w_b.norm() - 1.0) < 1e-12);
    if (i) REQUIRE(gt[i].t_ns > gt[i - 1].t_ns);
  }
  const double gt_rate = static_cast<double>(gt.size() - 1) / (static_cast<double>(gt.back().t_ns - gt.front().t_ns) * 1e-9);
  CHECK(gt_rate == Approx(40.0).margin(0.1));
}

// ------------------------------------------------------------------ camera

TEST_CASE("Camera: distortion inverse, project/unproject, Jacobian, OpenCV", "[dataset]") {
  const dataset::PinholeRadTan cam = euroc_cam0();

  // unproject then project returns the pixel over the whole image.
  double worst = 0;
  for (int v = 0; v < cam.height; v += 16)
    for (int u = 0; u < cam.width; u += 16) {
      bool ok = false;
      const Eigen::Vector2d uv(u, v);
      const Eigen::Vector3d ray = cam.unproject(uv, &ok);
      REQUIRE(ok);
      CHECK(ray.z() == 1.0);
      Eigen::Vector2d back;
      REQUIRE(cam.project(2.5 * ray, &back));
      worst = std::max(worst, (back - uv).norm());
    }
  CHECK(worst < 1e-8);

  // Points behind the camera are rejected.
  Eigen::Vector2d uv(-1, -1);
  CHECK(!cam.project(Eigen::Vector3d(0.1, 0.2, -1.0), &uv));
  CHECK(!cam.project(Eigen::Vector3d(0.1, 0.2, 0.0), &uv));
  CHECK(uv == Eigen::Vector2d(-1, -1));

  // Analytic Jacobian against central differences.
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(0.3, -0.2, 1.5), Eigen::Vector3d(-0.6, 0.4, 1.1),
                                   Eigen::Vector3d(0.01, 0.02, 3.0), Eigen::Vector3d(0.7, 0.45, 1.0)}) {
    Eigen::Matrix<double, 2, 3> J;
    Eigen::Vector2d uv0;
    REQUIRE(cam.project(p, &uv0, &J));
    Eigen::Matrix<double, 2, 3> Jn;
    const double h = 1e-6;
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d a = p, b = p;
      a[k] += h;
      b[k] -= h;
      Eigen::Vector2d ua, ub;
      REQUIRE(cam.project(a, &ua));
      REQUIRE(cam.project(b, &ub));
      Jn.col(k) = (ua - ub) / (2 * h);
    }
    INFO("p = " << p.transpose() << "\nJ =\n" << J << "\nnumeric =\n" << Jn);
    CHECK((J - Jn).cwiseAbs().maxCoeff() < 1e-5 * std::max(1.0, J.cwiseAbs().maxCoeff()));
  }

  // Same pixels as OpenCV's projectPoints, and undistortPoints inverts like ours.
  std::vector<cv::Point3d> pts;
  for (int i = -4; i <= 4; ++i)
    for (int j = -3; j <= 3; ++j) pts.emplace_back(0.12 * i, 0.1 * j, 1.3 + 0.05 * (i + j));
  const cv::Matx33d K(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  const std::vector<double> D{cam.k1, cam.k2, cam.p1, cam.p2};
  std::vector<cv::Point2d> cv_uv;
  cv::projectPoints(pts, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, D, cv_uv);
  for (size_t i = 0; i < pts.size(); ++i) {
    Eigen::Vector2d ours;
    REQUIRE(cam.project(Eigen::Vector3d(pts[i].x, pts[i].y, pts[i].z), &ours));
    CHECK(ours.x() == Approx(cv_uv[i].x).margin(1e-9));
    CHECK(ours.y() == Approx(cv_uv[i].y).margin(1e-9));
  }

  // distort/undistort round trip in normalised coordinates.
  for (double x = -0.8; x <= 0.8; x += 0.2)
    for (double y = -0.5; y <= 0.5; y += 0.25) {
      bool ok = false;
      const Eigen::Vector2d xn(x, y);
      const Eigen::Vector2d back = cam.undistort(cam.distort(xn), &ok);
      CHECK(ok);
      CHECK((back - xn).norm() < 1e-10);
    }
}

// ------------------------------------------------------------------ sensor fit

namespace {

// A Gaussian spot (sigma in source pixels) centred at uv.
dataset::GreyImage spot_image(int w, int h, const Eigen::Vector2d& uv, double sigma) {
  dataset::GreyImage img{h, w, std::vector<uint8_t>(static_cast<size_t>(w) * static_cast<size_t>(h))};
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      const double d2 = (c - uv.x()) * (c - uv.x()) + (r - uv.y()) * (r - uv.y());
      img.data[static_cast<size_t>(r) * static_cast<size_t>(w) + static_cast<size_t>(c)] =
          static_cast<uint8_t>(std::lround(250.0 * std::exp(-d2 / (2 * sigma * sigma))));
    }
  return img;
}

Eigen::Vector2d centroid(const dataset::GreyImage& img) {
  double s = 0, su = 0, sv = 0;
  for (int r = 0; r < img.rows; ++r)
    for (int c = 0; c < img.cols; ++c) {
      const double v = img.at(r, c);
      s += v;
      su += v * c;
      sv += v * r;
    }
  return Eigen::Vector2d(su / s, sv / s);
}

}  // namespace

TEST_CASE("Sensor fit: adjusted intrinsics agree with the resampled pixels", "[dataset]") {
  const dataset::PinholeRadTan cam = euroc_cam0();
  for (const dataset::FitMode mode : {dataset::FitMode::Stretch, dataset::FitMode::CentreCrop}) {
    const bool stretch = mode == dataset::FitMode::Stretch;
    INFO((stretch ? "Stretch" : "CentreCrop"));
    const dataset::SensorFit fit = dataset::make_fit(cam.width, cam.height, 256, 256, mode);
    if (stretch) {
      CHECK(fit.crop_x == 0);
      CHECK(fit.crop_w == 752);
      CHECK(fit.sx == 256.0 / 752.0);
      CHECK(fit.sy == 256.0 / 480.0);
    } else {
      CHECK(fit.crop_x == 136);
      CHECK(fit.crop_y == 0);
      CHECK(fit.crop_w == 480);
      CHECK(fit.crop_h == 480);
      CHECK(fit.sx == 256.0 / 480.0);
      CHECK(fit.sy == fit.sx);
    }
    const dataset::PinholeRadTan small = dataset::fit_camera(cam, fit);
    CHECK(small.width == 256);
    CHECK(small.height == 256);
    CHECK(small.k1 == cam.k1);
    CHECK(small.fy == Approx(243.8912).margin(1e-4));
    CHECK(small.cy == Approx(132.2333).margin(1e-4));
    CHECK(small.fx == Approx(stretch ? 156.1375 : 244.6155).margin(1e-4));
    CHECK(small.cx == Approx(stretch ? 124.6796 : 123.0813).margin(1e-4));

    // 3D points seen by both: project with the original camera, draw a spot
    // there, fit the image, find the spot, compare with the adjusted camera.
    for (const Eigen::Vector3d& p : {Eigen::Vector3d(0.0, 0.0, 2.0), Eigen::Vector3d(0.21, -0.13, 1.7),
                                     Eigen::Vector3d(-0.25, 0.2, 1.4), Eigen::Vector3d(0.33, 0.27, 2.2)}) {
      Eigen::Vector2d uv_big, uv_small;
      REQUIRE(cam.project(p, &uv_big));
      REQUIRE(small.project(p, &uv_small));
      CHECK((fit.map(uv_big) - uv_small).norm() < 1e-9);
      const dataset::GreyImage big = spot_image(cam.width, cam.height, uv_big, 9.0);
      REQUIRE((centroid(big) - uv_big).norm() < 0.01);  // the spot is where it was drawn
      const dataset::GreyImage fitted = dataset::fit_image(big, fit);
      REQUIRE(fitted.cols == 256);
      REQUIRE(fitted.rows == 256);
      const Eigen::Vector2d found = centroid(fitted);
      INFO("point " << p.transpose() << ": original pixel " << uv_big.transpose() << ", adjusted camera "
                    << uv_small.transpose() << ", spot found at " << found.transpose());
      CHECK((found - uv_small).norm() < 0.03);
    }
  }
  expect_error([] { dataset::make_fit(0, 480); }, {"positive"});
  expect_error([&] { dataset::fit_image(spot_image(10, 10, {5, 5}, 1), dataset::make_fit(752, 480)); },
               {"10x10", "752x480"});
}

TEST_CASE("Sensor fit: Stretch equals fpsp::load_image on a real frame, streamed", "[dataset]") {
  const fs::path root = euroc_dir("V1_01_easy_head");
  const dataset::EurocSequence seq = dataset::read_euroc(root);
  REQUIRE(seq.images.size() >= 3);
  const dataset::SensorFit fit = dataset::make_fit(752, 480);
  std::vector<dataset::ImageEntry> first(seq.images.begin(), seq.images.begin() + 3);
  dataset::ImageStream stream(first, fit);
  size_t n = 0;
  while (auto f = stream.next()) {
    const fpsp::LoadedImage ref = fpsp::load_image(f->path.string(), 256, 256);
    REQUIRE(f->image.rows == ref.image.rows);
    REQUIRE(f->image.cols == ref.image.cols);
    CHECK(f->image.data == ref.image.data);
    ++n;
  }
  CHECK(n == 3);
}

// ------------------------------------------------------------------ bad input

TEST_CASE("Bad CSV input names the file and line", "[dataset]") {
  TempDir tmp;
  const std::string ok1 = "1000,0.1,0.2,0.3,9.8,0.0,0.1\n";
  const std::string ok2 = "2000,0.1,0.2,0.3,9.8,0.0,0.1\n";
  const std::string ok3 = "3000,0.1,0.2,0.3,9.8,0.0,0.1\n";

  SECTION("missing file") {
    expect_error([&] { dataset::read_imu_csv(tmp.path / "nope.csv"); }, {"nope.csv", "no such file"});
  }
  SECTION("wrong number of fields") {
    const fs::path f = tmp.write("imu.csv", std::string(kImuHeader) + ok1 + "2000,0.1,0.2,0.3,9.8,0.0\n" + ok3);
    expect_error([&] { dataset::read_imu_csv(f); }, {f.string() + ":3:", "expected 7", "got 6"});
  }
  SECTION("not a number") {
    const fs::path f = tmp.write("imu.csv", std::string(kImuHeader) + "1000,0.1,abc,0.3,9.8,0.0,0.1\n");
    expect_error([&] { dataset::read_imu_csv(f); }, {f.string() + ":2:", "w_RS_S_y", "abc"});
    const fs::path g = tmp.write("imu2.csv", std::string(kImuHeader) + ok1 + "20x0,0.1,0.2,0.3,9.8,0.0,0.1\n");
    expect_error([&] { dataset::read_imu_csv(g); }, {g.string() + ":3:", "timestamp", "not an integer"});
  }
  SECTION("NaN and infinity") {
    const fs::path f = tmp.write("imu.csv", std::string(kImuHeader) + ok1 + ok2 + "3000,nan,0.2,0.3,9.8,0.0,0.1\n");
    expect_error([&] { dataset::read_imu_csv(f); }, {f.string() + ":4:", "non-finite", "w_RS_S_x"});
    const fs::path g = tmp.write("imu2.csv", std::string(kImuHeader) + ok1 + "2000,0.1,0.2,0.3,9.8,-inf,0.1\n");
    expect_error([&] { dataset::read_imu_csv(g); }, {g.string() + ":3:", "non-finite", "a_RS_S_y"});
  }
  SECTION("duplicate and decreasing timestamps") {
    const fs::path f = tmp.write("imu.csv", std::string(kImuHeader) + ok1 + ok2 + ok2 + ok3);
    expect_error([&] { dataset::read_imu_csv(f); }, {f.string() + ":4:", "duplicate timestamp 2000", "line 3"});
    const fs::path g = tmp.write("imu2.csv", std::string(kImuHeader) + ok1 + ok3 + ok2);
    expect_error([&] { dataset::read_imu_csv(g); }, {g.string() + ":4:", "before the previous", "must increase"});
  }
  SECTION("lenient mode skips, counts and reports bad rows") {
    const fs::path f = tmp.write("imu.csv", std::string(kImuHeader) + ok1 + "1500,0.1,nan,0.3,9.8,0.0,0.1\n" + ok2 +
                                                ok2 + "2500,1,2\n" + ok3);
    dataset::ReadOptions lenient;
    lenient.lenient = true;
    const auto r = dataset::read_imu_csv(f, lenient);
    REQUIRE(r.rows.size() == 3);
    CHECK(r.rows[0].t_ns == 1000);
    CHECK(r.rows[1].t_ns == 2000);
    CHECK(r.rows[2].t_ns == 3000);
    REQUIRE(r.skipped.size() == 3);
    CHECK_THAT(r.skipped[0], Contains(f.string() + ":3:") && Contains("non-finite"));
    CHECK_THAT(r.skipped[1], Contains(f.string() + ":5:") && Contains("duplicate"));
    CHECK_THAT(r.skipped[2], Contains(f.string() + ":6:") && Contains("expected 7"));
    // ... and strict mode stops at the first.
    expect_error([&] { dataset::read_imu_csv(f); }, {f.string() + ":3:"});
  }
  SECTION("ground truth: quaternion not unit, wrong columns") {
    const fs::path f = tmp.write("gt.csv",
                                 "#timestamp,px,py,pz,qw,qx,qy,qz,vx,vy,vz,bwx,bwy,bwz,bax,bay,baz\n"
                                 "1000,1,2,3,1,0,0,0,0,0,0,0,0,0,0,0,0\n"
                                 "2000,1,2,3,2,0,0,0,0,0,0,0,0,0,0,0,0\n");
    expect_error([&] { dataset::read_ground_truth_csv(f); }, {f.string() + ":3:", "quaternion", "norm 2"});
    const fs::path g = tmp.write("gt2.csv", "1000,1,2,3,1,0,0,0,0,0\n");
    expect_error([&] { dataset::read_ground_truth_csv(g); }, {g.string() + ":1:", "expected 17 or 8", "got 10"});
  }
  SECTION("ground truth with 8 columns (pose only); no mixing of 8 and 17 in one file") {
    const fs::path f = tmp.write("gt8.csv", "#timestamp,px,py,pz,qw,qx,qy,qz\n1000,1,2,3,1,0,0,0\n2000,1.5,2,3,0,1,0,0\n");
    const auto r = dataset::read_ground_truth_csv(f);
    REQUIRE(r.rows.size() == 2);
    CHECK(r.rows[1].p_w_b.x() == 1.5);
    CHECK(r.rows[1].q_w_b.x() == 1.0);
    CHECK_FALSE(r.rows[1].has_velocity_and_biases);
    CHECK(r.rows[1].v_w_b.isZero());
    const fs::path m = tmp.write("gtmix.csv", "1000,1,2,3,1,0,0,0\n2000,1,2,3,1,0,0,0,0,0,0,0,0,0,0,0,0\n");
    expect_error([&] { dataset::read_ground_truth_csv(m); }, {m.string() + ":2:", "expected 8", "got 17"});
  }
}

TEST_CASE("Bad sequences: missing images, undecodable images, not a EuRoC folder", "[dataset]") {
  TempDir tmp;
  const fs::path png = euroc_dir("V1_01_easy_head") / "mav0" / "cam0" / "data" / "1403715273262142976.png";
  const fs::path cam = tmp.path / "seq" / "mav0" / "cam0";
  fs::create_directories(cam / "data");
  fs::copy_file(png, cam / "data" / "100.png");
  fs::copy_file(png, cam / "data" / "300.png");
  const fs::path list = tmp.write("seq/mav0/cam0/data.csv", "#timestamp [ns],filename\n100,100.png\n200,200.png\n300,300.png\n");

  expect_error([&] { dataset::read_euroc(tmp.path / "seq"); }, {list.string() + ":3:", "200.png", "does not exist"});

  dataset::ReadOptions lenient;
  lenient.lenient = true;
  const dataset::EurocSequence seq = dataset::read_euroc(tmp.path / "seq", lenient);
  CHECK(seq.images.size() == 2);
  REQUIRE(seq.skipped.size() == 1);
  CHECK_THAT(seq.skipped[0], Contains(list.string() + ":3:") && Contains("200.png"));

  // An image that disappears, or is corrupt, when streamed.
  dataset::ReadOptions no_stat;
  no_stat.check_images_exist = false;
  const auto entries = dataset::read_image_list_csv(list, no_stat);
  REQUIRE(entries.rows.size() == 3);
  tmp.write("seq/mav0/cam0/data/300.png", "this is not a PNG");
  dataset::ImageStream stream(entries.rows);
  REQUIRE(stream.next());
  expect_error([&] { stream.next(); }, {"200.png", "no such image file", list.string() + ":3"});
  stream.seek(2);
  expect_error([&] { stream.next(); }, {"300.png", "cannot decode", list.string() + ":4"});

  // A fit for another size.
  dataset::ImageStream wrong(entries.rows, dataset::make_fit(640, 480));
  expect_error([&] { wrong.next(); }, {"100.png", "752x480", "640x480"});

  // Not a EuRoC folder; nothing in it.
  fs::create_directories(tmp.path / "empty");
  expect_error([&] { dataset::read_euroc(tmp.path / "empty"); }, {"empty", "not a EuRoC folder"});
  expect_error([&] { dataset::read_euroc(tmp.path / "nowhere"); }, {"nowhere", "no such directory"});
  fs::create_directories(tmp.path / "bare" / "mav0" / "imu0");
  expect_error([&] { dataset::read_euroc(tmp.path / "bare"); }, {"mav0", "no data"});
}

TEST_CASE("Bad YAML names the file and line", "[dataset]") {
  TempDir tmp;
  const std::string good =
      "%YAML:1.0\n"                                          // 1
      "# General sensor definitions.\n"                      // 2
      "sensor_type: camera\n"                                // 3
      "T_BS:\n"                                              // 4
      "  cols: 4\n"                                          // 5
      "  rows: 4\n"                                          // 6
      "  data: [1.0, 0.0, 0.0, 0.5,\n"                       // 7
      "         0.0, 1.0, 0.0, 0.0,\n"                       // 8
      "         0.0, 0.0, 1.0, 0.0,\n"                       // 9
      "         0.0, 0.0, 0.0, 1.0]\n"                       // 10
      "rate_hz: 20\n"                                        // 11
      "resolution: [752, 480]\n"                             // 12
      "camera_model: pinhole\n"                              // 13
      "intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv\n"  // 14
      "distortion_model: radial-tangential\n"                // 15
      "distortion_coefficients: [-0.28, 0.07, 0.0002, 1.7e-05]\n";  // 16
  auto replace = [&](const std::string& from, const std::string& to) {
    std::string s = good;
    const size_t p = s.find(from);
    REQUIRE(p != std::string::npos);
    return s.replace(p, from.size(), to);
  };

  const dataset::CameraCalibration c = dataset::read_camera_yaml(tmp.write("ok.yaml", good));
  CHECK(c.camera.fx == 458.654);
  CHECK(c.camera.p2 == 1.7e-05);
  CHECK(c.T_b_c(0, 3) == 0.5);

  const fs::path f1 = tmp.write("a.yaml", replace("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: [458.654, 457.296, 367.215]"));
  expect_error([&] { dataset::read_camera_yaml(f1); }, {f1.string() + ":14:", "intrinsics", "expected 4", "got 3"});
  const fs::path f2 = tmp.write("b.yaml", replace("457.296", "4x7.296"));
  expect_error([&] { dataset::read_camera_yaml(f2); }, {f2.string() + ":14:", "4x7.296"});
  const fs::path f3 = tmp.write("c.yaml", replace("         0.0, 0.0, 0.0, 1.0]\n", "         0.0, 0.0, 0.0, 1.0\n"));
  expect_error([&] { dataset::read_camera_yaml(f3); }, {f3.string() + ":7:", "not closed"});
  const fs::path f4 = tmp.write("d.yaml", replace("rate_hz: 20\n", "rate_hz 20\n"));
  expect_error([&] { dataset::read_camera_yaml(f4); }, {f4.string() + ":11:", "key: value"});
  const fs::path f5 = tmp.write("e.yaml", replace("camera_model: pinhole\n", ""));
  expect_error([&] { dataset::read_camera_yaml(f5); }, {f5.string(), "missing key 'camera_model'"});
  const fs::path f6 = tmp.write("f.yaml", replace("         0.0, 0.0, 0.0, 1.0]", "         0.0, 0.0, 0.0]"));
  expect_error([&] { dataset::read_camera_yaml(f6); }, {f6.string() + ":7:", "T_BS.data", "expected 16", "got 15"});
  const fs::path f7 = tmp.write("g.yaml", replace("radial-tangential", "equidistant"));
  expect_error([&] { dataset::read_camera_yaml(f7); }, {f7.string() + ":15:", "equidistant", "not supported"});
  const fs::path f8 = tmp.write("h.yaml", replace("rate_hz: 20", "rate_hz: nan"));
  expect_error([&] { dataset::read_camera_yaml(f8); }, {f8.string() + ":11:", "non-finite"});
  const fs::path f9 = tmp.write("i.yaml", replace("1.0, 0.0, 0.0, 0.5,", "2.0, 0.0, 0.0, 0.5,"));
  expect_error([&] { dataset::read_camera_yaml(f9); }, {f9.string() + ":7:", "not a rotation"});
  const fs::path f10 = tmp.write("j.yaml", good + "rate_hz: 30\n");
  expect_error([&] { dataset::read_camera_yaml(f10); }, {f10.string() + ":17:", "duplicate key 'rate_hz'"});
  expect_error([&] { dataset::read_imu_yaml(tmp.path / "none.yaml"); }, {"none.yaml", "no such file"});
  // An IMU yaml missing a noise figure.
  const fs::path f11 = tmp.write("imu.yaml",
                                 "T_BS:\n  cols: 4\n  rows: 4\n  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\nrate_hz: 200\n"
                                 "gyroscope_noise_density: 1.6968e-04\ngyroscope_random_walk: 1.9393e-05\n"
                                 "accelerometer_noise_density: -2.0e-3\naccelerometer_random_walk: 3.0e-3\n");
  expect_error([&] { dataset::read_imu_yaml(f11); }, {f11.string() + ":8:", "accelerometer_noise_density", "positive"});
}
