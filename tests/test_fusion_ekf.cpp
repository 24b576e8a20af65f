// Unit tests of the iterated EKF (fusion/include/fusion/ekf.hpp): Jacobians
// against numerical differentiation on the manifold, the IMU step against a
// fine independent integration, the IEKF against the one-shot EKF on the MAP
// cost, the delayed-pose buffer against in-order processing, and bad input.
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <random>
#include <utility>
#include <vector>

#include "fusion/ekf.hpp"
#include "fusion/so3.hpp"
#include "fusion_test_util.hpp"

namespace {

using Eigen::Matrix3d;
using Eigen::Quaterniond;
using Eigen::Vector3d;
using fusion::ErrorIndex;
using fusion::MatrixEd;
using fusion::Matrix6d;
using fusion::NominalState;
using fusion::VectorEd;

using fusion_test::random_q;

NominalState random_state(uint64_t seed) {
  std::mt19937_64 rng(seed);
  NominalState x = fusion_test::random_state(rng);
  x.t_ns = 1000000;
  return x;
}

MatrixEd default_P() { return fusion_test::prior_P(); }

Matrix6d pose_R(double sp, double sr) {
  fusion::Vector6d d;
  d << Vector3d::Constant(sp * sp), Vector3d::Constant(sr * sr);
  Matrix6d R = d.asDiagonal();
  R(0, 4) = R(4, 0) = 0.3 * sp * sr;  // some correlation, as BIT-VO's covariances have
  return R;
}

}  // namespace

TEST_CASE("SO(3) Jacobians match numerical differences", "[fusion]") {
  std::mt19937_64 rng(3);
  for (double angle : {1e-4, 5e-3, 0.3, 2.5}) {
    const Vector3d phi = fusion::log_so3(random_q(rng, angle)).normalized() * angle;
    const Matrix3d Jr = fusion::right_jacobian(phi), Jl = fusion::left_jacobian(phi);
    const double h = 1e-6;
    for (int k = 0; k < 3; ++k) {
      const Vector3d d = Vector3d::Unit(k) * h;
      const Vector3d num_r = (fusion::log_so3(fusion::exp_so3(phi).conjugate() * fusion::exp_so3(phi + d)) -
                              fusion::log_so3(fusion::exp_so3(phi).conjugate() * fusion::exp_so3(phi - d))) /
                             (2 * h);
      const Vector3d num_l = (fusion::log_so3(fusion::exp_so3(phi + d) * fusion::exp_so3(phi).conjugate()) -
                              fusion::log_so3(fusion::exp_so3(phi - d) * fusion::exp_so3(phi).conjugate())) /
                             (2 * h);
      REQUIRE((num_r - Jr.col(k)).norm() < 1e-8);
      REQUIRE((num_l - Jl.col(k)).norm() < 1e-8);
    }
    REQUIRE((fusion::left_jacobian_inv(phi) * Jl - Matrix3d::Identity()).norm() < 1e-10);
    // second_integral against a midpoint quadrature of integral_0^1 (1 - s) Exp(s phi) ds.
    Matrix3d quad = Matrix3d::Zero();
    const int n = 2000;
    for (int i = 0; i < n; ++i) {
      const double s = (i + 0.5) / n;
      quad += (1 - s) * fusion::exp_so3(s * phi).toRotationMatrix() / n;
    }
    REQUIRE((quad - fusion::second_integral(phi)).norm() < 1e-6);
  }
}

TEST_CASE("measurement Jacobian matches numerical differentiation on the manifold", "[fusion]") {
  const Vector3d p_i_c(0.006, 0.04, 0.07);
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    const NominalState x = random_state(seed);
    const fusion::Matrix6xEd H = fusion::measurement_jacobian(x);
    Vector3d p0;
    Quaterniond q0;
    fusion::measure_pose(x, &p0, &q0);
    const double h = 1e-6;
    double worst = 0;
    for (int j = 0; j < fusion::kErrorDim; ++j) {
      Vector3d pp, pm;
      Quaterniond qp, qm;
      fusion::measure_pose(fusion::boxplus(x, VectorEd::Unit(j) * h), &pp, &qp);
      fusion::measure_pose(fusion::boxplus(x, -VectorEd::Unit(j) * h), &pm, &qm);
      fusion::Vector6d num;
      num.head<3>() = (pp - pm) / (2 * h);
      num.tail<3>() = (fusion::log_so3(q0.conjugate() * qp) - fusion::log_so3(q0.conjugate() * qm)) / (2 * h);
      worst = std::max(worst, (num - H.col(j)).cwiseAbs().maxCoeff());
    }
    REQUIRE(worst < 1e-6);
  }
}

