// Tests of the two-view initialisation and the triangulation
// (bitvo/initializer.hpp, bitvo/triangulation.hpp, docs/bitvo_init.md) on
// synthetic scenes with known motion. Conventions of bitvo/types.hpp:
// T_a_b maps points of b into a; camera x right, y down, z forward; the
// default sensor fx 257.27, fy 258.0, 256x256, principal point at the centre.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "bitvo/initializer.hpp"
#include "bitvo/triangulation.hpp"

namespace {

constexpr double kFx = 257.27, kFy = 258.0, kCx = 127.5, kCy = 127.5;
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

Eigen::Vector2d px_of(const Eigen::Vector3d& p) { return {kFx * p.x() / p.z() + kCx, kFy * p.y() / p.z() + kCy}; }
Eigen::Vector2d xn_of_px(const Eigen::Vector2d& px) { return {(px.x() - kCx) / kFx, (px.y() - kCy) / kFy}; }
bool in_image(const Eigen::Vector2d& px) { return px.x() >= 0 && px.y() >= 0 && px.x() <= 255 && px.y() <= 255; }

double rot_err_rad(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) { return bitvo::log_so3(a.conjugate() * b).norm(); }
double dir_err_rad(const Eigen::Vector3d& a, const Eigen::Vector3d& b) { return std::atan2(a.cross(b).norm(), a.dot(b)); }

bitvo::SE3 make_pose(const Eigen::Vector3d& rotvec, const Eigen::Vector3d& p) { return bitvo::SE3{bitvo::exp_so3(rotvec), p}; }

// The reference motion: ~5 deg of rotation, 0.33 m mostly sideways.
bitvo::SE3 reference_motion() { return make_pose(Eigen::Vector3d(0.03, -0.08, 0.02), Eigen::Vector3d(0.3, 0.05, 0.1)); }

enum class Structure { Random, FrontoPlane, TiltedPlane };

struct Scene {
  bitvo::SE3 T_c0_c1;
  std::vector<Eigen::Vector3d> p_c0;  // truth, c0 frame
  std::vector<Eigen::Vector2d> xn0, xn1;
  std::vector<uint8_t> outlier;
};

// n points seen by both cameras (depth 1..5 m in c0 for Random); pixel noise
// sigma_px (Gaussian, both frames), optional rounding to integer pixels (FAST
// corners), and a fraction of the matches replaced by random pixels in frame 1.
Scene make_scene(int n, const bitvo::SE3& T_c0_c1, double sigma_px, double outlier_frac, unsigned seed,
                 bool quantise = false, Structure st = Structure::Random) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> upx(0.0, 255.0), udepth(1.0, 5.0);
  std::normal_distribution<double> noise(0.0, 1.0);
  Scene s;
  s.T_c0_c1 = T_c0_c1;
  const bitvo::SE3 T_c1_c0 = T_c0_c1.inverse();
  while (static_cast<int>(s.p_c0.size()) < n) {
    const Eigen::Vector2d px(upx(rng), upx(rng));
    const Eigen::Vector3d ray = xn_of_px(px).homogeneous();
    double z = udepth(rng);
    if (st == Structure::FrontoPlane) z = 3.0;
    if (st == Structure::TiltedPlane) z = 3.0 / (1.0 + 0.4 * ray.x() - 0.3 * ray.y());  // plane 0.4x - 0.3y + z = 3
    const Eigen::Vector3d p0 = z * ray;
    const Eigen::Vector3d p1 = T_c1_c0 * p0;
    if (p1.z() < 0.2 || !in_image(px_of(p1))) continue;
    s.p_c0.push_back(p0);
  }
  std::vector<int> order(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) order[static_cast<size_t>(i)] = i;
  std::shuffle(order.begin(), order.end(), rng);
  s.outlier.assign(static_cast<size_t>(n), 0);
  const int n_out = static_cast<int>(std::lround(outlier_frac * n));
  for (int k = 0; k < n_out; ++k) s.outlier[static_cast<size_t>(order[static_cast<size_t>(k)])] = 1;
  for (int i = 0; i < n; ++i) {
    Eigen::Vector2d a = px_of(s.p_c0[static_cast<size_t>(i)]);
    Eigen::Vector2d b = px_of(T_c1_c0 * s.p_c0[static_cast<size_t>(i)]);
    a += sigma_px * Eigen::Vector2d(noise(rng), noise(rng));
    b += sigma_px * Eigen::Vector2d(noise(rng), noise(rng));
    if (s.outlier[static_cast<size_t>(i)]) b = Eigen::Vector2d(upx(rng), upx(rng));
    if (quantise) {
      a = a.array().round().matrix();
      b = b.array().round().matrix();
    }
    s.xn0.push_back(xn_of_px(a));
    s.xn1.push_back(xn_of_px(b));
  }
  return s;
}

bool same_result(const bitvo::InitResult& a, const bitvo::InitResult& b) {
  if (a.status != b.status || a.inlier != b.inlier || a.match != b.match || a.inliers != b.inliers) return false;
  if (a.points_c0.size() != b.points_c0.size()) return false;
  for (size_t k = 0; k < a.points_c0.size(); ++k)
    if (a.points_c0[k] != b.points_c0[k]) return false;
  return a.T_c0_c1.q.coeffs() == b.T_c0_c1.q.coeffs() && a.T_c0_c1.p == b.T_c0_c1.p &&
         a.median_parallax_deg == b.median_parallax_deg && a.scale_normaliser == b.scale_normaliser &&
         a.rms_reprojection_px == b.rms_reprojection_px;
}

}  // namespace

