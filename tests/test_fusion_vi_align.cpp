// Visual-inertial alignment (fusion/vi_align.hpp) on simulated data: the
// preintegration against the analytic trajectory and its bias Jacobians
// against numerical differences; the alignment against the known Sim(3)
// between the true camera poses and the "VO" poses (scale, gravity in v,
// velocities, gyro bias), noise-free and with IMU and VO noise (Monte Carlo:
// errors against the reported sigmas); the returned filter state against the
// last VO pose and against the truth after an EKF propagation; degenerate
// (constant-velocity) motion, bad input, timing.
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "fusion/ekf.hpp"
#include "fusion/so3.hpp"
#include "fusion/vi_align.hpp"
#include "fusion_test_util.hpp"
#include "sim/imu.hpp"
#include "sim/suite.hpp"
#include "sim/trajectory.hpp"

namespace {

using Eigen::Matrix3d;
using Eigen::Quaterniond;
using Eigen::Vector3d;
using fusion::ViAlignStatus;

constexpr double kDeg = 3.14159265358979323846 / 180.0;

int64_t to_ns(double t) { return static_cast<int64_t>(std::llround(t * 1e9)); }

double angle_between(const Vector3d& a, const Vector3d& b) { return std::atan2(a.cross(b).norm(), a.dot(b)); }

// The truth of a scenario: the Sim(3) from the world to the vision frame,
// p_v_c = lambda R_w_v^T (p_w_c - p_w_v), q_v_c = q_w_v^-1 q_w_c (ekf.hpp).
struct Vision {
  double lambda = 0.37;
  Quaterniond q_w_v = Quaterniond::Identity();
  Vector3d p_w_v = Vector3d::Zero();
};

struct ScenarioOptions {
  double t0 = 0.5;             // s, first pose on the path
  double duration = 1.5;       // s, of the pose window
  double vo_rate_hz = 30.0;
  double imu_after_s = 0.02;   // s of IMU beyond the last pose
  bool imu_noise = false;
  uint64_t seed = 1;
  Vector3d bias_gyro = Vector3d::Zero();
  double vo_sigma_p_m = 0;     // m (metric; scaled by lambda into v)
  double vo_sigma_rad = 0;     // rad, on the right of q_v_c
  Quaterniond q_i_c = fusion::exp_so3(Vector3d(0.02, -0.03, 0.01));  // camera in IMU
  Vector3d p_i_c = Vector3d(0.006, 0.04, 0.07);
};

struct Scenario {
  std::vector<fusion::VisualPose> poses;
  std::vector<fusion::ImuSample> imu;
  std::vector<sim::ImuSample> imu_sim;
  Vision vision;
};

Vision random_vision(std::mt19937_64& rng, double lambda) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Vision v;
  v.lambda = lambda;
  v.q_w_v = fusion_test::random_q(rng, 3.0);
  v.p_w_v = Vector3d(u(rng), u(rng), u(rng));
  return v;
}

fusion::VisualPose vo_pose(const sim::State& s, const Vision& v, const ScenarioOptions& so, int64_t t_ns) {
  const Vector3d p_w_c = s.p_w_b + s.q_w_b * so.p_i_c;
  const Quaterniond q_w_c = s.q_w_b * so.q_i_c;
  fusion::VisualPose p;
  p.t_ns = t_ns;
  p.p_v_c = v.lambda * (v.q_w_v.conjugate() * (p_w_c - v.p_w_v));
  p.q_v_c = v.q_w_v.conjugate() * q_w_c;
  return p;
}

Scenario make_scenario(const sim::Path& path, const Vision& vision, const ScenarioOptions& so) {
  Scenario sc;
  sc.vision = vision;
  std::mt19937_64 rng(so.seed * 7919 + 13);
  std::normal_distribution<double> nd(0.0, 1.0);
  const int n = static_cast<int>(std::lround(so.duration * so.vo_rate_hz));
  for (int k = 0; k <= n; ++k) {
    const double t = so.t0 + k / so.vo_rate_hz;
    fusion::VisualPose p = vo_pose(path.at(t), vision, so, to_ns(t));
    p.p_v_c += vision.lambda * so.vo_sigma_p_m * Vector3d(nd(rng), nd(rng), nd(rng));
    p.q_v_c = p.q_v_c * fusion::exp_so3(so.vo_sigma_rad * Vector3d(nd(rng), nd(rng), nd(rng)));
    sc.poses.push_back(p);
  }
  sim::ImuOptions io;
  io.noise = so.imu_noise;
  io.seed = so.seed;
  io.bias_gyro0 = so.bias_gyro;
  sc.imu_sim = sim::simulate_imu(path, so.t0 - 0.02, so.t0 + so.duration + so.imu_after_s, io);
  for (const sim::ImuSample& s : sc.imu_sim) sc.imu.push_back(fusion_test::to_fusion(s));
  return sc;
}