TEST_CASE("residual Jacobian matches numerical differentiation at a large residual", "[fusion]") {
  const Vector3d p_i_c(0.006, 0.04, 0.07);
  const NominalState x = random_state(11);
  // The measurement of a state far from x: residual rotation ~0.5 rad.
  VectorEd off = VectorEd::Zero();
  off.segment<3>(ErrorIndex::theta) = Vector3d(0.3, -0.2, 0.35);
  off.segment<3>(ErrorIndex::p) = Vector3d(0.2, 0.1, -0.1);
  Vector3d zp;
  Quaterniond zq;
  fusion::measure_pose(fusion::boxplus(x, off), &zp, &zq);
  fusion::Matrix6xEd H;
  const fusion::Vector6d r0 = fusion::pose_residual(x, zp, zq, &H);
  REQUIRE(r0.tail<3>().norm() > 0.3);
  const double h = 1e-6;
  for (int j = 0; j < fusion::kErrorDim; ++j) {
    const fusion::Vector6d rp = fusion::pose_residual(fusion::boxplus(x, VectorEd::Unit(j) * h), zp, zq, nullptr);
    const fusion::Vector6d rm = fusion::pose_residual(fusion::boxplus(x, -VectorEd::Unit(j) * h), zp, zq, nullptr);
    REQUIRE((-(rp - rm) / (2 * h) - H.col(j)).cwiseAbs().maxCoeff() < 1e-6);
  }
}

TEST_CASE("IMU step: mean matches a fine integration and F matches numerical differentiation", "[fusion]") {
  const Vector3d g(0, 0, -9.81);
  fusion::ImuNoiseParams noise;
  NominalState x = random_state(7);
  const Vector3d acc(0.8, -0.5, 9.7), gyro(1.2, -0.7, 2.0);
  const double dt = 1.0 / 400.0;
  fusion::Matrix15d F, Qd;
  const NominalState y = fusion::imu_step(x, acc, gyro, dt, g, noise, &F, &Qd);

  // Independent reference: 4000 midpoint substeps of p' = v, v' = R a + g, R' = R [w]x.
  {
    const int n = 4000;
    const double h = dt / n;
    Vector3d p = x.p_w_i, v = x.v_w_i;
    Matrix3d R = x.q_w_i.toRotationMatrix();
    const Vector3d a = acc - x.b_a, w = gyro - x.b_g;
    for (int i = 0; i < n; ++i) {
      const Matrix3d Rmid = R * Eigen::AngleAxisd(0.5 * h * w.norm(), w.normalized()).toRotationMatrix();
      const Vector3d vmid = v + 0.5 * h * (R * a + g);
      p += h * vmid;
      v += h * (Rmid * a + g);
      R = R * Eigen::AngleAxisd(h * w.norm(), w.normalized()).toRotationMatrix();
    }
    REQUIRE((p - y.p_w_i).norm() < 1e-12);
    REQUIRE((v - y.v_w_i).norm() < 1e-10);
    REQUIRE(fusion::log_so3(Quaterniond(R).conjugate() * y.q_w_i).norm() < 1e-10);
  }

  // F column by column from perturbed initial states.
  const double h = 1e-6;
  double worst = 0, worst_bg = 0;
  for (int j = 0; j < fusion::kImuErrorDim; ++j) {
    const NominalState yp = fusion::imu_step(fusion::boxplus(x, VectorEd::Unit(j) * h), acc, gyro, dt, g, noise, nullptr, nullptr);
    const NominalState ym = fusion::imu_step(fusion::boxplus(x, -VectorEd::Unit(j) * h), acc, gyro, dt, g, noise, nullptr, nullptr);
    const VectorEd num = (fusion::boxminus(yp, y) - fusion::boxminus(ym, y)) / (2 * h);
    const double err = (num.head<15>() - F.col(j)).cwiseAbs().maxCoeff();
    if (j >= ErrorIndex::b_g && j < ErrorIndex::b_g + 3) worst_bg = std::max(worst_bg, err);
    else worst = std::max(worst, err);
    REQUIRE(num.tail<10>().norm() < 1e-12);  // vision states untouched
  }
  REQUIRE(worst < 1e-8);
  // The bias-to-(p, v) blocks are first order in |w dt| (about 6e-3 here):
  // error ~ |w dt| |a| dt^2 / 6 ~ 6e-8.
  REQUIRE(worst_bg < 2e-7);
  // Qd: symmetric positive semi-definite, diagonal ~ density^2 dt.
  REQUIRE((Qd - Qd.transpose()).norm() < 1e-20);
  REQUIRE(Qd(ErrorIndex::v, ErrorIndex::v) == Approx(noise.acc_noise_density * noise.acc_noise_density * dt).epsilon(1e-3));
  REQUIRE(Qd(ErrorIndex::theta, ErrorIndex::theta) ==
          Approx(noise.gyro_noise_density * noise.gyro_noise_density * dt).epsilon(1e-3));
}