TEST_CASE("init: noise-free scene gives the exact motion and structure up to scale", "[bitvo][init]") {
  const Scene s = make_scene(200, reference_motion(), 0.0, 0.0, 1);
  const bitvo::InitOptions o;
  const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, o);
  INFO(bitvo::to_string(r.status));
  REQUIRE(r.status == bitvo::InitStatus::Ok);
  CHECK(r.matches == 200);
  CHECK(r.inliers == 200);
  CHECK(r.points_c0.size() == 200);
  CHECK_FALSE(r.planar);
  CHECK(rot_err_rad(r.T_c0_c1.q, s.T_c0_c1.q) < 1e-6);
  CHECK(dir_err_rad(r.T_c0_c1.p, s.T_c0_c1.p) < 1e-6);
  CHECK(r.T_c0_c1.p.norm() == Approx(r.scale_normaliser).epsilon(1e-12));
  CHECK(r.rms_reprojection_px < 1e-6);
  // Same scale for the points as for the translation, and median depth 1.
  const double k = s.T_c0_c1.p.norm() / r.T_c0_c1.p.norm();
  double worst = 0;
  std::vector<double> z;
  for (size_t j = 0; j < r.points_c0.size(); ++j) {
    const Eigen::Vector3d& truth = s.p_c0[static_cast<size_t>(r.match[j])];
    worst = std::max(worst, (k * r.points_c0[j] - truth).norm() / truth.norm());
    z.push_back(r.points_c0[j].z());
  }
  CHECK(worst < 1e-6);
  std::nth_element(z.begin(), z.begin() + 100, z.end());
  CHECK(z[100] == Approx(1.0).epsilon(1e-12));

  // Baseline normalisation: |t| = 1, the same geometry.
  bitvo::InitOptions ob;
  ob.scale = bitvo::ScaleNormalisation::Baseline;
  const bitvo::InitResult rb = bitvo::initialize_two_view(s.xn0, s.xn1, ob);
  REQUIRE(rb.status == bitvo::InitStatus::Ok);
  CHECK(rb.T_c0_c1.p.norm() == Approx(1.0).epsilon(1e-12));
  CHECK(rb.scale_normaliser == 1.0);
  CHECK((rb.points_c0[0] * r.scale_normaliser - r.points_c0[0]).norm() < 1e-9);
}

// Cramer-Rao bound of the motion from the matches `use` at sigma px: the
// epipolar (Sampson) residual of a match has standard deviation sigma under
// isotropic pixel noise in both images and eliminates the depth to first
// order, so its Jacobian w.r.t. the motion gives the Fisher information.
// Parameters as the test measures them: the rotation of T_c0_c1 and the
// direction of its translation (the second camera's centre in c0). Returns
// the rms rotation and direction errors [deg] an efficient estimator reaches.
// Written here independently of the library.
std::pair<double, double> crlb_deg(const Scene& s, const std::vector<uint8_t>& use, double sigma) {
  const Eigen::Matrix3d R0 = s.T_c0_c1.q.toRotationMatrix();
  const Eigen::Vector3d c = s.T_c0_c1.p.normalized();
  const Eigen::Vector3d b1 = c.unitOrthogonal(), b2 = c.cross(b1);
  auto residual = [&](const Eigen::Matrix<double, 5, 1>& d, size_t i) {
    const Eigen::Matrix3d R0d = R0 * bitvo::exp_so3(d.head<3>()).toRotationMatrix();
    const Eigen::Vector3d cd = (c + d(3) * b1 + d(4) * b2).normalized();
    // x1 = R x0 + t with R = R0^T, t = -R0^T c: E = [t]x R.
    const Eigen::Vector3d t = -(R0d.transpose() * cd);
    const Eigen::Matrix3d E =
        (Eigen::Matrix3d() << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0).finished() * R0d.transpose();
    const Eigen::Vector3d m0 = s.xn0[i].homogeneous(), m1 = s.xn1[i].homogeneous();
    const Eigen::Vector3d l1 = E * m0, l0 = E.transpose() * m1;
    // Gradient of m1^T E m0 w.r.t. the four pixel coordinates.
    const double g = std::hypot(l1.x() / kFx, l1.y() / kFy, std::hypot(l0.x() / kFx, l0.y() / kFy));
    return m1.dot(l1) / g;
  };
  Eigen::Matrix<double, 5, 5> F = Eigen::Matrix<double, 5, 5>::Zero();
  for (size_t i = 0; i < s.xn0.size(); ++i) {
    if (!use[i]) continue;
    Eigen::Matrix<double, 1, 5> J;
    for (int k = 0; k < 5; ++k) {
      Eigen::Matrix<double, 5, 1> d = Eigen::Matrix<double, 5, 1>::Zero();
      d(k) = 1e-6;
      J(k) = (residual(d, i) - residual(-d, i)) / 2e-6;
    }
    F += J.transpose() * J / (sigma * sigma);
  }
  const Eigen::Matrix<double, 5, 5> C = F.inverse();
  return {std::sqrt(C.topLeftCorner<3, 3>().trace()) / kDeg, std::sqrt(C.bottomRightCorner<2, 2>().trace()) / kDeg};
}