fusion::ViAlignOptions align_options(const ScenarioOptions& so) {
  fusion::ViAlignOptions o;
  o.q_i_c = so.q_i_c;
  o.p_i_c = so.p_i_c;
  return o;
}

// Errors of an alignment against the truth, all in metric v (the yaw of w is free).
struct Errors {
  double lambda_rel = 0;   // |lambda / lambda_true - 1|
  double gravity_rad = 0;  // angle between g_v and R_w_v^T g_w
  double velocity = 0;     // m/s, worst keyframe
  double position = 0;     // m, the state's IMU position in metric v
};

Errors errors(const fusion::ViAlignment& a, const sim::Path& path, const Vision& v, const Vector3d& g_w) {
  Errors e;
  e.lambda_rel = std::abs(a.lambda / v.lambda - 1.0);
  e.gravity_rad = angle_between(a.g_v, v.q_w_v.conjugate() * g_w);
  const Matrix3d R_v_w_est = a.q_w_v.toRotationMatrix().transpose();
  for (size_t k = 0; k < a.t_ns.size(); ++k) {
    const sim::State s = path.at(1e-9 * static_cast<double>(a.t_ns[k]));
    e.velocity = std::max(e.velocity, (R_v_w_est * a.v_w_i[k] - v.q_w_v.conjugate() * s.v_w).norm());
  }
  const sim::State s = path.at(1e-9 * static_cast<double>(a.state.t_ns));
  e.position = (R_v_w_est * a.state.p_w_i - v.q_w_v.conjugate() * (s.p_w_b - v.p_w_v)).norm();
  return e;
}

// Hand-held-like walks already in motion at the window's start (the case
// this alignment is for), shaped as the simulator suite's A..H but built
// here so that the test does not depend on the suite's start-up profile.
std::shared_ptr<const sim::Path> walk(const std::string& name) {
  using K = sim::SegmentKind;
  constexpr double pi = 3.14159265358979323846;
  auto seg = [](K k, double len, double radius = 0.5) {
    sim::Segment g;
    g.kind = k;
    g.length_m = len;
    g.radius_m = radius;
    return g;
  };
  sim::ChainOptions c;
  c.speed = 0.45;
  if (name == "A") {  // circle facing +x
    c.segments = {seg(K::Arc, 2 * pi * 0.35, 0.35)};
    c.look = sim::ChainLook::Fixed;
  } else if (name == "B") {  // curve with a height wave
    c.segments = {seg(K::Arc, 2.0, 1.2)};
    c.speed = 0.5;
    c.height_amplitude_m = 0.1;
  } else if (name == "C") {  // straight at constant speed
    c.segments = {seg(K::Straight, 2.0)};
    c.speed = 0.5;
  } else if (name == "D") {  // zigzag
    c.segments = {seg(K::Zigzag, 2.0)};
  } else if (name == "E") {  // straight, 90 degree turn, straight
    c.segments = {seg(K::Straight, 0.8), seg(K::Arc, 0.5 * pi / 2, 0.5), seg(K::Straight, 0.6)};
    c.speed = 0.5;
  } else if (name == "F") {  // half circle then zigzag, facing +x
    c.segments = {seg(K::Arc, 0.4 * pi, 0.4), seg(K::Zigzag, 1.0)};
    c.look = sim::ChainLook::Fixed;
  } else if (name == "G") {  // S-curve
    c.segments = {seg(K::Arc, 0.8 * pi / 3, 0.8), seg(K::Arc, 0.8 * pi / 3, -0.8), seg(K::Straight, 0.5)};
    c.speed = 0.5;
    c.height_amplitude_m = 0.05;
  } else {  // "H": straight, zigzag, right arc
    c.segments = {seg(K::Straight, 0.6), seg(K::Zigzag, 1.0), seg(K::Arc, pi / 4, -1.0)};
  }
  return sim::make_chain(c);
}

}  // namespace