TEST_CASE("iterated update lowers the MAP cost below the one-shot EKF's", "[fusion]") {
  // A strongly nonlinear case: scale prior 40 % off, rotations of the vision frame uncertain.
  NominalState truth = random_state(21);
  truth.lambda = 0.5;
  MatrixEd P = default_P();
  P(ErrorIndex::lambda, ErrorIndex::lambda) = 0.25 * 0.25;
  for (int k = 0; k < 3; ++k) P(ErrorIndex::theta_wv + k, ErrorIndex::theta_wv + k) = 0.3 * 0.3;
  VectorEd off = VectorEd::Zero();
  off(ErrorIndex::lambda) = 0.2;
  off.segment<3>(ErrorIndex::theta_wv) = Vector3d(0.25, -0.2, 0.3);
  const NominalState prior = fusion::boxplus(truth, off);
  const Vector3d p_i_c(0.006, 0.04, 0.07);
  Vector3d zp;
  Quaterniond zq;
  fusion::measure_pose(truth, &zp, &zq);
  const Matrix6d R = pose_R(1e-3, 1e-3);

  auto cost = [&](const NominalState& x) {
    const VectorEd d = fusion::boxminus(x, prior);
    const fusion::Vector6d r = fusion::pose_residual(x, zp, zq, nullptr);
    return d.dot(P.ldlt().solve(d)) + r.dot(R.ldlt().solve(r));
  };
  auto run = [&](int iterations, fusion::UpdateInfo* info) {
    fusion::EkfOptions o;
    o.max_iterations = iterations;
    o.gate_chi2 = 0;  // the prior is far off on purpose
    fusion::Ekf f(o);
    REQUIRE(f.initialize(prior, P) == fusion::InitStatus::Ok);
    REQUIRE(f.update_pose(prior.t_ns, zp, zq, R) == fusion::UpdateStatus::Applied);
    *info = f.last_update();
    return f.state();
  };
  fusion::UpdateInfo i1, i10;
  const NominalState ekf = run(1, &i1);
  const NominalState iekf = run(10, &i10);
  REQUIRE(i1.iterations == 1);
  REQUIRE(i10.iterations > 2);
  REQUIRE(i10.last_step_norm < 1e-6);
  REQUIRE(cost(iekf) < cost(ekf));
  // The converged iterate fits the measurement to its noise level, the EKF's does not.
  const fusion::Vector6d r_iekf = fusion::pose_residual(iekf, zp, zq, nullptr);
  const fusion::Vector6d r_ekf = fusion::pose_residual(ekf, zp, zq, nullptr);
  REQUIRE(r_iekf.norm() < 0.2 * r_ekf.norm());
  REQUIRE(r_iekf.norm() < 1e-2);
}

// Over minutes BIT-VO's scale drifts by orders of magnitude, and lambda
// with it (1e-7 on the long run of docs/reliability.md). The covariance tests
// must not read a small vision unit as a singular matrix: the same metric
// problem with lambda 1e-8 initialises, updates and moves p_w_i as with 1.
TEST_CASE("a tiny vision unit: the same update as a unit one", "[fusion]") {
  NominalState truth = random_state(31);
  Vector3d p_after[2];
  double moved = 0;
  int k = 0;
  for (const double lambda : {1.0, 1e-8}) {
    NominalState t = truth;
    t.lambda = lambda;
    MatrixEd P = default_P();
    P.row(ErrorIndex::lambda) *= lambda;
    P.col(ErrorIndex::lambda) *= lambda;
    VectorEd off = VectorEd::Zero();
    off.segment<3>(ErrorIndex::p) = Vector3d(0.01, -0.02, 0.015);
    const NominalState prior = fusion::boxplus(t, off);
    Vector3d zp;
    Quaterniond zq;
    fusion::measure_pose(t, &zp, &zq);
    Matrix6d R = pose_R(1e-3 * lambda, 1e-3);
    fusion::Ekf f;
    INFO("lambda " << lambda);
    REQUIRE(f.initialize(prior, P) == fusion::InitStatus::Ok);
    REQUIRE(f.update_pose(prior.t_ns, zp, zq, R) == fusion::UpdateStatus::Applied);
    REQUIRE(f.state().p_w_i.allFinite());
    p_after[k++] = f.state().p_w_i;
    moved = (f.state().p_w_i - prior.p_w_i).norm();
  }
  INFO("p_w_i after: " << p_after[0].transpose() << " and " << p_after[1].transpose());
  INFO("the update moved p_w_i by " << moved << " m");
  REQUIRE(moved > 1e-4);
  REQUIRE((p_after[1] - p_after[0]).norm() < 1e-6);
}