TEST_CASE("init: 0.5 px noise and 20% outliers, Monte Carlo against the Cramer-Rao bound", "[bitvo][init]") {
  const bitvo::InitOptions o;
  const bitvo::SE3 motions[] = {
      reference_motion(),                                                              // 5 deg, 0.33 m sideways-ish
      make_pose(Eigen::Vector3d(0.0, 0.05, 0.0), Eigen::Vector3d(0.4, 0.0, 0.0)),      // sideways
      make_pose(Eigen::Vector3d(-0.05, 0.03, 0.0), Eigen::Vector3d(0.0, 0.4, 0.1)),    // up
      make_pose(Eigen::Vector3d(0.03, 0.06, -0.02), Eigen::Vector3d(-0.25, 0.1, 0.25)),  // diagonal, forward
  };
  std::vector<double> rot, dir;
  double sq_rot = 0, sq_dir = 0, bound_rot = 0, bound_dir = 0, worst_depth = 0, z_rot = 0, z_dir = 0;
  int outliers = 0, outliers_accepted = 0, good = 0, good_kept = 0;
  for (size_t m = 0; m < 4; ++m) {
    for (unsigned seed = 0; seed < 10; ++seed) {
      // 0.5 px Gaussian noise; every other scene also rounded to integer pixels (FAST corners).
      const Scene s = make_scene(200, motions[m], 0.5, 0.2, 100 + 10 * static_cast<unsigned>(m) + seed, seed % 2 == 1);
      const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, o);
      INFO("motion " << m << " seed " << seed << " " << bitvo::to_string(r.status));
      REQUIRE(r.status == bitvo::InitStatus::Ok);
      const double er = rot_err_rad(r.T_c0_c1.q, s.T_c0_c1.q) / kDeg, et = dir_err_rad(r.T_c0_c1.p, s.T_c0_c1.p) / kDeg;
      rot.push_back(er);
      dir.push_back(et);
      sq_rot += er * er;
      sq_dir += et * et;
      z_rot += er * er / (r.rotation_std_deg * r.rotation_std_deg);
      z_dir += et * et / (r.direction_std_deg * r.direction_std_deg);
      std::vector<uint8_t> truly_in(s.outlier.size());
      for (size_t i = 0; i < s.outlier.size(); ++i) truly_in[i] = !s.outlier[i];
      // Rounding adds uniform noise of variance 1/12 px^2.
      const auto [br, bd] = crlb_deg(s, truly_in, std::sqrt(0.25 + (seed % 2 == 1 ? 1.0 / 12 : 0.0)));
      bound_rot += br * br;
      bound_dir += bd * bd;
      for (size_t i = 0; i < s.outlier.size(); ++i) {
        if (s.outlier[i]) {
          ++outliers;
          outliers_accepted += r.inlier[i];
        } else {
          ++good;
          good_kept += r.inlier[i];
        }
      }
      // Depths of the triangulated true inliers against the truth, after the
      // one unknown scale (median ratio): median relative error.
      std::vector<double> ratio, rel;
      for (size_t j = 0; j < r.points_c0.size(); ++j) {
        const size_t i = static_cast<size_t>(r.match[j]);
        if (!s.outlier[i]) ratio.push_back(s.p_c0[i].z() / r.points_c0[j].z());
      }
      std::nth_element(ratio.begin(), ratio.begin() + static_cast<std::ptrdiff_t>(ratio.size() / 2), ratio.end());
      const double k = ratio[ratio.size() / 2];
      for (size_t j = 0; j < r.points_c0.size(); ++j) {
        const size_t i = static_cast<size_t>(r.match[j]);
        if (!s.outlier[i]) rel.push_back(std::abs(k * r.points_c0[j].z() - s.p_c0[i].z()) / s.p_c0[i].z());
      }
      std::nth_element(rel.begin(), rel.begin() + static_cast<std::ptrdiff_t>(rel.size() / 2), rel.end());
      worst_depth = std::max(worst_depth, rel[rel.size() / 2]);
    }
  }
  const size_t n = rot.size();
  std::sort(rot.begin(), rot.end());
  std::sort(dir.begin(), dir.end());
  const double rms_rot = std::sqrt(sq_rot / n), rms_dir = std::sqrt(sq_dir / n);
  const double crlb_rot = std::sqrt(bound_rot / n), crlb_dir = std::sqrt(bound_dir / n);
  INFO("rotation error [deg]: median " << rot[n / 2] << ", 90% " << rot[n * 9 / 10] << ", max " << rot.back()
                                       << ", rms " << rms_rot << " (Cramer-Rao " << crlb_rot << ")");
  INFO("direction error [deg]: median " << dir[n / 2] << ", 90% " << dir[n * 9 / 10] << ", max " << dir.back()
                                        << ", rms " << rms_dir << " (Cramer-Rao " << crlb_dir << ")");
  INFO("outliers accepted " << outliers_accepted << " / " << outliers << ", true inliers kept " << good_kept << " / "
                            << good << ", worst median depth error " << worst_depth);
  INFO("errors over the predicted std (rms): rotation " << std::sqrt(z_rot / n) << ", direction " << std::sqrt(z_dir / n));
  // The brief's figures (0.5 deg, 3 deg) hold for 90% of the scenes; the
  // estimator is efficient (rms within 25% of the bound), so the tail is the
  // noise's, not the method's: the bound itself is 0.15-0.25 deg here.
  CHECK(rot[n * 9 / 10] < 0.5);
  CHECK(dir[n * 9 / 10] < 3.0);
  CHECK(rot.back() < 1.0);
  CHECK(dir.back() < 3.0);
  CHECK(rms_rot < 1.25 * crlb_rot);
  CHECK(rms_dir < 1.25 * crlb_dir);
  // The predicted standard deviations are calibrated (the gate on them means something).
  CHECK(std::sqrt(z_rot / n) == Approx(1.0).margin(0.35));
  CHECK(std::sqrt(z_dir / n) == Approx(1.0).margin(0.35));
  // A random pixel lands within 2 px of its epipolar line ~2 % of the time.
  CHECK(outliers_accepted < 0.05 * outliers);
  CHECK(good_kept > 0.97 * good);
  CHECK(worst_depth < 0.05);
}