TEST_CASE("vi_align: preintegration matches the analytic trajectory and its bias Jacobian", "[vi_align]") {
  const auto path = walk("D");
  sim::ImuOptions io;
  io.noise = false;
  const auto imu_sim = sim::simulate_imu(*path, 0.5, 2.0, io);
  std::vector<fusion::ImuSample> imu;
  for (const auto& s : imu_sim) imu.push_back(fusion_test::to_fusion(s));
  const Vector3d g_w = io.gravity;
  double worst_r = 0, worst_b = 0, worst_a = 0, worst_j = 0, worst_ja = 0, worst_jb = 0;
  for (double ta : {0.7013, 1.0, 1.31234}) {
    for (double len : {0.1, 0.2337}) {
      const double tb = ta + len;
      const fusion::ImuPreintegration pre =
          fusion::preintegrate_imu(imu, to_ns(ta), to_ns(tb), Vector3d::Zero(), Vector3d::Zero(), 0.05);
      REQUIRE(pre.ok);
      CHECK(pre.dt == Approx(1e-9 * static_cast<double>(to_ns(tb) - to_ns(ta))));
      const sim::State a = path->at(1e-9 * static_cast<double>(to_ns(ta)));
      const sim::State b = path->at(1e-9 * static_cast<double>(to_ns(tb)));
      const double dt = pre.dt;
      const Matrix3d Ra_t = a.q_w_b.toRotationMatrix().transpose();
      const Vector3d beta = Ra_t * (b.v_w - a.v_w - g_w * dt);
      const Vector3d alpha = Ra_t * (b.p_w_b - a.p_w_b - a.v_w * dt - 0.5 * g_w * dt * dt);
      worst_r = std::max(worst_r, fusion::log_so3(pre.dR.conjugate() * (a.q_w_b.conjugate() * b.q_w_b)).norm());
      worst_b = std::max(worst_b, (pre.beta - beta).norm());
      worst_a = std::max(worst_a, (pre.alpha - alpha).norm());
      // The gravity-dominated increments are far from zero: the comparison is not vacuous.
      REQUIRE(beta.norm() > 0.5);
      // Bias Jacobian of dR by central differences on the right.
      const double h = 1e-5;
      for (int k = 0; k < 3; ++k) {
        const Vector3d d = Vector3d::Unit(k) * h;
        const auto pp = fusion::preintegrate_imu(imu, to_ns(ta), to_ns(tb), d, Vector3d::Zero(), 0.05);
        const auto pm = fusion::preintegrate_imu(imu, to_ns(ta), to_ns(tb), -d, Vector3d::Zero(), 0.05);
        const Vector3d num = (fusion::log_so3(pre.dR.conjugate() * pp.dR) - fusion::log_so3(pre.dR.conjugate() * pm.dR)) / (2 * h);
        worst_j = std::max(worst_j, (num - pre.J_R_bg.col(k)).norm());
        const Vector3d num_a = (pp.alpha - pm.alpha) / (2 * h), num_b = (pp.beta - pm.beta) / (2 * h);
        worst_ja = std::max(worst_ja, (num_a - pre.J_alpha_bg.col(k)).norm() / pre.J_alpha_bg.norm());
        worst_jb = std::max(worst_jb, (num_b - pre.J_beta_bg.col(k)).norm() / pre.J_beta_bg.norm());
      }
      // The bias enters as a rate offset: J ~= -dt I for slow rotations.
      CHECK((pre.J_R_bg + dt * Matrix3d::Identity()).norm() < 0.05 * dt);
    }
  }
  std::printf("[vi_align] preintegration vs analytic: dR %.2g rad, beta %.2g m/s, alpha %.2g m; vs numeric: J_R_bg %.2g, "
              "J_alpha_bg %.2g, J_beta_bg %.2g (relative)\n",
              worst_r, worst_b, worst_a, worst_j, worst_ja, worst_jb);
  // Midpoint rates at 400 Hz on a smooth path: discretisation errors only.
  CHECK(worst_r < 5e-6);
  CHECK(worst_b < 3e-5);
  CHECK(worst_a < 5e-6);
  CHECK(worst_j < 1e-7);
  // First order in the rotation within each 2.5 ms step.
  CHECK(worst_ja < 1e-3);
  CHECK(worst_jb < 1e-3);

  // Not covered / gaps / empty interval.
  CHECK_FALSE(fusion::preintegrate_imu(imu, to_ns(0.4), to_ns(0.6), Vector3d::Zero(), Vector3d::Zero(), 0.05).ok);
  CHECK_FALSE(fusion::preintegrate_imu(imu, to_ns(1.9), to_ns(2.1), Vector3d::Zero(), Vector3d::Zero(), 0.05).ok);
  CHECK_FALSE(fusion::preintegrate_imu(imu, to_ns(1.0), to_ns(1.0), Vector3d::Zero(), Vector3d::Zero(), 0.05).ok);
  std::vector<fusion::ImuSample> holed;
  for (const auto& s : imu)
    if (s.t_ns < to_ns(1.0) || s.t_ns > to_ns(1.06)) holed.push_back(s);
  CHECK_FALSE(fusion::preintegrate_imu(holed, to_ns(0.9), to_ns(1.1), Vector3d::Zero(), Vector3d::Zero(), 0.05).ok);
  CHECK(fusion::preintegrate_imu(holed, to_ns(0.9), to_ns(1.1), Vector3d::Zero(), Vector3d::Zero(), 0.1).ok);
}