TEST_CASE("bad input yields statuses and leaves the state finite", "[fusion]") {
  fusion::Ekf f;
  const NominalState x = random_state(5);
  const Matrix6d R = pose_R(1e-3, 1e-3);
  Vector3d zp;
  Quaterniond zq;
  fusion::measure_pose(x, &zp, &zq);

  REQUIRE(f.propagate(fusion::ImuSample{}) == fusion::PredictStatus::NotInitialized);
  REQUIRE(f.update_pose(0, zp, zq, R) == fusion::UpdateStatus::NotInitialized);

  MatrixEd badP = default_P();
  badP(3, 3) = -1;
  REQUIRE(f.initialize(x, badP) == fusion::InitStatus::InvalidCovariance);
  NominalState bad = x;
  bad.lambda = 0;
  REQUIRE(f.initialize(bad, default_P()) == fusion::InitStatus::InvalidScale);
  bad = x;
  bad.v_w_i.x() = std::nan("");
  REQUIRE(f.initialize(bad, default_P()) == fusion::InitStatus::NonFiniteState);
  REQUIRE_FALSE(f.initialized());
  REQUIRE(f.initialize(x, default_P()) == fusion::InitStatus::Ok);

  fusion::ImuSample s{x.t_ns, Vector3d(0, 0, 9.81), Vector3d(0.1, 0, 0)};
  REQUIRE(f.propagate(s) == fusion::PredictStatus::Ok);
  s.t_ns += 2500000;
  REQUIRE(f.propagate(s) == fusion::PredictStatus::Ok);
  const NominalState before = f.state();
  const MatrixEd P_before = f.covariance();

  fusion::ImuSample nan_s = s;
  nan_s.t_ns += 2500000;
  nan_s.gyro.y() = std::numeric_limits<double>::quiet_NaN();
  REQUIRE(f.propagate(nan_s) == fusion::PredictStatus::NonFinite);
  nan_s.gyro.y() = 0;
  nan_s.acc.z() = std::numeric_limits<double>::infinity();
  REQUIRE(f.propagate(nan_s) == fusion::PredictStatus::NonFinite);
  REQUIRE(f.propagate(s) == fusion::PredictStatus::OutOfOrder);  // duplicate stamp

  // R: not positive definite, not symmetric, NaN, zero.
  Matrix6d Rn = R;
  Rn(2, 2) = -1e-6;
  REQUIRE(f.update_pose(s.t_ns, zp, zq, Rn) == fusion::UpdateStatus::InvalidCovariance);
  Rn = R;
  Rn(0, 1) = 1e-4;
  REQUIRE(f.update_pose(s.t_ns, zp, zq, Rn) == fusion::UpdateStatus::InvalidCovariance);
  Rn = R;
  Rn(5, 5) = std::nan("");
  REQUIRE(f.update_pose(s.t_ns, zp, zq, Rn) == fusion::UpdateStatus::InvalidCovariance);
  REQUIRE(f.update_pose(s.t_ns, zp, zq, Matrix6d::Zero()) == fusion::UpdateStatus::InvalidCovariance);
  // z: NaN position, zero quaternion.
  REQUIRE(f.update_pose(s.t_ns, Vector3d(std::nan(""), 0, 0), zq, R) == fusion::UpdateStatus::InvalidMeasurement);
  REQUIRE(f.update_pose(s.t_ns, zp, Quaterniond(0, 0, 0, 0), R) == fusion::UpdateStatus::InvalidMeasurement);
  // Times: beyond the extrapolation limit, before the buffer.
  REQUIRE(f.update_pose(s.t_ns + 20000000, zp, zq, R) == fusion::UpdateStatus::TooNew);
  REQUIRE(f.update_pose(x.t_ns - 1, zp, zq, R) == fusion::UpdateStatus::TooOld);
  // A gross outlier (1 m off in vision units) is gated.
  REQUIRE(f.update_pose(s.t_ns, zp + Vector3d(1.0, 0, 0), zq, R) == fusion::UpdateStatus::Outlier);
  REQUIRE(f.last_update().mahalanobis_sq > f.options().gate_chi2);
  // None of the above changed anything.
  REQUIRE(fusion::boxminus(f.state(), before).norm() == 0.0);
  REQUIRE((f.covariance() - P_before).norm() == 0.0);
  REQUIRE(f.state().t_ns == before.t_ns);
  // A good pose still passes afterwards.
  REQUIRE(f.update_pose(s.t_ns, zp, zq, R) == fusion::UpdateStatus::Applied);
  REQUIRE(f.last_update().mahalanobis_sq < f.options().gate_chi2);
  REQUIRE(fusion::boxminus(f.state(), before).allFinite());
  REQUIRE(f.covariance().allFinite());
}