TEST_CASE("init: pure rotation and tiny translation are 'not yet', never a bogus Ok", "[bitvo][init]") {
  const bitvo::InitOptions o;
  const Eigen::Vector3d w(0.04, -0.09, 0.03);  // ~5.7 deg
  SECTION("pure rotation, noise-free") {
    const Scene s = make_scene(200, make_pose(w, Eigen::Vector3d::Zero()), 0.0, 0.0, 3);
    const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, o);
    CHECK(r.status == bitvo::InitStatus::TooLittleParallax);
    CHECK(r.rotation_free_parallax_deg < 1e-6);
    // The cheap pre-checks: the true rotation explains everything, identity does not.
    CHECK(bitvo::median_parallax_deg(s.xn0, s.xn1, s.T_c0_c1.q) < 1e-9);
    CHECK(bitvo::median_parallax_deg(s.xn0, s.xn1) > 3.0);
    CHECK(rot_err_rad(bitvo::fit_rotation_only(s.xn0, s.xn1), s.T_c0_c1.q) < 1e-9);
  }
  SECTION("pure rotation, 1 px noise and 20% outliers") {
    for (unsigned seed = 0; seed < 5; ++seed) {
      const Scene s = make_scene(200, make_pose(w, Eigen::Vector3d::Zero()), 1.0, 0.2, 10 + seed, true);
      const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, o);
      INFO("seed " << seed << " " << bitvo::to_string(r.status) << " rot-free parallax "
                   << r.rotation_free_parallax_deg);
      CHECK(r.status == bitvo::InitStatus::TooLittleParallax);
      CHECK(rot_err_rad(bitvo::fit_rotation_only(s.xn0, s.xn1), s.T_c0_c1.q) < 0.2 * kDeg);
    }
  }
  SECTION("with every parallax gate open, the cheirality checks still refuse pure rotation") {
    // Second line of defence: the points of a pure rotation fall in front and
    // behind at random, so E's 4 poses have no clear winner.
    bitvo::InitOptions open_gates;
    open_gates.min_median_parallax_deg = 0;
    open_gates.min_rotation_free_parallax_deg = 0;
    open_gates.min_rotation_free_parallax_noise_ratio = 0;
    open_gates.max_direction_std_deg = 1e9;
    open_gates.max_rotation_std_deg = 1e9;
    open_gates.planar_ratio = 1.0;  // (a pure rotation is a homography; keep to the E path)
    int ambiguous = 0;
    for (unsigned seed = 0; seed < 10; ++seed) {
      const Scene s = make_scene(200, make_pose(w, Eigen::Vector3d::Zero()), 0.5, 0.0, 300 + seed);
      const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, open_gates);
      INFO("seed " << seed << " " << bitvo::to_string(r.status) << " ambiguity " << r.pose_ambiguity);
      CHECK((r.status == bitvo::InitStatus::AmbiguousPose || r.status == bitvo::InitStatus::BadTriangulation));
      if (r.status == bitvo::InitStatus::AmbiguousPose) {
        ++ambiguous;
        // Runner-up near the winner (above max_pose_ambiguity, or so close that
        // recoverPose's own count picked the other pose).
        CHECK(r.pose_ambiguity > 0.5);
      }
    }
    CHECK(ambiguous >= 3);
  }
  SECTION("1 cm translation at 1-5 m") {
    const Scene s = make_scene(200, make_pose(w, Eigen::Vector3d(0.01, 0.0, 0.0)), 0.5, 0.1, 4);
    const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, o);
    CHECK(r.status == bitvo::InitStatus::TooLittleParallax);
  }
  SECTION("3-5 cm at 1-5 m, 1 px noise and 20% outliers: 'not yet' or right, never wrong") {
    int not_yet = 0;
    for (unsigned seed = 0; seed < 20; ++seed) {
      const Eigen::Vector3d t = (seed % 2 ? 0.03 : 0.05) * Eigen::Vector3d(1.0, 0.3 * std::sin(seed), 0.2);
      const Scene s = make_scene(200, make_pose(0.02 * Eigen::Vector3d(1, std::cos(seed), 0.5), t), 1.0, 0.2, 60 + seed, true);
      const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, o);
      INFO("seed " << seed << " " << bitvo::to_string(r.status));
      if (r.status == bitvo::InitStatus::Ok) {
        CHECK(dir_err_rad(r.T_c0_c1.p, s.T_c0_c1.p) < 5 * kDeg);
      } else {
        CHECK(r.status == bitvo::InitStatus::TooLittleParallax);
        ++not_yet;
      }
    }
    CHECK(not_yet >= 15);
  }
  SECTION("the reference motion passes the pre-check") {
    const Scene s = make_scene(200, reference_motion(), 0.5, 0.2, 5);
    CHECK(bitvo::rotation_free_parallax_deg(s.xn0, s.xn1) > o.min_median_parallax_deg);
  }
}

TEST_CASE("init: pre-check parallax against an independent computation", "[bitvo][init]") {
  // One match at known rays: angle between (0,0,1) and the ray of xn1 rotated.
  const std::vector<Eigen::Vector2d> a{Eigen::Vector2d(0, 0)}, b{Eigen::Vector2d(std::tan(10 * kDeg), 0)};
  CHECK(bitvo::median_parallax_deg(a, b) == Approx(10.0).epsilon(1e-12));
  const Eigen::Quaterniond q(Eigen::AngleAxisd(-10 * kDeg, Eigen::Vector3d::UnitY()));
  CHECK(bitvo::median_parallax_deg(a, b, q) < 1e-9);
  // Median of an odd set of known angles (1, 2, 3 deg; 2 is the median), NaN ignored.
  std::vector<Eigen::Vector2d> x0, x1;
  for (double deg : {3.0, 1.0, 2.0}) {
    x0.emplace_back(0, 0);
    x1.emplace_back(0, std::tan(deg * kDeg));
  }
  x0.emplace_back(std::numeric_limits<double>::quiet_NaN(), 0);
  x1.emplace_back(0, 0);
  CHECK(bitvo::median_parallax_deg(x0, x1) == Approx(2.0).epsilon(1e-12));
  CHECK(bitvo::median_parallax_deg({}, {}) == 0.0);
}