TEST_CASE("vi_align: noise-free alignment recovers scale, gravity, velocities and a ready state", "[vi_align]") {
  std::mt19937_64 rng(11);
  int runs = 0;
  double worst_l = 0, worst_g = 0, worst_v = 0, worst_p = 0, worst_pred = 0;
  for (const std::string name : {"D", "A", "E", "G"}) {
    const auto path = walk(name);
    for (double lambda : {0.37, 2.5}) {
      ScenarioOptions so;
      so.imu_after_s = 0.35;  // for the EKF propagation after the window
      const Vision vision = random_vision(rng, lambda);
      Scenario sc = make_scenario(*path, vision, so);
      const fusion::ViAlignOptions o = align_options(so);
      const fusion::ViAlignment a = fusion::align_visual_inertial(sc.poses, sc.imu, o);
      INFO("path " << name << ", lambda " << lambda << ": " << fusion::to_string(a.status));
      REQUIRE(a.status == ViAlignStatus::Ok);
      ++runs;
      const Errors e = errors(a, *path, vision, o.gravity_w);
      worst_l = std::max(worst_l, e.lambda_rel);
      worst_g = std::max(worst_g, e.gravity_rad);
      worst_v = std::max(worst_v, e.velocity);
      worst_p = std::max(worst_p, e.position);
      CHECK(e.lambda_rel < 1e-3);
      CHECK(e.gravity_rad < 0.5 * kDeg);
      CHECK(e.velocity < 0.02);
      CHECK(e.position < 2e-3);
      CHECK(a.b_g.norm() < 1e-4);
      CHECK(a.g_v.norm() == Approx(o.gravity_w.norm()).epsilon(1e-12));
      CHECK(std::abs(a.g_free_norm - o.gravity_w.norm()) < 0.05);
      CHECK(a.lambda_rel_sigma < 1e-3);
      // The keyframes: about every 0.1 s of the 30 Hz poses, the last pose last.
      REQUIRE(a.t_ns.size() == a.v_w_i.size());
      CHECK(a.t_ns.size() == 16);
      CHECK(a.t_ns.front() == sc.poses.front().t_ns);
      CHECK(a.t_ns.back() == sc.poses.back().t_ns);
      for (size_t k = 1; k < a.t_ns.size(); ++k) {
        const double d = 1e-9 * static_cast<double>(a.t_ns[k] - a.t_ns[k - 1]);
        CHECK((d > 0.099 && d < 0.15));
      }
      // q_w_v takes g_v to gravity_w.
      CHECK(angle_between(a.q_w_v * a.g_v, o.gravity_w) < 1e-9);

      // The state reproduces the last VO pose through the EKF's own measurement model.
      const fusion::NominalState& x = a.state;
      CHECK(x.t_ns == sc.poses.back().t_ns);
      CHECK(x.lambda == a.lambda);
      CHECK(x.p_w_v.norm() == 0.0);
      CHECK(x.v_w_i.isApprox(a.v_w_i.back()));
      Vector3d p_v_c;
      Quaterniond q_v_c;
      fusion::measure_pose(x, &p_v_c, &q_v_c);
      CHECK((p_v_c - sc.poses.back().p_v_c).norm() < 1e-9 * (1.0 + p_v_c.norm()));
      CHECK(fusion::log_so3(q_v_c.conjugate() * sc.poses.back().q_v_c).norm() < 1e-9);

      // Ready: an EKF started from it predicts the VO pose 0.3 s later.
      fusion::Ekf ekf;
      REQUIRE(ekf.initialize(x, fusion_test::prior_P()) == fusion::InitStatus::Ok);
      int64_t t_end = x.t_ns;
      for (const fusion::ImuSample& s : sc.imu)
        if (s.t_ns >= x.t_ns && s.t_ns <= x.t_ns + to_ns(0.3)) {
          ekf.propagate(s);
          t_end = s.t_ns;
        }
      REQUIRE(t_end > x.t_ns + to_ns(0.29));
      fusion::measure_pose(ekf.state(), &p_v_c, &q_v_c);
      const fusion::VisualPose truth = vo_pose(path->at(1e-9 * static_cast<double>(t_end)), vision, so, t_end);
      const double pred = (p_v_c - truth.p_v_c).norm() / lambda;  // m
      worst_pred = std::max(worst_pred, pred);
      CHECK(pred < 5e-3);
      CHECK(fusion::log_so3(q_v_c.conjugate() * truth.q_v_c).norm() < 1e-3);
    }
  }
  std::printf("[vi_align] noise-free, %d runs: worst lambda %.2g, gravity %.3g deg, velocity %.2g m/s, "
              "position %.2g m, EKF 0.3 s prediction %.2g m\n",
              runs, worst_l, worst_g / kDeg, worst_v, worst_p, worst_pred);

  // Variants: every pose a keyframe; no gravity refinement; 20 Hz poses.
  const auto path = walk("D");
  ScenarioOptions so;
  const Vision vision = random_vision(rng, 0.37);
  const Scenario sc = make_scenario(*path, vision, so);
  fusion::ViAlignOptions o = align_options(so);
  o.keyframe_interval_s = 0;
  fusion::ViAlignment a = fusion::align_visual_inertial(sc.poses, sc.imu, o);
  REQUIRE(a.status == ViAlignStatus::Ok);
  CHECK(a.t_ns.size() == sc.poses.size());
  CHECK(errors(a, *path, vision, o.gravity_w).lambda_rel < 1e-3);
  o = align_options(so);
  o.gravity_refinements = 0;
  a = fusion::align_visual_inertial(sc.poses, sc.imu, o);
  REQUIRE(a.status == ViAlignStatus::Ok);
  CHECK(a.iterations == 0);
  CHECK(a.g_v.norm() == Approx(o.gravity_w.norm()));
  CHECK(errors(a, *path, vision, o.gravity_w).lambda_rel < 1e-3);
  so.vo_rate_hz = 20;
  const Scenario sc20 = make_scenario(*path, vision, so);
  a = fusion::align_visual_inertial(sc20.poses, sc20.imu, align_options(so));
  REQUIRE(a.status == ViAlignStatus::Ok);
  CHECK(a.t_ns.size() == 16);
  CHECK(errors(a, *path, vision, o.gravity_w).lambda_rel < 1e-3);
}