TEST_CASE("options validate name the field", "[fusion]") {
  fusion::EkfOptions o;
  REQUIRE_NOTHROW(o.validate());
  o.max_iterations = 0;
  REQUIRE_THROWS_WITH(o.validate(), Catch::Contains("max_iterations"));
  o = {};
  o.imu.gyro_noise_density = -1;
  REQUIRE_THROWS_WITH(o.validate(), Catch::Contains("gyro_noise_density"));
  o = {};
  o.p_i_c_random_walk = std::nan("");
  REQUIRE_THROWS_WITH(o.validate(), Catch::Contains("p_i_c_random_walk"));
  o = {};
  o.buffer_s = -1;
  REQUIRE_THROWS_AS(fusion::Ekf(o), std::invalid_argument);
}

TEST_CASE("attitude from gravity recovers roll and pitch while still", "[fusion]") {
  std::mt19937_64 rng(9);
  std::normal_distribution<double> n01;
  const Vector3d g(0, 0, -9.81);
  const Quaterniond q_true = fusion::exp_so3(Vector3d(0.3, -0.4, 1.2));
  const Vector3d b_a_true(0.04, -0.03, 0.05);  // m/s^2, body frame
  std::vector<fusion::ImuSample> still;
  for (int k = 0; k < 400; ++k) {
    fusion::ImuSample s;
    s.t_ns = k * 2500000LL;
    s.acc = q_true.conjugate() * (-g) + b_a_true + 0.02 * Vector3d(n01(rng), n01(rng), n01(rng));
    s.gyro = Vector3d(0.002, -0.001, 0.003) + 1e-3 * Vector3d(n01(rng), n01(rng), n01(rng));
    still.push_back(s);
  }
  const fusion::GravityAlignment a = fusion::attitude_from_gravity(still, g);
  REQUIRE(a.status == fusion::AlignStatus::Ok);
  // Roll/pitch: the body's up direction agrees; yaw is free.
  const Vector3d up_true = q_true.conjugate() * Vector3d::UnitZ();
  const Vector3d up_est = a.q_w_i.conjugate() * Vector3d::UnitZ();
  // The bias across gravity tilts the estimate by about |b_a across| / |g| (5 mrad here).
  const Vector3d u_true = q_true.conjugate() * (-g).normalized();  // body frame, along the true specific force
  const double across = (b_a_true - b_a_true.dot(u_true) * u_true).norm();
  REQUIRE(std::acos(std::min(1.0, up_true.dot(up_est))) < across / 9.81 + 3e-3);
  REQUIRE(std::acos(std::min(1.0, up_true.dot(up_est))) > across / 9.81 - 3e-3);
  REQUIRE((a.b_g - Vector3d(0.002, -0.001, 0.003)).norm() < 3e-4);
  // The bias along gravity is recovered (noise 0.02 / sqrt(400) = 1e-3 per axis);
  // across it none is claimed.
  const Vector3d u_est = a.q_w_i.conjugate() * (-g).normalized();
  REQUIRE(a.b_a.dot(u_est) == Approx(b_a_true.dot(u_true)).margin(4e-3));
  REQUIRE((a.b_a - a.b_a.dot(u_est) * u_est).norm() < 1e-12);

  std::vector<fusion::ImuSample> moving = still;
  for (size_t k = 0; k < moving.size(); ++k) moving[k].acc += Vector3d(2.0 * std::sin(0.05 * k), 0, 1.0);
  REQUIRE(fusion::attitude_from_gravity(moving, g).status == fusion::AlignStatus::NotStill);
  REQUIRE(fusion::attitude_from_gravity({}, g).status == fusion::AlignStatus::NoSamples);
  moving[3].gyro.x() = std::nan("");
  REQUIRE(fusion::attitude_from_gravity(moving, g).status == fusion::AlignStatus::NonFinite);
}