TEST_CASE("init: bad input gives a clear status", "[bitvo][init]") {
  const bitvo::InitOptions o;
  const Scene s = make_scene(200, reference_motion(), 0.5, 0.0, 6);
  SECTION("too few matches") {
    const std::vector<Eigen::Vector2d> a(s.xn0.begin(), s.xn0.begin() + 30), b(s.xn1.begin(), s.xn1.begin() + 30);
    CHECK(bitvo::initialize_two_view(a, b, o).status == bitvo::InitStatus::TooFewMatches);
    CHECK(bitvo::initialize_two_view({}, {}, o).status == bitvo::InitStatus::TooFewMatches);
  }
  SECTION("sizes differ") {
    std::vector<Eigen::Vector2d> b = s.xn1;
    b.pop_back();
    CHECK(bitvo::initialize_two_view(s.xn0, b, o).status == bitvo::InitStatus::InvalidInput);
  }
  SECTION("non-finite matches are ignored") {
    std::vector<Eigen::Vector2d> a = s.xn0, b = s.xn1;
    for (size_t i = 0; i < 160; ++i) a[i].x() = std::numeric_limits<double>::quiet_NaN();
    b[170].y() = std::numeric_limits<double>::infinity();
    const bitvo::InitResult r = bitvo::initialize_two_view(a, b, o);
    CHECK(r.status == bitvo::InitStatus::TooFewMatches);
    CHECK(r.matches == 39);
    a = s.xn0;
    a[3].x() = std::numeric_limits<double>::quiet_NaN();
    const bitvo::InitResult r2 = bitvo::initialize_two_view(a, b, o);
    REQUIRE(r2.status == bitvo::InitStatus::Ok);
    CHECK(r2.matches == 198);
    CHECK(r2.inlier[3] == 0);
    CHECK(r2.inlier[170] == 0);
    for (const Eigen::Vector3d& p : r2.points_c0) CHECK(p.allFinite());
  }
  SECTION("all matches outliers: no Ok") {
    const Scene bad = make_scene(200, reference_motion(), 0.5, 1.0, 8);
    const bitvo::InitResult r = bitvo::initialize_two_view(bad.xn0, bad.xn1, o);
    INFO(bitvo::to_string(r.status));
    CHECK(r.status != bitvo::InitStatus::Ok);
  }
  SECTION("degenerate and garbage input: a status, finite numbers, no crash") {
    std::mt19937 rng(21);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    auto finite = [](const bitvo::InitResult& r) {
      bool ok = r.T_c0_c1.q.coeffs().allFinite() && r.T_c0_c1.p.allFinite() && std::isfinite(r.median_parallax_deg) &&
                std::isfinite(r.rotation_free_parallax_deg) && std::isfinite(r.scale_normaliser);
      for (const Eigen::Vector3d& p : r.points_c0) ok = ok && p.allFinite();
      return ok;
    };
    for (int kind = 0; kind < 6; ++kind) {
      std::vector<Eigen::Vector2d> a, b;
      for (int i = 0; i < 100; ++i) {
        const double x = u(rng), y = u(rng);
        switch (kind) {
          case 0: a.emplace_back(0.1, 0.2); b.emplace_back(0.3, 0.1); break;                      // all equal
          case 1: a.emplace_back(x, 0.5 * x); b.emplace_back(x + 0.1, 0.5 * x); break;             // collinear
          case 2: a.emplace_back(1e150 * x, y); b.emplace_back(y, -1e150 * x); break;              // huge
          case 3: a.emplace_back(1e-150 * x, 1e-150 * y); b.emplace_back(1e-150 * y, 0); break;    // tiny
          case 4: a.emplace_back(x, y); b.emplace_back(u(rng), u(rng)); break;                     // unrelated
          default: a.emplace_back(x, y); b.emplace_back(i % 2 ? x : -x, i % 3 ? y : -y); break;    // mirrored
        }
      }
      // Also with the parallax gates off, so that the input reaches OpenCV and the refinement.
      bitvo::InitOptions open_gates;
      open_gates.min_median_parallax_deg = 0;
      open_gates.min_rotation_free_parallax_deg = 0;
      open_gates.min_rotation_free_parallax_noise_ratio = 0;
      for (const bitvo::InitOptions& oo : {o, open_gates}) {
        const bitvo::InitResult r = bitvo::initialize_two_view(a, b, oo);
        INFO("kind " << kind << " " << bitvo::to_string(r.status));
        CHECK(r.status != bitvo::InitStatus::Ok);
        CHECK(finite(r));
      }
    }
  }
  SECTION("options are validated, naming the field") {
    bitvo::InitOptions b;
    b.ransac_confidence = 1.0;
    CHECK_THROWS_WITH(bitvo::initialize_two_view(s.xn0, s.xn1, b), Catch::Contains("ransac_confidence"));
    b = bitvo::InitOptions{};
    b.min_matches = 4;
    CHECK_THROWS_WITH(b.validate(), Catch::Contains("min_matches"));
    b = bitvo::InitOptions{};
    b.fy = -1;
    CHECK_THROWS_WITH(b.validate(), Catch::Contains("fy"));
    b = bitvo::InitOptions{};
    b.planar_ratio = 0;
    CHECK_THROWS_WITH(b.validate(), Catch::Contains("planar_ratio"));
    CHECK_NOTHROW(bitvo::InitOptions{}.validate());
  }
}

TEST_CASE("init: planar scenes give the true motion, AmbiguousPose or 'not yet', never a wrong Ok", "[bitvo][init]") {
  const bitvo::InitOptions o;
  int ok = 0, ambiguous = 0, not_yet = 0, reached_planar_test = 0, flagged = 0;
  const bitvo::SE3 motions[] = {
      reference_motion(),
      make_pose(Eigen::Vector3d(0.0, 0.05, 0.0), Eigen::Vector3d(0.4, 0.0, 0.0)),     // sideways
      make_pose(Eigen::Vector3d(0.02, 0.0, 0.01), Eigen::Vector3d(0.05, 0.05, 0.5)),  // forward, t nearly along n
      make_pose(Eigen::Vector3d(-0.05, 0.03, 0.0), Eigen::Vector3d(0.0, 0.4, 0.1)),   // up
  };
  for (const Structure st : {Structure::FrontoPlane, Structure::TiltedPlane}) {
    for (size_t m = 0; m < 4; ++m) {
      for (unsigned seed = 0; seed < 3; ++seed) {
        const Scene s = make_scene(200, motions[m], seed == 0 ? 0.0 : 0.5, seed == 2 ? 0.2 : 0.0, 40 + seed, false, st);
        const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, o);
        INFO("plane " << static_cast<int>(st) << " motion " << m << " seed " << seed << " " << bitvo::to_string(r.status));
        if (r.status == bitvo::InitStatus::Ok || r.status == bitvo::InitStatus::AmbiguousPose) {
          ++reached_planar_test;
          flagged += r.planar;
        }
        if (r.status == bitvo::InitStatus::Ok) {
          ++ok;
          CHECK(rot_err_rad(r.T_c0_c1.q, s.T_c0_c1.q) < 0.5 * kDeg);
          CHECK(dir_err_rad(r.T_c0_c1.p, s.T_c0_c1.p) < 3 * kDeg);
        } else if (r.status == bitvo::InitStatus::AmbiguousPose) {
          ++ambiguous;
        } else {
          CHECK(r.status == bitvo::InitStatus::TooLittleParallax);
          ++not_yet;
        }
        // Forward motion towards a plane: the homography's two decompositions
        // are both visible and differ by degrees.
        if (m == 2) CHECK(r.status == bitvo::InitStatus::AmbiguousPose);
      }
    }
  }
  INFO("planar: Ok " << ok << ", AmbiguousPose " << ambiguous << ", TooLittleParallax " << not_yet);
  CHECK(flagged == reached_planar_test);  // every plane that got that far was seen as one
  // The plane's visibility disambiguates the other motions, but a plane
  // constrains the epipolar fit less (direction std 1-1.8 deg at 0.5 px),
  // hence the wider planar_max_direction_std_deg for them.
  CHECK(ok >= 4);
}