TEST_CASE("vi_align: recovers the gyroscope bias", "[vi_align]") {
  const Vector3d bias(0.01, -0.02, 0.015);
  std::mt19937_64 rng(5);
  for (const std::string name : {"D", "B"}) {
    const auto path = walk(name);
    ScenarioOptions so;
    so.bias_gyro = bias;
    const Vision vision = random_vision(rng, 2.5);
    const Scenario sc = make_scenario(*path, vision, so);
    fusion::ViAlignOptions o = align_options(so);
    const fusion::ViAlignment a = fusion::align_visual_inertial(sc.poses, sc.imu, o);
    INFO("path " << name << ": " << fusion::to_string(a.status));
    REQUIRE(a.status == ViAlignStatus::Ok);
    const Errors e = errors(a, *path, vision, o.gravity_w);
    std::printf("[vi_align] gyro bias, path %s: error %.2g rad/s; lambda %.2g, gravity %.3g deg\n", name.c_str(),
                (a.b_g - bias).norm(), e.lambda_rel, e.gravity_rad / kDeg);
    CHECK((a.b_g - bias).norm() < 1e-3);
    CHECK(e.lambda_rel < 1e-3);
    CHECK(e.gravity_rad < 0.5 * kDeg);
    CHECK(e.velocity < 0.02);
    CHECK(a.state.b_g == a.b_g);

    // Not estimated: the given bias is used as is, and the alignment is worse.
    o.estimate_gyro_bias = false;
    o.b_g = Vector3d::Zero();
    const fusion::ViAlignment a0 = fusion::align_visual_inertial(sc.poses, sc.imu, o);
    CHECK(a0.b_g == Vector3d::Zero());
    if (a0.status == ViAlignStatus::Ok) {
      const Errors e0 = errors(a0, *path, vision, o.gravity_w);
      std::printf("[vi_align]   bias not estimated: lambda %.2g, gravity %.3g deg, velocity %.2g m/s\n", e0.lambda_rel,
                  e0.gravity_rad / kDeg, e0.velocity);
      CHECK(e0.velocity > 5 * e.velocity);
    }
    // With IMU noise (exact VO poses) the bias is still recovered.
    ScenarioOptions noisy = so;
    noisy.imu_noise = true;
    noisy.seed = 7;
    const Scenario scn = make_scenario(*path, vision, noisy);
    const fusion::ViAlignment an = fusion::align_visual_inertial(scn.poses, scn.imu, align_options(noisy));
    REQUIRE(an.status == ViAlignStatus::Ok);
    std::printf("[vi_align]   with IMU noise: bias error %.2g rad/s\n", (an.b_g - bias).norm());
    CHECK((an.b_g - bias).norm() < 1e-3);
    // Given the true bias instead, nothing to estimate.
    o.b_g = bias;
    const fusion::ViAlignment a1 = fusion::align_visual_inertial(sc.poses, sc.imu, o);
    REQUIRE(a1.status == ViAlignStatus::Ok);
    CHECK(errors(a1, *path, vision, o.gravity_w).lambda_rel < 1e-3);
  }
}