// A record at 400 Hz, still for rest_s (at the datasheet noise times
// noise_gain), then a specific-force ramp of peak a_peak along body x and a
// rate ramp of peak w_peak about body z, each a smootherstep over 0.6 s as
// the simulator's starts.
static std::vector<fusion::ImuSample> onset_record(double rest_s, double a_peak, double w_peak, double noise_gain,
                                                   uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  const fusion::ImuNoiseParams noise;
  const double dt = 1.0 / 400.0;
  std::vector<fusion::ImuSample> out;
  for (int k = 0; k < 1200; ++k) {
    const double t = k * dt;
    const double x = std::clamp((t - rest_s) / 0.6, 0.0, 1.0);
    const double ramp = 30 * x * x * (1 - x) * (1 - x);  // smootherstep's slope, 1.875 at its peak
    fusion::ImuSample s;
    s.t_ns = k * 2500000LL;
    s.acc = Vector3d(0.1, -0.2, 9.81) + Vector3d(a_peak * ramp / 1.875, 0, 0);
    s.gyro = Vector3d(0.002, -0.001, w_peak * ramp / 1.875);
    for (int i = 0; i < 3; ++i) {
      s.acc[i] += noise_gain * noise.acc_noise_density / std::sqrt(dt) * n01(rng);
      s.gyro[i] += noise_gain * noise.gyro_noise_density / std::sqrt(dt) * n01(rng);
    }
    out.push_back(s);
  }
  return out;
}

// The first sample count from 0.3 s on at which motion_onset fires, as the
// pipeline calls it (once per new sample), and the onset index it returns.
static std::optional<std::pair<size_t, size_t>> first_onset(const std::vector<fusion::ImuSample>& rec) {
  for (size_t n = 121; n <= rec.size(); ++n) {
    const std::vector<fusion::ImuSample> head(rec.begin(), rec.begin() + static_cast<std::ptrdiff_t>(n));
    if (const std::optional<size_t> r = fusion::motion_onset(head, fusion::ImuNoiseParams{}, 0.05, 5.0))
      return std::make_pair(n, *r);
  }
  return std::nullopt;
}

TEST_CASE("motion onset: found within 60 ms of a smooth start, never while still", "[fusion]") {
  const double t_onset = 1.0;
  const auto sample_at = [](double t) { return static_cast<size_t>(std::lround(t * 400)); };
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    INFO("seed " << seed);
    // Still for the whole 3 s (at the datasheet noise, and with 20x of it as a
    // vibrating platform): no onset in ~1,000 calls of 6 axes each.
    REQUIRE_FALSE(first_onset(onset_record(10.0, 0, 0, 1.0, seed)));
    REQUIRE_FALSE(first_onset(onset_record(10.0, 0, 0, 20.0, seed)));
    // A forward push of 1.5 m/s^2 peak, or a turn of 0.5 rad/s peak, alone.
    for (const auto& [a, w] : {std::pair{1.5, 0.0}, std::pair{0.0, 0.5}}) {
      INFO("a_peak " << a << ", w_peak " << w);
      const auto hit = first_onset(onset_record(t_onset, a, w, 1.0, seed));
      REQUIRE(hit);
      // Fired after the onset, within 60 ms of it, with the span that shows it.
      CHECK(hit->first > sample_at(t_onset));
      CHECK(hit->first <= sample_at(t_onset + 0.06));
      CHECK(hit->second == hit->first - 20);  // the 0.05 s span at 400 Hz
    }
    // Vibration raises the threshold (the spread is measured): 20x the noise
    // hides the gentle start for longer, but a 1.5 m/s^2 push still shows.
    const auto vib = first_onset(onset_record(t_onset, 1.5, 0, 20.0, seed));
    REQUIRE(vib);
    CHECK(vib->first > sample_at(t_onset + 0.06));
    CHECK(vib->first < sample_at(t_onset + 0.3));
  }
  // Too few samples on either side of the span (a push from 0.3 s).
  const std::vector<fusion::ImuSample> rec = onset_record(0.3, 1.5, 0, 1.0, 1);
  REQUIRE_FALSE(fusion::motion_onset({rec.begin(), rec.begin() + 3}, fusion::ImuNoiseParams{}, 0.05, 5.0));
  REQUIRE_FALSE(fusion::motion_onset({rec.begin(), rec.begin() + 21}, fusion::ImuNoiseParams{}, 0.05, 5.0));
  REQUIRE(fusion::motion_onset({rec.begin(), rec.begin() + 200}, fusion::ImuNoiseParams{}, 0.05, 5.0));
}