TEST_CASE("init: a plane normal hint picks the true motion of the two a plane allows", "[bitvo][init]") {
  // Forward towards a plane both decompositions are visible (AmbiguousPose
  // above); the true normal as a hint must give the true motion, the twin's
  // normal must not, and a hint near neither changes nothing.
  const bitvo::InitOptions o;
  const bitvo::SE3 T = make_pose(Eigen::Vector3d(0.02, 0.0, 0.01), Eigen::Vector3d(0.05, 0.05, 0.5));
  int hinted_ok = 0;
  for (const Structure st : {Structure::FrontoPlane, Structure::TiltedPlane}) {
    const Eigen::Vector3d n_true =
        st == Structure::FrontoPlane ? Eigen::Vector3d(0, 0, 1) : Eigen::Vector3d(0.4, -0.3, 1).normalized();
    for (unsigned seed = 0; seed < 2; ++seed) {
      const Scene s = make_scene(200, T, seed == 0 ? 0.0 : 0.5, 0.0, 70 + seed, false, st);
      const bitvo::InitResult r = bitvo::initialize_two_view(s.xn0, s.xn1, o);
      INFO("plane " << static_cast<int>(st) << " seed " << seed << ": " << bitvo::to_string(r.status));
      REQUIRE(r.status == bitvo::InitStatus::AmbiguousPose);
      REQUIRE(r.plane_normals_c0.size() == 2);
      const double a0 = bitvo::ray_angle_deg(r.plane_normals_c0[0], n_true);
      const double a1 = bitvo::ray_angle_deg(r.plane_normals_c0[1], n_true);
      INFO("normals " << a0 << " and " << a1 << " deg from the truth");
      CHECK(std::min(a0, a1) < (seed == 0 ? 0.5 : 8.0));
      const Eigen::Vector3d twin = r.plane_normals_c0[a0 < a1 ? 1 : 0];

      const bitvo::InitResult h = bitvo::initialize_two_view(s.xn0, s.xn1, o, &n_true);
      INFO("true hint: " << bitvo::to_string(h.status));
      CHECK((h.status == bitvo::InitStatus::Ok || h.status == bitvo::InitStatus::TooLittleParallax));
      if (h.status == bitvo::InitStatus::Ok) {
        ++hinted_ok;
        CHECK(h.planar_resolved);
        // Noise-free, exact; at 0.5 px within 3 of its own predicted sigmas
        // (forward, the two planes' motions are only degrees apart).
        INFO("predicted std: direction " << h.direction_std_deg << ", rotation " << h.rotation_std_deg << " deg");
        CHECK(rot_err_rad(h.T_c0_c1.q, s.T_c0_c1.q) < (seed == 0 ? 0.01 : 3 * h.rotation_std_deg) * kDeg);
        CHECK(dir_err_rad(h.T_c0_c1.p, s.T_c0_c1.p) < (seed == 0 ? 0.05 : 3 * h.direction_std_deg) * kDeg);
      }
      const bitvo::InitResult w = bitvo::initialize_two_view(s.xn0, s.xn1, o, &twin);
      INFO("twin hint: " << bitvo::to_string(w.status));
      if (w.status == bitvo::InitStatus::Ok) CHECK(dir_err_rad(w.T_c0_c1.p, s.T_c0_c1.p) > 3 * kDeg);
      const Eigen::Vector3d sideways(1, 0, 0);
      CHECK(bitvo::initialize_two_view(s.xn0, s.xn1, o, &sideways).status == bitvo::InitStatus::AmbiguousPose);
    }
  }
  CHECK(hinted_ok >= 2);
  bitvo::InitOptions b;
  b.planar_hint_max_deg = 0;
  CHECK_THROWS_WITH(b.validate(), Catch::Contains("planar_hint_max_deg"));
  b = bitvo::InitOptions{};
  b.planar_max_direction_std_deg = 0;
  CHECK_THROWS_WITH(b.validate(), Catch::Contains("planar_max_direction_std_deg"));
}

TEST_CASE("init: deterministic, independent of cv::theRNG()", "[bitvo][init]") {
  const Scene s = make_scene(200, reference_motion(), 0.8, 0.3, 9, true);
  const bitvo::InitOptions o;
  const uint64_t state_before = cv::theRNG().state;
  const bitvo::InitResult a = bitvo::initialize_two_view(s.xn0, s.xn1, o);
  CHECK(cv::theRNG().state == state_before);  // the global RNG is not used
  cv::theRNG().state = 0x12345678abcdefULL;
  (void)cv::theRNG().uniform(0.0, 1.0);
  const bitvo::InitResult b = bitvo::initialize_two_view(s.xn0, s.xn1, o);
  cv::theRNG().state = state_before;
  REQUIRE(a.status == bitvo::InitStatus::Ok);
  CHECK(same_result(a, b));
}