TEST_CASE("vi_align: IMU and VO noise", "[vi_align]") {
  std::mt19937_64 rng(21);
  const std::vector<std::string> names = {"D", "A", "E", "G", "F", "H"};
  int runs = 0, within_3sigma = 0;
  double worst_l = 0, worst_g = 0, worst_v = 0, sum_z2 = 0, sum_l2 = 0, sum_vz2 = 0, sum_gz2 = 0;
  for (int run = 0; run < 12; ++run) {
    const std::string& name = names[static_cast<size_t>(run) % names.size()];
    const auto path = walk(name);
    ScenarioOptions so;
    so.imu_noise = true;
    so.seed = static_cast<uint64_t>(100 + run);
    so.bias_gyro = Vector3d(0.01, -0.02, 0.015);
    so.vo_sigma_p_m = 1e-3;
    so.vo_sigma_rad = 0.1 * kDeg;
    const Vision vision = random_vision(rng, run % 2 ? 0.37 : 2.5);
    const Scenario sc = make_scenario(*path, vision, so);
    const fusion::ViAlignOptions o = align_options(so);
    const fusion::ViAlignment a = fusion::align_visual_inertial(sc.poses, sc.imu, o);
    INFO("run " << run << ", path " << name << ": " << fusion::to_string(a.status) << ", rel sigma "
                << a.lambda_rel_sigma);
    REQUIRE(a.status == ViAlignStatus::Ok);
    ++runs;
    const Errors e = errors(a, *path, vision, o.gravity_w);
    worst_l = std::max(worst_l, e.lambda_rel);
    worst_g = std::max(worst_g, e.gravity_rad);
    worst_v = std::max(worst_v, e.velocity);
    sum_l2 += e.lambda_rel * e.lambda_rel;
    {
      const sim::State last = path->at(1e-9 * static_cast<double>(a.state.t_ns));
      const Vector3d dv = a.q_w_v.conjugate() * a.v_w_i.back() - vision.q_w_v.conjugate() * last.v_w;
      sum_vz2 += dv.squaredNorm() / (3.0 * a.v_sigma * a.v_sigma);  // per axis
      sum_gz2 += std::pow(e.gravity_rad / a.tilt_sigma, 2) / 2.0;   // two tangent axes, largest sigma
    }
    const double z = e.lambda_rel / a.lambda_rel_sigma;
    sum_z2 += z * z;
    within_3sigma += z < 3.0;
    CHECK(e.lambda_rel < 0.06);
    CHECK(e.gravity_rad < 0.25 * kDeg);
    CHECK(e.velocity < 0.03);
    // 0.1 deg per pose over 1.5 s bounds the bias to ~1e-3 rad/s (1-sigma per axis 6e-4).
    CHECK((a.b_g - so.bias_gyro).norm() < 3e-3);
    CHECK(a.lambda_rel_sigma > 0);
    CHECK(a.lambda_rel_sigma < 0.06);
    CHECK(e.lambda_rel < 3.5 * a.lambda_rel_sigma);
    // The rotation fit leaves the VO rotation noise: E|e|^2 = 3 sigma^2 (M - 2) / M.
    const double M = static_cast<double>(sc.poses.size());
    const double expected = so.vo_sigma_rad * std::sqrt(3.0 * (M - 2.0) / M);
    CHECK(a.rotation_rms > 0.75 * expected);
    CHECK(a.rotation_rms < 1.25 * expected);
  }
  const double z_rms = std::sqrt(sum_z2 / runs);
  std::printf("[vi_align] IMU noise + VO 1 mm / 0.1 deg, %d runs: lambda error RMS %.2g %%, worst %.2g %%, gravity %.3g deg, "
              "velocity %.3g m/s; scale error / reported sigma RMS %.2f, %d of %d within 3 sigma\n",
              runs, 100 * std::sqrt(sum_l2 / runs), 100 * worst_l, worst_g / kDeg, worst_v, z_rms, within_3sigma, runs);
  const double v_z = std::sqrt(sum_vz2 / runs), g_z = std::sqrt(sum_gz2 / runs);
  std::printf("[vi_align]   velocity error / v_sigma RMS %.2f, gravity error / tilt_sigma RMS %.2f\n", v_z, g_z);
  CHECK(v_z < 2.0);
  CHECK(g_z < 2.0);
  CHECK(v_z > 0.3);
  CHECK(g_z > 0.2);
  // The residual-scaled LS sigma is only approximate (VO noise correlates
  // neighbouring pairs), but it must be the right order of magnitude.
  CHECK(z_rms < 2.0);
  CHECK(z_rms > 0.4);
}