TEST_CASE("delayed and out-of-order poses give the in-order result", "[fusion]") {
  // A synthetic IMU stream (smooth rates) and poses at sample times.
  const NominalState x0 = random_state(31);
  std::vector<fusion::ImuSample> imu;
  for (int k = 0; k <= 400; ++k) {
    const double t = k / 400.0;
    fusion::ImuSample s;
    s.t_ns = x0.t_ns + k * 2500000LL;
    s.acc = x0.q_w_i.conjugate() * Vector3d(0, 0, 9.81) + Vector3d(0.5 * std::sin(3 * t), 0.3 * std::cos(2 * t), 0.2);
    s.gyro = Vector3d(0.4 * std::sin(2 * t), 0.3, -0.2 * std::cos(t));
    imu.push_back(s);
  }
  std::mt19937_64 rng(4);
  std::normal_distribution<double> n01;
  const Matrix6d R = pose_R(2e-3, 2e-3);
  struct Meas {
    size_t k;
    Vector3d p;
    Quaterniond q;
  };
  std::vector<Meas> meas;
  for (size_t k = 10; k < imu.size(); k += 10) {
    // Poses of the filter's own initial guess with noise: values only need to be plausible.
    Vector3d p;
    Quaterniond q;
    fusion::measure_pose(x0, &p, &q);
    meas.push_back({k, p + 0.003 * Vector3d(n01(rng), n01(rng), n01(rng)),
                    q * fusion::exp_so3(0.003 * Vector3d(n01(rng), n01(rng), n01(rng)))});
  }
  fusion::EkfOptions o;
  o.gate_chi2 = 0;
  double update_s = 0;
  int updates = 0, iterations = 0;
  auto in_order = [&]() {
    fusion::Ekf f(o);
    REQUIRE(f.initialize(x0, default_P()) == fusion::InitStatus::Ok);
    size_t m = 0;
    for (size_t k = 0; k < imu.size(); ++k) {
      REQUIRE(f.propagate(imu[k]) == fusion::PredictStatus::Ok);
      while (m < meas.size() && meas[m].k == k) {
        const auto t0 = std::chrono::steady_clock::now();
        const fusion::UpdateStatus st = f.update_pose(imu[k].t_ns, meas[m].p, meas[m].q, R);
        update_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        iterations += f.last_update().iterations;
        ++updates;
        REQUIRE(st == fusion::UpdateStatus::Applied);
        REQUIRE(f.last_update().replayed_imu == 0);
        ++m;
      }
    }
    return f;
  };
  // Each pose arrives 7 samples late; pairs swapped so that the later pose arrives first.
  auto delayed = [&]() {
    fusion::Ekf f(o);
    REQUIRE(f.initialize(x0, default_P()) == fusion::InitStatus::Ok);
    std::vector<size_t> order;
    for (size_t m = 0; m < meas.size(); ++m) order.push_back(m);
    for (size_t m = 0; m + 1 < order.size(); m += 2) std::swap(order[m], order[m + 1]);
    size_t next = 0;
    int replays = 0;
    for (size_t k = 0; k < imu.size(); ++k) {
      REQUIRE(f.propagate(imu[k]) == fusion::PredictStatus::Ok);
      while (next < order.size()) {
        // A queue: the swapped-in older pose waits behind the newer one.
        if (meas[order[next]].k + 7 > k && k + 1 < imu.size()) break;
        const Meas& mm = meas[order[next]];
        REQUIRE(f.update_pose(imu[mm.k].t_ns, mm.p, mm.q, R) == fusion::UpdateStatus::Applied);
        replays += f.last_update().replayed_poses;
        ++next;
      }
    }
    REQUIRE(next == order.size());
    REQUIRE(replays > 0);  // out-of-order poses did re-apply later ones
    return f;
  };
  in_order();  // warm-up of the timing below
  update_s = 0;
  updates = iterations = 0;
  const fusion::Ekf a = in_order();
  std::printf("[fusion] in-order iterated update (no replay): %.1f us, %.2f iterations on average\n",
              1e6 * update_s / updates, static_cast<double>(iterations) / updates);
  const fusion::Ekf b = delayed();
  REQUIRE(a.state().t_ns == b.state().t_ns);
  REQUIRE(fusion::boxminus(a.state(), b.state()).norm() < 1e-9);
  REQUIRE((a.covariance() - b.covariance()).norm() < 1e-12);
}