TEST_CASE("triangulate: agrees with cv::triangulatePoints on noisy data", "[bitvo][init]") {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.5);
  bitvo::TriangulationOptions o;
  o.max_reprojection_px = 10;  // check the solution, not the gate
  int compared = 0;
  double worst = 0, worst_exact = 0;
  for (int trial = 0; trial < 100; ++trial) {
    const bitvo::SE3 T_v_c0 = make_pose(Eigen::Vector3d(u(rng), u(rng), u(rng)), 3 * Eigen::Vector3d(u(rng), u(rng), u(rng)));
    const bitvo::SE3 T_c0_c1 = make_pose(0.1 * Eigen::Vector3d(u(rng), u(rng), u(rng)),
                                         0.5 * Eigen::Vector3d(u(rng), u(rng), 0.3 * u(rng)));
    const bitvo::SE3 T_v_c1 = T_v_c0 * T_c0_c1;
    const Eigen::Vector3d p_c0 = (2.5 + 1.5 * u(rng)) * Eigen::Vector3d(0.4 * u(rng), 0.4 * u(rng), 1.0);
    const Eigen::Vector3d p_c1 = T_c0_c1.inverse() * p_c0;
    if (p_c1.z() < 0.5) continue;
    const Eigen::Vector2d e0(p_c0.x() / p_c0.z(), p_c0.y() / p_c0.z()), e1(p_c1.x() / p_c1.z(), p_c1.y() / p_c1.z());
    const Eigen::Vector2d x0 = e0 + Eigen::Vector2d(noise(rng) / kFx, noise(rng) / kFy);
    const Eigen::Vector2d x1 = e1 + Eigen::Vector2d(noise(rng) / kFx, noise(rng) / kFy);
    Eigen::Vector3d ours;
    if (bitvo::triangulate(T_v_c0, x0, T_v_c1, x1, o, &ours) != bitvo::TriangulationStatus::Ok) continue;

    // OpenCV in the first camera's frame, P0 = [I | 0], P1 = [R_c1_c0 | p_c1_c0].
    const bitvo::SE3 T_c1_c0 = T_c0_c1.inverse();
    const Eigen::Matrix3d R = T_c1_c0.q.toRotationMatrix();
    cv::Mat P0 = cv::Mat::eye(3, 4, CV_64F), P1(3, 4, CV_64F);
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) P1.at<double>(i, j) = R(i, j);
      P1.at<double>(i, 3) = T_c1_c0.p(i);
    }
    cv::Mat a(2, 1, CV_64F), b(2, 1, CV_64F), X;
    a.at<double>(0) = x0.x();
    a.at<double>(1) = x0.y();
    b.at<double>(0) = x1.x();
    b.at<double>(1) = x1.y();
    cv::triangulatePoints(P0, P1, a, b, X);
    const Eigen::Vector3d cv_c0(X.at<double>(0) / X.at<double>(3), X.at<double>(1) / X.at<double>(3),
                                X.at<double>(2) / X.at<double>(3));
    const Eigen::Vector3d cv_v = T_v_c0 * cv_c0;
    worst = std::max(worst, (ours - cv_v).norm() / cv_c0.norm());

    // Exact observations: the v frame (OpenCV given the v-frame matrices) gives the same point.
    const bitvo::SE3 T_c0_v = T_v_c0.inverse(), T_c1_v = T_v_c1.inverse();
    cv::Mat Q0(3, 4, CV_64F), Q1(3, 4, CV_64F);
    const Eigen::Matrix3d R0 = T_c0_v.q.toRotationMatrix(), R1 = T_c1_v.q.toRotationMatrix();
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        Q0.at<double>(i, j) = R0(i, j);
        Q1.at<double>(i, j) = R1(i, j);
      }
      Q0.at<double>(i, 3) = T_c0_v.p(i);
      Q1.at<double>(i, 3) = T_c1_v.p(i);
    }
    a.at<double>(0) = e0.x();
    a.at<double>(1) = e0.y();
    b.at<double>(0) = e1.x();
    b.at<double>(1) = e1.y();
    cv::triangulatePoints(Q0, Q1, a, b, X);
    const Eigen::Vector3d cv_exact(X.at<double>(0) / X.at<double>(3), X.at<double>(1) / X.at<double>(3),
                                   X.at<double>(2) / X.at<double>(3));
    Eigen::Vector3d ours_exact;
    REQUIRE(bitvo::triangulate(T_v_c0, e0, T_v_c1, e1, o, &ours_exact) == bitvo::TriangulationStatus::Ok);
    worst_exact = std::max(worst_exact, (ours_exact - cv_exact).norm() / p_c0.norm());
    worst_exact = std::max(worst_exact, (ours_exact - T_v_c0 * p_c0).norm() / p_c0.norm());
    ++compared;
  }
  INFO("compared " << compared << ", worst relative difference noisy " << worst << ", exact " << worst_exact);
  CHECK(compared > 60);
  CHECK(worst < 1e-6);
  CHECK(worst_exact < 1e-6);
}