TEST_CASE("vi_align: constant-velocity straight motion is not observable", "[vi_align]") {
  sim::TrajectoryParams tp;
  tp.kind = sim::Kind::Straight;
  tp.speed = 0.5;
  std::mt19937_64 rng(8);
  // No rotation, no acceleration: the scale is exactly unobservable (a
  // change of scale is absorbed by the velocities), whatever the noise.
  tp.wobble = 0.0;
  for (int seed = 0; seed < 6; ++seed) {
    tp.heading = 0.4 + seed;
    const sim::Trajectory path(tp);
    ScenarioOptions so;
    so.seed = static_cast<uint64_t>(seed + 1);
    so.imu_noise = seed % 2 == 1;
    if (seed >= 2) {
      so.vo_sigma_p_m = 1e-3;
      so.vo_sigma_rad = 0.1 * kDeg;
    }
    const Vision vision = random_vision(rng, seed % 2 ? 0.37 : 2.5);
    const Scenario sc = make_scenario(path, vision, so);
    const fusion::ViAlignment a = fusion::align_visual_inertial(sc.poses, sc.imu, align_options(so));
    INFO("seed " << seed << ": " << fusion::to_string(a.status) << ", lambda " << a.lambda << " (true "
                 << vision.lambda << "), rel sigma " << a.lambda_rel_sigma);
    CHECK(a.status == ViAlignStatus::NotObservable);
    CHECK(std::isfinite(a.lambda));
    CHECK(std::isfinite(a.lambda_rel_sigma));
  }
  // With the default wobble the rotation swings the camera on its lever arm
  // and the scale becomes weakly observable: noise-free it is right, and
  // with noise any Ok result must be within 4 of its reported sigmas (the
  // residual-scaled sigma is itself uncertain, ~35 degrees of freedom).
  tp.wobble = 0.03;
  int ok = 0, not_observable = 0;
  for (int seed = 0; seed < 12; ++seed) {
    tp.heading = 0.3 * seed;
    const sim::Trajectory path(tp);
    ScenarioOptions so;
    so.seed = static_cast<uint64_t>(seed + 1);
    so.imu_noise = seed > 0;
    if (seed > 0) {
      so.vo_sigma_p_m = 1e-3;
      so.vo_sigma_rad = 0.1 * kDeg;
    }
    const Vision vision = random_vision(rng, seed % 2 ? 0.37 : 2.5);
    const Scenario sc = make_scenario(path, vision, so);
    const fusion::ViAlignment a = fusion::align_visual_inertial(sc.poses, sc.imu, align_options(so));
    const double err = std::abs(a.lambda / vision.lambda - 1.0);
    INFO("wobble, seed " << seed << ": " << fusion::to_string(a.status) << ", scale error " << err << ", rel sigma "
                         << a.lambda_rel_sigma);
    if (seed == 0) {
      REQUIRE(a.status == ViAlignStatus::Ok);
      CHECK(err < 1e-3);
      continue;
    }
    CHECK((a.status == ViAlignStatus::Ok || a.status == ViAlignStatus::NotObservable));
    if (a.status == ViAlignStatus::Ok) {
      ++ok;
      CHECK(err < 4.0 * a.lambda_rel_sigma);
    } else {
      ++not_observable;
    }
  }
  std::printf("[vi_align] straight at constant speed with wobble, noisy: %d ok (within 4 sigma), %d not observable\n",
              ok, not_observable);
  CHECK(not_observable >= 4);
}