TEST_CASE("a pose ahead of the IMU is redone when the missing sample arrives; gaps are reported", "[fusion]") {
  const NominalState x0 = random_state(41);
  const Matrix6d R = pose_R(2e-3, 2e-3);
  Vector3d zp;
  Quaterniond zq;
  fusion::measure_pose(x0, &zp, &zq);
  auto sample = [&](int k) {
    return fusion::ImuSample{x0.t_ns + k * 2500000LL, x0.q_w_i.conjugate() * Vector3d(0.1, 0, 9.81) + Vector3d(0.01 * k, 0, 0),
                             Vector3d(0.2, -0.1, 0.05 * k)};
  };
  const int64_t t_pose = x0.t_ns + 2 * 2500000LL + 1000000;  // 1 ms after sample 2
  fusion::Ekf a, b;
  REQUIRE(a.initialize(x0, default_P()) == fusion::InitStatus::Ok);
  REQUIRE(b.initialize(x0, default_P()) == fusion::InitStatus::Ok);
  // a: samples 0, 1, 2 then the pose (1 ms ahead, held rates), then sample 3.
  for (int k = 0; k <= 2; ++k) REQUIRE(a.propagate(sample(k)) == fusion::PredictStatus::Ok);
  REQUIRE(a.update_pose(t_pose, zp, zq, R) == fusion::UpdateStatus::Applied);
  REQUIRE(a.state().t_ns == t_pose);
  REQUIRE(a.propagate(sample(3)) == fusion::PredictStatus::Ok);
  // b: samples 0, 1, then the pose (6 ms ahead of sample 1), then samples 2 (before the pose: replay) and 3.
  for (int k = 0; k <= 1; ++k) REQUIRE(b.propagate(sample(k)) == fusion::PredictStatus::Ok);
  REQUIRE(b.update_pose(t_pose, zp, zq, R) == fusion::UpdateStatus::Applied);
  REQUIRE(b.propagate(sample(2)) == fusion::PredictStatus::Ok);
  REQUIRE(b.state().t_ns == t_pose);
  REQUIRE(b.propagate(sample(3)) == fusion::PredictStatus::Ok);
  REQUIRE(fusion::boxminus(a.state(), b.state()).norm() < 1e-12);
  REQUIRE((a.covariance() - b.covariance()).norm() < 1e-15);
  // Both differ from the filter that never saw the pose.
  fusion::Ekf c;
  REQUIRE(c.initialize(x0, default_P()) == fusion::InitStatus::Ok);
  for (int k = 0; k <= 3; ++k) REQUIRE(c.propagate(sample(k)) == fusion::PredictStatus::Ok);
  REQUIRE(fusion::boxminus(a.state(), c.state()).norm() > 1e-6);
  // A 0.1 s hole in the IMU is integrated but reported.
  fusion::ImuSample late = sample(3);
  late.t_ns += 100000000;
  REQUIRE(c.propagate(late) == fusion::PredictStatus::Gap);
  REQUIRE(c.state().t_ns == late.t_ns);
  REQUIRE(c.covariance().allFinite());
}

TEST_CASE("the gate is bypassed after max_consecutive_outliers rejections", "[fusion]") {
  const NominalState x = random_state(51);
  const Matrix6d R = pose_R(1e-3, 1e-3);
  Vector3d zp;
  Quaterniond zq;
  fusion::EkfOptions o;
  o.max_consecutive_outliers = 3;
  fusion::Ekf f(o);
  fusion::measure_pose(x, &zp, &zq);
  REQUIRE(f.initialize(x, default_P()) == fusion::InitStatus::Ok);
  const Vector3d far = zp + Vector3d(0.5, 0, 0);
  for (int i = 0; i < 3; ++i) {
    REQUIRE(f.update_pose(x.t_ns, far, zq, R) == fusion::UpdateStatus::Outlier);
    REQUIRE_FALSE(f.last_update().gate_bypassed);
  }
  REQUIRE(f.update_pose(x.t_ns, far, zq, R) == fusion::UpdateStatus::Applied);
  REQUIRE(f.last_update().gate_bypassed);
  REQUIRE(f.last_update().mahalanobis_sq > o.gate_chi2);
  // The count restarts: the next gross outlier is gated again.
  REQUIRE(f.update_pose(x.t_ns, zp - Vector3d(2.0, 0, 0), zq, R) == fusion::UpdateStatus::Outlier);
  REQUIRE(f.state().p_w_i.allFinite());
}