TEST_CASE("triangulate: statuses of degenerate geometry", "[bitvo][init]") {
  bitvo::TriangulationOptions o;
  const bitvo::SE3 c0{};
  const bitvo::SE3 c1{Eigen::Quaterniond::Identity(), Eigen::Vector3d(1, 0, 0)};
  Eigen::Vector3d p(7, 7, 7);
  const Eigen::Vector3d p0(0.2, -0.3, 4.0);
  const Eigen::Vector2d x0(p0.x() / p0.z(), p0.y() / p0.z()), x1((p0.x() - 1) / p0.z(), p0.y() / p0.z());
  SECTION("a good point") {
    REQUIRE(bitvo::triangulate(c0, x0, c1, x1, o, &p) == bitvo::TriangulationStatus::Ok);
    CHECK((p - p0).norm() < 1e-12);
    CHECK(bitvo::triangulate(c0, x0, c1, x1, o, nullptr) == bitvo::TriangulationStatus::Ok);
  }
  SECTION("rays meeting behind the cameras") {
    // The projections (X/Z, Y/Z) of (0.5, 0, -5): diverging rays.
    const Eigen::Vector3d b(0.5, 0, -5);
    CHECK(bitvo::triangulate(c0, Eigen::Vector2d(b.x() / b.z(), 0), c1, Eigen::Vector2d((b.x() - 1) / b.z(), 0), o, &p) ==
          bitvo::TriangulationStatus::BehindCamera);
    CHECK(p == Eigen::Vector3d(7, 7, 7));  // untouched
  }
  SECTION("parallel rays") {
    CHECK(bitvo::triangulate(c0, x0, c1, x0, o, &p) == bitvo::TriangulationStatus::TooLittleParallax);
    o.min_parallax_deg = 0;  // no gate: the intersection is at infinity
    CHECK(bitvo::triangulate(c0, x0, c1, x0, o, &p) == bitvo::TriangulationStatus::Degenerate);
    // Just below / above the gate: 1 m baseline at 4 m is ~14 deg; at 100 m ~0.57 deg.
    o.min_parallax_deg = 1.0;
    const Eigen::Vector3d far(0.2, -0.3, 100.0);
    const Eigen::Vector2d f0(far.x() / far.z(), far.y() / far.z()), f1((far.x() - 1) / far.z(), far.y() / far.z());
    CHECK(bitvo::triangulate(c0, f0, c1, f1, o, &p) == bitvo::TriangulationStatus::TooLittleParallax);
    o.min_parallax_deg = 0.5;
    CHECK(bitvo::triangulate(c0, f0, c1, f1, o, &p) == bitvo::TriangulationStatus::Ok);
    CHECK((p - far).norm() < 1e-9 * far.norm());
  }
  SECTION("skew rays: large reprojection") {
    const Eigen::Vector2d y1 = x1 + Eigen::Vector2d(0, 10.0 / kFy);
    CHECK(bitvo::triangulate(c0, x0, c1, y1, o, &p) == bitvo::TriangulationStatus::LargeReprojection);
    o.max_reprojection_px = 6;  // the error splits between the two views (~5 px each)
    CHECK(bitvo::triangulate(c0, x0, c1, y1, o, &p) == bitvo::TriangulationStatus::Ok);
  }
  SECTION("depth range") {
    o.max_depth = 3.0;
    CHECK(bitvo::triangulate(c0, x0, c1, x1, o, &p) == bitvo::TriangulationStatus::DepthOutOfRange);
    o.max_depth = 1e3;
    o.min_depth = 5.0;
    CHECK(bitvo::triangulate(c0, x0, c1, x1, o, &p) == bitvo::TriangulationStatus::DepthOutOfRange);
  }
  SECTION("degenerate input") {
    CHECK(bitvo::triangulate(c0, x0, c0, x1, o, &p) == bitvo::TriangulationStatus::Degenerate);  // zero baseline
    CHECK(bitvo::triangulate(c0, Eigen::Vector2d(std::nan(""), 0), c1, x1, o, &p) ==
          bitvo::TriangulationStatus::Degenerate);
    bitvo::SE3 bad = c1;
    bad.q.coeffs().setZero();
    CHECK(bitvo::triangulate(c0, x0, bad, x1, o, &p) == bitvo::TriangulationStatus::Degenerate);
    CHECK(bitvo::triangulate_multiview({c0}, {x0}, o, &p) == bitvo::TriangulationStatus::Degenerate);
    CHECK(bitvo::triangulate_multiview({c0, c1}, {x0}, o, &p) == bitvo::TriangulationStatus::Degenerate);
    CHECK_FALSE(bitvo::triangulate_linear({c0}, {x0}, &p));
    CHECK(p == Eigen::Vector3d(7, 7, 7));
  }
  SECTION("options are validated, naming the field") {
    o.max_depth = 0;
    CHECK_THROWS_WITH(bitvo::triangulate(c0, x0, c1, x1, o, &p), Catch::Contains("max_depth"));
    o = bitvo::TriangulationOptions{};
    o.max_reprojection_px = 0;
    CHECK_THROWS_WITH(o.validate(), Catch::Contains("max_reprojection_px"));
  }
}

TEST_CASE("triangulate_multiview: DLT against the truth", "[bitvo][init]") {
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.5);
  bitvo::TriangulationOptions o;
  o.max_reprojection_px = 5;
  double worst_exact = 0, err2 = 0, err6 = 0, worst_same = 0;
  int n = 0;
  for (int trial = 0; trial < 300; ++trial) {
    // Six cameras along a 1 m sideways path, looking roughly forward, at a point 3-6 m away.
    const Eigen::Vector3d p_v(u(rng), 0.5 * u(rng), 4.5 + 1.5 * u(rng));
    std::vector<bitvo::SE3> T;
    std::vector<Eigen::Vector2d> exact, noisy;
    for (int k = 0; k < 6; ++k) {
      const bitvo::SE3 Tk = make_pose(0.05 * Eigen::Vector3d(u(rng), u(rng), u(rng)),
                                      Eigen::Vector3d(-0.5 + 0.2 * k, 0.1 * u(rng), 0.1 * u(rng)));
      const Eigen::Vector3d pc = Tk.inverse() * p_v;
      T.push_back(Tk);
      exact.emplace_back(pc.x() / pc.z(), pc.y() / pc.z());
      noisy.push_back(exact.back() + Eigen::Vector2d(noise(rng) / kFx, noise(rng) / kFy));
    }
    Eigen::Vector3d p;
    REQUIRE(bitvo::triangulate_multiview(T, exact, o, &p) == bitvo::TriangulationStatus::Ok);
    worst_exact = std::max(worst_exact, (p - p_v).norm() / p_v.norm());

    // Noisy: all six views against the two end views alone (largest baseline pair).
    const std::vector<bitvo::SE3> T2{T[0], T[5]};
    const std::vector<Eigen::Vector2d> x2{noisy[0], noisy[5]};
    Eigen::Vector3d p6, p2, q2;
    if (bitvo::triangulate_multiview(T, noisy, o, &p6) != bitvo::TriangulationStatus::Ok) continue;
    if (bitvo::triangulate_multiview(T2, x2, o, &p2) != bitvo::TriangulationStatus::Ok) continue;
    REQUIRE(bitvo::triangulate(T[0], noisy[0], T[5], noisy[5], o, &q2) == bitvo::TriangulationStatus::Ok);
    worst_same = std::max(worst_same, (p2 - q2).norm());
    err6 += (p6 - p_v).squaredNorm();
    err2 += (p2 - p_v).squaredNorm();
    ++n;
  }
  const double rms6 = std::sqrt(err6 / n), rms2 = std::sqrt(err2 / n);
  INFO("exact worst " << worst_exact << ", rms error 6 views " << rms6 << " m, 2 views " << rms2 << " m (" << n << ")");
  CHECK(worst_exact < 1e-9);
  CHECK(worst_same == 0.0);  // N = 2 multiview is the two-view function
  CHECK(n > 250);
  // Four more views at intermediate baselines must help. For the depth the
  // information grows with sum (x_i - mean)^2: 0.5 m^2 for the pair, 0.7 m^2
  // for all six, so an optimal estimator gains a factor 0.85 in rms.
  CHECK(rms6 < 0.95 * rms2);
}