TEST_CASE("vi_align: bad input gives a status, never NaN", "[vi_align]") {
  const auto path = walk("D");
  std::mt19937_64 rng(3);
  ScenarioOptions so;
  const Vision vision = random_vision(rng, 0.37);
  const Scenario sc = make_scenario(*path, vision, so);
  const fusion::ViAlignOptions o = align_options(so);
  REQUIRE(fusion::align_visual_inertial(sc.poses, sc.imu, o).status == ViAlignStatus::Ok);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto status = [&](const std::vector<fusion::VisualPose>& p, const std::vector<fusion::ImuSample>& imu) {
    const fusion::ViAlignment a = fusion::align_visual_inertial(p, imu, o);
    CHECK(std::isfinite(a.lambda));
    CHECK(a.g_v.allFinite());
    CHECK(a.b_g.allFinite());
    return a.status;
  };

  auto poses = sc.poses;
  poses[7].p_v_c.y() = nan;
  CHECK(status(poses, sc.imu) == ViAlignStatus::NonFinite);
  poses = sc.poses;
  poses[3].q_v_c.coeffs() << 0, 0, std::numeric_limits<double>::infinity(), 1;
  CHECK(status(poses, sc.imu) == ViAlignStatus::NonFinite);
  poses = sc.poses;
  poses[3].q_v_c.coeffs().setZero();
  CHECK(status(poses, sc.imu) == ViAlignStatus::NonFinite);
  auto imu = sc.imu;
  imu[100].gyro.x() = nan;
  CHECK(status(sc.poses, imu) == ViAlignStatus::NonFinite);

  CHECK(status({}, sc.imu) == ViAlignStatus::TooFewPoses);
  CHECK(status({sc.poses[0], sc.poses[10], sc.poses[20]}, sc.imu) == ViAlignStatus::TooFewPoses);
  // 0.5 s of poses: 6 keyframes, but shorter than min_duration_s.
  CHECK(status(std::vector<fusion::VisualPose>(sc.poses.begin(), sc.poses.begin() + 16), sc.imu) ==
        ViAlignStatus::TooShort);

  CHECK(status(sc.poses, {}) == ViAlignStatus::NoImu);
  imu.assign(sc.imu.begin() + 20, sc.imu.end());  // starts after the first pose
  CHECK(status(sc.poses, imu) == ViAlignStatus::NoImu);
  imu.assign(sc.imu.begin(), sc.imu.end() - 12);  // ends before the last pose
  CHECK(status(sc.poses, imu) == ViAlignStatus::NoImu);
  imu.clear();
  for (const auto& s : sc.imu)
    if (s.t_ns < to_ns(1.0) || s.t_ns > to_ns(1.1)) imu.push_back(s);  // a 0.1 s gap
  CHECK(status(sc.poses, imu) == ViAlignStatus::NoImu);

  // Input order does not matter (sorted internally), duplicates are dropped.
  poses = sc.poses;
  imu = sc.imu;
  std::shuffle(poses.begin(), poses.end(), rng);
  std::shuffle(imu.begin(), imu.end(), rng);
  poses.push_back(poses.front());
  const fusion::ViAlignment ref = fusion::align_visual_inertial(sc.poses, sc.imu, o);
  const fusion::ViAlignment shuf = fusion::align_visual_inertial(poses, imu, o);
  REQUIRE(shuf.status == ViAlignStatus::Ok);
  CHECK(shuf.lambda == Approx(ref.lambda).epsilon(1e-12));
  CHECK(shuf.t_ns == ref.t_ns);

  // A VO scale of the wrong sign (mirrored positions) cannot be positive.
  poses = sc.poses;
  for (auto& p : poses) p.p_v_c = -p.p_v_c;
  const ViAlignStatus mirrored = status(poses, sc.imu);
  CHECK(mirrored == ViAlignStatus::BadScale);

  // Options name the bad field.
  auto throws_naming = [](fusion::ViAlignOptions bad, const std::string& field) {
    try {
      bad.validate();
      FAIL("no exception for " << field);
    } catch (const std::invalid_argument& e) {
      CHECK(std::string(e.what()).find(field) != std::string::npos);
    }
  };
  fusion::ViAlignOptions bad = o;
  bad.min_keyframes = 3;
  throws_naming(bad, "min_keyframes");
  bad = o;
  bad.max_scale_rel_sigma = 0;
  throws_naming(bad, "max_scale_rel_sigma");
  bad = o;
  bad.gravity_w.setZero();
  throws_naming(bad, "gravity_w");
  bad = o;
  bad.keyframe_interval_s = -0.1;
  throws_naming(bad, "keyframe_interval_s");
  bad = o;
  bad.p_i_c.x() = nan;
  throws_naming(bad, "p_i_c");
  bad = o;
  bad.q_i_c.coeffs().setZero();
  throws_naming(bad, "q_i_c");
  bad = o;
  bad.gravity_refinements = -1;
  throws_naming(bad, "gravity_refinements");
  CHECK_THROWS_AS(fusion::align_visual_inertial(sc.poses, sc.imu, bad), std::invalid_argument);
}

TEST_CASE("vi_align: timing of a 1.5 s window at 400 Hz", "[vi_align]") {
  const auto path = walk("D");
  std::mt19937_64 rng(4);
  ScenarioOptions so;
  so.imu_noise = true;
  so.vo_sigma_p_m = 1e-3;
  so.vo_sigma_rad = 0.1 * kDeg;
  const Scenario sc = make_scenario(*path, random_vision(rng, 0.37), so);
  const fusion::ViAlignOptions o = align_options(so);
  const int reps = 20;
  fusion::ViAlignment a;
  const auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < reps; ++r) a = fusion::align_visual_inertial(sc.poses, sc.imu, o);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() / reps;
  REQUIRE(a.status == ViAlignStatus::Ok);
  std::printf("[vi_align] one alignment: %zu poses (30 Hz), %zu IMU samples, %zu keyframes: %.2f ms\n",
              sc.poses.size(), sc.imu.size(), a.t_ns.size(), ms);
  CHECK(ms < 100.0);
}
