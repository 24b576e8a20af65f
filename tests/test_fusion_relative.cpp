// Relative measurement mode by stochastic cloning (fusion/relative.hpp):
// Jacobians against numerical differentiation on the manifold, cloning and
// cross-covariance propagation against an independent product of
// imu_step transitions, bad input, and a simulated run where relative VO
// poses keep the position drift far below IMU-only dead reckoning.
// [delayed]: relative poses and clones delivered late (through the buffer)
// against the in-order run, across absolute poses; rejected delayed poses
// leave everything untouched; the buffers stay bounded over 60 s.
#include <catch2/catch.hpp>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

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
#include "fusion/relative.hpp"
#include "fusion/so3.hpp"
#include "fusion_test_util.hpp"
#include "sim/imu.hpp"
#include "sim/suite.hpp"
#include "sim/trajectory.hpp"

namespace {

using Eigen::Matrix3d;
using Eigen::Quaterniond;
using Eigen::Vector3d;
using fusion::ErrorIndex;
using fusion::MatrixEd;
using fusion::Matrix6d;
using fusion::Matrix6xEd;
using fusion::NominalState;
using fusion::PoseClone;
using fusion::VectorEd;
using fusion::Vector6d;

using fusion_test::prior_P;
using fusion_test::random_q;
using fusion_test::random_state;

// h(x, c) as a 6-vector difference on the manifold: [dp; Log(h0^-1 h)].
Vector6d h_minus(const PoseClone& c, const NominalState& x, const PoseClone& c0, const NominalState& x0) {
  Vector3d p, p0;
  Quaterniond q, q0;
  fusion::measure_relative(c, x, &p, &q);
  fusion::measure_relative(c0, x0, &p0, &q0);
  Vector6d d;
  d << p - p0, fusion::log_so3(q0.conjugate() * q);
  return d;
}

}  // namespace

TEST_CASE("relative measurement Jacobians match numerical differentiation", "[fusion][relative]") {
  std::mt19937_64 rng(5);
  const Vector3d p_i_c(0.006, 0.04, 0.07);
  const double eps = 1e-6;
  for (int trial = 0; trial < 10; ++trial) {
    const NominalState x = random_state(rng);
    PoseClone c;
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    c.p_w_i = x.p_w_i + Vector3d(u(rng), u(rng), u(rng));
    c.q_w_i = x.q_w_i * random_q(rng, 1.0);
    Matrix6xEd Hx;
    Matrix6d Hc;
    fusion::relative_jacobian(c, x, &Hx, &Hc);
    Matrix6xEd Nx;
    Matrix6d Nc;
    for (int j = 0; j < fusion::kErrorDim; ++j) {
      VectorEd e = VectorEd::Zero();
      e(j) = eps;
      const Vector6d a = h_minus(c, fusion::boxplus(x, e), c, x);
      const Vector6d b = h_minus(c, fusion::boxplus(x, VectorEd(-e)), c, x);
      Nx.col(j) = (a - b) / (2 * eps);
    }
    for (int j = 0; j < 6; ++j) {
      Vector6d e = Vector6d::Zero();
      e(j) = eps;
      const Vector6d a = h_minus(fusion::boxplus(c, e), x, c, x);
      const Vector6d b = h_minus(fusion::boxplus(c, Vector6d(-e)), x, c, x);
      Nc.col(j) = (a - b) / (2 * eps);
    }
    REQUIRE((Hx - Nx).cwiseAbs().maxCoeff() < 1e-6);
    REQUIRE((Hc - Nc).cwiseAbs().maxCoeff() < 1e-6);
    // The vision frame's pose cancels in a relative measurement.
    REQUIRE(Hx.middleCols<6>(ErrorIndex::p_wv).cwiseAbs().maxCoeff() == 0.0);
    REQUIRE(Hx.middleCols<3>(ErrorIndex::p).cwiseAbs().maxCoeff() > 0.1);

    // Residual Jacobian -dr/de at a large residual (0.5 rad, 0.3 units off).
    const Vector3d zp = [&] {
      Vector3d p;
      fusion::measure_relative(c, x, &p, nullptr);
      return Vector3d(p + Vector3d(0.3, -0.2, 0.1));
    }();
    Quaterniond zq;
    fusion::measure_relative(c, x, nullptr, &zq);
    zq = zq * fusion::exp_so3(Vector3d(0.3, -0.3, 0.25));
    Matrix6xEd Rx;
    Matrix6d Rc;
    fusion::relative_residual(c, x, zp, zq, &Rx, &Rc);
    for (int j = 0; j < fusion::kErrorDim; ++j) {
      VectorEd e = VectorEd::Zero();
      e(j) = eps;
      const Vector6d a = fusion::relative_residual(c, fusion::boxplus(x, e), zp, zq, nullptr, nullptr);
      const Vector6d b = fusion::relative_residual(c, fusion::boxplus(x, VectorEd(-e)), zp, zq, nullptr, nullptr);
      REQUIRE((Rx.col(j) + (a - b) / (2 * eps)).cwiseAbs().maxCoeff() < 1e-6);
    }
    for (int j = 0; j < 6; ++j) {
      Vector6d e = Vector6d::Zero();
      e(j) = eps;
      const Vector6d a = fusion::relative_residual(fusion::boxplus(c, e), x, zp, zq, nullptr, nullptr);
      const Vector6d b = fusion::relative_residual(fusion::boxplus(c, Vector6d(-e)), x, zp, zq, nullptr, nullptr);
      REQUIRE((Rc.col(j) + (a - b) / (2 * eps)).cwiseAbs().maxCoeff() < 1e-6);
    }
  }
}

TEST_CASE("cloning copies the pose covariance and the cross-covariance follows F", "[fusion][relative]") {
  std::mt19937_64 rng(9);
  NominalState x0 = random_state(rng);
  x0.t_ns = 0;
  // A full (correlated) prior, so the copied blocks are not trivially
  // diagonal; p_i_c estimated, so its rows are part of it.
  MatrixEd A = MatrixEd::Random() * 0.02;
  const MatrixEd P0 = prior_P() + A * A.transpose();
  fusion::EkfOptions eo;
  eo.estimate_p_i_c = true;
  fusion::Ekf f(eo);
  REQUIRE(f.initialize(x0, P0) == fusion::InitStatus::Ok);
  const Vector3d acc(0.3, -0.2, 9.9), gyro(0.2, -0.1, 0.3);
  REQUIRE(f.propagate(fusion::ImuSample{0, acc, gyro}) == fusion::PredictStatus::Ok);
  REQUIRE(f.clone_pose());
  REQUIRE(f.has_clone());
  const int idx[6] = {0, 1, 2, 6, 7, 8};
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) REQUIRE(f.clone_covariance()(i, j) == P0(idx[i], idx[j]));
    for (int j = 0; j < fusion::kErrorDim; ++j) REQUIRE(f.clone_cross_covariance()(j, i) == P0(j, idx[i]));
  }
  // Independent product of the transitions of the same constant-rate steps.
  NominalState y = f.state();
  Eigen::Matrix<double, 15, 15> Phi = Eigen::Matrix<double, 15, 15>::Identity();
  const double dt = 0.0025;
  for (int k = 1; k <= 40; ++k) {
    fusion::Matrix15d F;
    const int64_t t = static_cast<int64_t>(k) * 2500000;
    REQUIRE(f.propagate(fusion::ImuSample{t, acc, gyro}) == fusion::PredictStatus::Ok);
    y = fusion::imu_step(y, acc, gyro, dt, f.options().gravity_w, f.options().imu, &F, nullptr);
    Phi = F * Phi;
  }
  fusion::MatrixEx6d expect;
  for (int i = 0; i < 6; ++i) expect.col(i) = P0.col(idx[i]);
  expect.topRows<15>() = (Phi * expect.topRows<15>()).eval();
  REQUIRE((f.clone_cross_covariance() - expect).cwiseAbs().maxCoeff() < 1e-12);
  REQUIRE(f.clone().p_w_i == x0.p_w_i);  // the clone stays fixed
  // The augmented covariance is a valid covariance.
  Eigen::MatrixXd Pa(fusion::kErrorDim + 6, fusion::kErrorDim + 6);
  Pa << f.covariance(), f.clone_cross_covariance(), f.clone_cross_covariance().transpose(), f.clone_covariance();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Pa);
  REQUIRE(es.eigenvalues().minCoeff() > 0.0);
}

TEST_CASE("relative updates: bad input yields statuses, the state is untouched", "[fusion][relative]") {
  std::mt19937_64 rng(3);
  const NominalState x0 = random_state(rng);
  fusion::Ekf f;
  Matrix6d R = Matrix6d::Identity() * 1e-4;
  REQUIRE(f.update_relative(Vector3d::Zero(), Quaterniond::Identity(), R) == fusion::UpdateStatus::NotInitialized);
  REQUIRE_FALSE(f.clone_pose());
  REQUIRE(f.initialize(x0, prior_P()) == fusion::InitStatus::Ok);
  REQUIRE(f.update_relative(Vector3d::Zero(), Quaterniond::Identity(), R) == fusion::UpdateStatus::NoClone);
  REQUIRE(std::string(fusion::to_string(fusion::UpdateStatus::NoClone)) == "no clone");
  REQUIRE(f.clone_pose());
  Matrix6d Rbad = R;
  Rbad(2, 2) = -1e-4;  // not positive definite
  REQUIRE(f.update_relative(Vector3d::Zero(), Quaterniond::Identity(), Rbad) == fusion::UpdateStatus::InvalidCovariance);
  Rbad = R;
  Rbad(0, 1) = 1e-3;  // not symmetric
  REQUIRE(f.update_relative(Vector3d::Zero(), Quaterniond::Identity(), Rbad) == fusion::UpdateStatus::InvalidCovariance);
  Rbad = R;
  Rbad(4, 4) = std::nan("");
  REQUIRE(f.update_relative(Vector3d::Zero(), Quaterniond::Identity(), Rbad) == fusion::UpdateStatus::InvalidCovariance);
  REQUIRE(f.update_relative(Vector3d(std::nan(""), 0, 0), Quaterniond::Identity(), R) ==
          fusion::UpdateStatus::InvalidMeasurement);
  REQUIRE(f.update_relative(Vector3d::Zero(), Quaterniond(0, 0, 0, 0), R) == fusion::UpdateStatus::InvalidMeasurement);
  // A 2 rad relative rotation against a zero-motion prediction is gated.
  REQUIRE(f.update_relative(Vector3d::Zero(), fusion::exp_so3(Vector3d(2.0, 0, 0)), R) == fusion::UpdateStatus::Outlier);
  REQUIRE(f.has_clone());
  REQUIRE(fusion::boxminus(f.state(), x0).norm() < 1e-12);
  MatrixEd P_held = prior_P();  // p_i_c held: initialize zeroed its block
  P_held.block<3, 3>(ErrorIndex::p_ic, ErrorIndex::p_ic).setZero();
  REQUIRE(f.covariance() == P_held);
  // A consistent one is applied, shrinks nothing it cannot see (p_w_v) and reclones.
  REQUIRE(f.update_relative(Vector3d::Zero(), Quaterniond::Identity(), R) == fusion::UpdateStatus::Applied);
  REQUIRE(f.has_clone());
  REQUIRE(f.state().p_w_i.allFinite());
  REQUIRE(f.covariance()(ErrorIndex::p_wv, ErrorIndex::p_wv) == Approx(prior_P()(ErrorIndex::p_wv, ErrorIndex::p_wv)));
  REQUIRE(f.update_relative(Vector3d::Zero(), Quaterniond::Identity(), R, false) == fusion::UpdateStatus::Applied);
  REQUIRE_FALSE(f.has_clone());
}

namespace {

struct SimRun {
  double final_pos_err = 0;   // m
  double final_scale_err = 0; // relative
  bool finite = true;
  double nees = 0, nees_scale = 0;  // of [dp dv dtheta dlambda] (10 dof) and of dlambda, at the end
  int applied = 0, gated = 0;
};

// One run on sim::Trajectory: the filter starts from the truth perturbed
// by the prior, IMU with noise and biases; relative VO poses at vo_rate
// (0: IMU only) from the noise-free path with known lambda, plus noise.
// The prior is prior_var_scale * prior_P() (gauge anchored).
SimRun sim_run(uint64_t seed, double vo_rate, double prior_var_scale) {
  const auto path = std::make_shared<sim::Trajectory>(sim::TrajectoryParams{});
  const double T = 6.0, lambda = 0.5;
  const Vector3d p_i_c(0.006, 0.04, 0.07);
  const Quaterniond q_w_v = fusion::exp_so3(Vector3d(0.1, -0.05, 0.7));
  Matrix6d Rvo = Matrix6d::Zero();
  Rvo.diagonal() << Vector3d::Constant(1.5e-3 * 1.5e-3), Vector3d::Constant(3e-3 * 3e-3);
  const Matrix6d Lvo = Rvo.llt().matrixL();
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  auto gauss = [&](int n) {
    Eigen::VectorXd v(n);
    for (int i = 0; i < n; ++i) v(i) = n01(rng);
    return v;
  };
  sim::ImuOptions io;
  io.seed = seed + 11;
  io.bias_gyro0 = 0.003 * gauss(3);
  io.bias_acc0 = 0.05 * gauss(3);
  const std::vector<sim::ImuSample> imu = sim::simulate_imu(*path, 0.0, T, io);
  auto truth = [&](const sim::ImuSample& s) { return fusion_test::true_state(*path, s, lambda, q_w_v); };
  fusion::EkfOptions opt;
  NominalState ref;
  ref.q_w_v = q_w_v;
  const MatrixEd P0 = fusion::anchor_gauge(ref, prior_var_scale * prior_P(), opt.gravity_w, 1e-6);
  const MatrixEd L0 = P0.llt().matrixL();
  fusion::Ekf f(opt);
  REQUIRE(f.initialize(fusion::boxplus(truth(imu[0]), fusion_test::fixed_p_i_c_draw(L0, gauss(ErrorIndex::p_ic))), P0) == fusion::InitStatus::Ok);

  SimRun out;
  const int every = vo_rate > 0 ? static_cast<int>(std::lround(io.rate_hz / vo_rate)) : 0;
  Vector3d p_wc_k = Vector3d::Zero();
  Quaterniond q_wc_k = Quaterniond::Identity();
  for (size_t k = 0; k < imu.size(); ++k) {
    const fusion::PredictStatus ps = f.propagate(fusion_test::to_fusion(imu[k]));
    REQUIRE(ps == fusion::PredictStatus::Ok);
    if (every == 0 || k % static_cast<size_t>(every) != 0) continue;
    const sim::State st = path->at(imu[k].t);
    const Vector3d p_wc = st.p_w_b + st.q_w_b * p_i_c;  // q_i_c = identity
    const Quaterniond q_wc = st.q_w_b;
    if (f.has_clone()) {
      // z = T_v_c(k)^-1 T_v_c(k+m): q_w_v cancels, the translation is scaled by lambda.
      const Vector6d n = Lvo * gauss(6);
      const Vector3d zp = lambda * (q_wc_k.conjugate() * (p_wc - p_wc_k)) + n.head<3>();
      const Quaterniond zq = q_wc_k.conjugate() * q_wc * fusion::exp_so3(n.tail<3>());
      const fusion::UpdateStatus us = f.update_relative(zp, zq, Rvo);
      if (us == fusion::UpdateStatus::Applied) ++out.applied;
      else {
        REQUIRE(us == fusion::UpdateStatus::Outlier);
        ++out.gated;
      }
      REQUIRE(f.has_clone());  // recloned (or still the old one if gated)
      if (us != fusion::UpdateStatus::Applied) continue;  // keep the old reference
    } else {
      REQUIRE(f.clone_pose());
    }
    p_wc_k = p_wc;
    q_wc_k = q_wc;
  }
  const NominalState xt = truth(imu.back());
  out.final_pos_err = (f.state().p_w_i - xt.p_w_i).norm();
  out.final_scale_err = std::abs(f.state().lambda / lambda - 1.0);
  {
    const VectorEd e = fusion::boxminus(xt, f.state());
    Eigen::Matrix<double, 10, 1> es;
    es << e.head<9>(), e(15);
    Eigen::Matrix<double, 10, 10> Ps;
    const int id[10] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 15};
    for (int i = 0; i < 10; ++i)
      for (int j = 0; j < 10; ++j) Ps(i, j) = f.covariance()(id[i], id[j]);
    out.nees = es.dot(Ps.ldlt().solve(es));
    out.nees_scale = e(15) * e(15) / f.covariance()(15, 15);
  }
  out.finite = fusion::boxminus(f.state(), xt).allFinite() && f.covariance().allFinite() &&
               f.clone_cross_covariance().allFinite();
  return out;
}

}  // namespace

namespace {

struct LeverRun {
  Vector3d p_i_c_err = Vector3d::Zero();   // m, final estimate - truth
  Eigen::Matrix3d P_ic = Eigen::Matrix3d::Zero();
  bool finite = true;
};

// 6 s of the circle (one turn and a fifth, so the lever arm swings), IMU
// with noise and biases, relative VO poses at 10 Hz made with the true
// camera-in-IMU translation; the filter starts on the truth except p_i_c,
// which starts at the calibration `p_cal`, estimated (prior sigma 5 cm) or
// held fixed.
LeverRun lever_run(uint64_t seed, const Vector3d& p_true, const Vector3d& p_cal, bool estimate) {
  const auto path = std::make_shared<sim::Trajectory>(sim::TrajectoryParams{});
  const double T = 6.0, lambda = 0.5;
  const Quaterniond q_w_v = fusion::exp_so3(Vector3d(0.1, -0.05, 0.7));
  Matrix6d Rvo = Matrix6d::Zero();
  Rvo.diagonal() << Vector3d::Constant(1.5e-3 * 1.5e-3), Vector3d::Constant(3e-3 * 3e-3);
  const Matrix6d Lvo = Rvo.llt().matrixL();
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  sim::ImuOptions io;
  io.seed = seed + 11;
  const std::vector<sim::ImuSample> imu = sim::simulate_imu(*path, 0.0, T, io);
  fusion::EkfOptions opt;
  opt.estimate_p_i_c = estimate;
  NominalState x0 = fusion_test::true_state(*path, imu[0], lambda, q_w_v);
  x0.p_i_c = p_cal;
  MatrixEd P0 = 0.01 * prior_P();
  P0.block<3, 3>(ErrorIndex::p_ic, ErrorIndex::p_ic) = 0.05 * 0.05 * Matrix3d::Identity();
  fusion::Ekf f(opt);
  REQUIRE(f.initialize(x0, fusion::anchor_gauge(x0, P0, opt.gravity_w, 1e-6)) == fusion::InitStatus::Ok);
  const int every = static_cast<int>(std::lround(io.rate_hz / 10.0));
  Vector3d p_wc_k = Vector3d::Zero();
  Quaterniond q_wc_k = Quaterniond::Identity();
  for (size_t k = 0; k < imu.size(); ++k) {
    REQUIRE(f.propagate(fusion_test::to_fusion(imu[k])) == fusion::PredictStatus::Ok);
    if (k % static_cast<size_t>(every) != 0) continue;
    const sim::State st = path->at(imu[k].t);
    const Vector3d p_wc = st.p_w_b + st.q_w_b * p_true;  // q_i_c = identity
    const Quaterniond q_wc = st.q_w_b;
    if (f.has_clone()) {
      Eigen::Matrix<double, 6, 1> g;
      for (int i = 0; i < 6; ++i) g(i) = n01(rng);
      const Vector6d n = Lvo * g;
      const Vector3d zp = lambda * (q_wc_k.conjugate() * (p_wc - p_wc_k)) + n.head<3>();
      const Quaterniond zq = q_wc_k.conjugate() * q_wc * fusion::exp_so3(n.tail<3>());
      if (f.update_relative(zp, zq, Rvo) != fusion::UpdateStatus::Applied) continue;
    } else {
      REQUIRE(f.clone_pose());
    }
    p_wc_k = p_wc;
    q_wc_k = q_wc;
  }
  LeverRun out;
  out.p_i_c_err = f.state().p_i_c - p_true;
  out.P_ic = f.covariance().block<3, 3>(ErrorIndex::p_ic, ErrorIndex::p_ic);
  out.finite = f.covariance().allFinite() && f.state().p_w_i.allFinite();
  return out;
}

}  // namespace

TEST_CASE("camera-in-IMU translation: estimated when asked, held exactly when not", "[fusion][relative]") {
  // The calibration is 4.2 cm off, along the IMU's x and z: the circle turns
  // about the IMU's y (the vertical), which moves the camera through x and z.
  const Vector3d p_true(0.006, 0.04, 0.07), p_cal = p_true + Vector3d(0.03, 0.0, -0.03);
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    const LeverRun est = lever_run(seed, p_true, p_cal, true);
    const LeverRun fixed = lever_run(seed, p_true, p_cal, false);
    INFO("seed " << seed << ": p_i_c error " << est.p_i_c_err.transpose() << " m (sigma "
                 << est.P_ic.diagonal().cwiseSqrt().transpose() << ")");
    REQUIRE(est.finite);
    REQUIRE(fixed.finite);
    // Held: the calibration is untouched and has no covariance.
    REQUIRE(fixed.p_i_c_err == p_cal - p_true);
    REQUIRE(fixed.P_ic.cwiseAbs().maxCoeff() == 0.0);
    // Estimated: the swung axes are learnt to a fraction of the offset, and
    // the error is within the filter's own uncertainty (3 dof, 99.9 %).
    CHECK(Eigen::Vector2d(est.p_i_c_err.x(), est.p_i_c_err.z()).norm() < 0.25 * (p_cal - p_true).norm());
    CHECK(est.p_i_c_err.dot(est.P_ic.ldlt().solve(est.p_i_c_err)) < 16.27);
    CHECK(est.P_ic(0, 0) < 0.1 * 0.05 * 0.05);
    CHECK(est.P_ic(2, 2) < 0.1 * 0.05 * 0.05);
    // The vertical (the IMU's y here) barely swings: it stays near its prior.
    CHECK(est.P_ic(1, 1) > 0.1 * 0.05 * 0.05);
  }
}

namespace {

// Chi-square quantile, Wilson-Hilferty approximation (good for dof >= 20).
double chi2_q(double dof, double z) {
  const double c = 2.0 / (9.0 * dof);
  const double b = 1.0 - c + z * std::sqrt(c);
  return dof * b * b * b;
}

}  // namespace

TEST_CASE("relative VO updates keep the position drift far below IMU-only", "[fusion][relative]") {
  // The full prior (20 % scale, 5 cm/s velocity, 0.05 m/s^2 accelerometer bias).
  const int runs = 5;
  double imu_only = 0, relative = 0, worst_rel = 0, worst_scale = 0;
  int applied = 0, gated = 0;
  for (int r = 0; r < runs; ++r) {
    const SimRun a = sim_run(100 + r, 0.0, 1.0);
    const SimRun b = sim_run(100 + r, 10.0, 1.0);
    REQUIRE(a.finite);
    REQUIRE(b.finite);
    imu_only += a.final_pos_err / runs;
    relative += b.final_pos_err / runs;
    worst_rel = std::max(worst_rel, b.final_pos_err);
    worst_scale = std::max(worst_scale, b.final_scale_err);
    applied += b.applied;
    gated += b.gated;
  }
  std::printf("[relative] %d runs x 6 s: mean final |p err| IMU-only %.3g m, relative 10 Hz %.3g m (worst %.3g), "
              "worst |scale err| %.2f %%, %d applied, %d gated\n",
              runs, imu_only, relative, worst_rel, 100 * worst_scale, applied, gated);
  REQUIRE(relative < 0.05 * imu_only);
  REQUIRE(worst_rel < 0.2);
  REQUIRE(gated <= applied / 50);
}

// With small initial errors (prior / 100 in variance) the linearisation
// holds and the filter is consistent; from the full prior it is
// overconfident in scale (docs/fusion.md).
TEST_CASE("relative-mode filter is consistent from a small prior", "[fusion][relative]") {
  const int runs = 20;
  double nees = 0, nees_scale = 0, worst_scale = 0;
  for (int r = 0; r < runs; ++r) {
    const SimRun b = sim_run(200 + r, 10.0, 0.01);
    REQUIRE(b.finite);
    nees += b.nees / runs;
    nees_scale += b.nees_scale / runs;
    worst_scale = std::max(worst_scale, b.final_scale_err);
  }
  // 99 % two-sided bounds of the Monte Carlo average NEES (N runs): chi2(dof N) / N.
  const double z = 2.575829;
  const double lo10 = chi2_q(10.0 * runs, -z) / runs, hi10 = chi2_q(10.0 * runs, z) / runs;
  const double lo1 = chi2_q(1.0 * runs, -z) / runs, hi1 = chi2_q(1.0 * runs, z) / runs;
  std::printf("[relative] small prior, %d runs x 6 s: ANEES [dp dv dtheta dlambda] %.2f [%.2f, %.2f], "
              "dlambda %.2f [%.2f, %.2f], worst |scale err| %.2f %%\n",
              runs, nees, lo10, hi10, nees_scale, lo1, hi1, 100 * worst_scale);
  REQUIRE(nees > lo10);
  REQUIRE(nees < hi10);
  REQUIRE(nees_scale > lo1);
  REQUIRE(nees_scale < hi1);
}

TEST_CASE("one relative update equals the textbook augmented EKF update; absolute poses see the clone",
          "[fusion][relative]") {
  std::mt19937_64 rng(21);
  NominalState x0 = random_state(rng);
  x0.t_ns = 0;
  fusion::EkfOptions opt;
  opt.max_iterations = 1;  // plain EKF: one linearisation, closed form below
  opt.gate_chi2 = 0;
  opt.estimate_p_i_c = true;  // its Jacobian columns take part
  fusion::Ekf f(opt);
  REQUIRE(f.initialize(x0, prior_P()) == fusion::InitStatus::Ok);
  const Vector3d acc(0.5, 0.2, 9.7), gyro(0.3, -0.2, 0.4);
  REQUIRE(f.propagate(fusion::ImuSample{0, acc, gyro}) == fusion::PredictStatus::Ok);
  REQUIRE(f.clone_pose());
  for (int k = 1; k <= 40; ++k)
    REQUIRE(f.propagate(fusion::ImuSample{static_cast<int64_t>(k) * 2500000, acc, gyro}) ==
            fusion::PredictStatus::Ok);
  const NominalState xb = f.state();
  const PoseClone cb = f.clone();
  Eigen::MatrixXd Pa(fusion::kErrorDim + 6, fusion::kErrorDim + 6);
  Pa << f.covariance(), f.clone_cross_covariance(), f.clone_cross_covariance().transpose(), f.clone_covariance();
  Vector3d zp;
  Quaterniond zq;
  fusion::measure_relative(cb, xb, &zp, &zq);
  zp += Vector3d(0.01, -0.02, 0.015);
  zq = zq * fusion::exp_so3(Vector3d(0.01, 0.02, -0.01));
  Matrix6d R = Matrix6d::Identity() * 1e-4;
  R(0, 4) = R(4, 0) = 2e-5;
  Matrix6xEd Hx;
  Matrix6d Hc;
  const Vector6d r = fusion::relative_residual(cb, xb, zp, zq, &Hx, &Hc);
  Eigen::MatrixXd H(6, fusion::kErrorDim + 6);
  H << Hx, Hc;
  const Eigen::MatrixXd S = H * Pa * H.transpose() + R;
  const Eigen::MatrixXd K = Pa * H.transpose() * S.inverse();
  const Eigen::VectorXd dx = K * r;
  const Eigen::MatrixXd IKH = Eigen::MatrixXd::Identity(fusion::kErrorDim + 6, fusion::kErrorDim + 6) - K * H;
  const Eigen::MatrixXd Pn = IKH * Pa * IKH.transpose() + K * R * K.transpose();
  REQUIRE(f.update_relative(zp, zq, R, false) == fusion::UpdateStatus::Applied);
  REQUIRE(f.last_update().mahalanobis_sq == Approx(r.dot(S.inverse() * r)).epsilon(1e-9));
  REQUIRE(fusion::boxminus(f.state(), fusion::boxplus(xb, VectorEd(dx.head<fusion::kErrorDim>()))).norm() < 1e-12);
  REQUIRE((f.covariance() - Pn.topLeftCorner(fusion::kErrorDim, fusion::kErrorDim)).cwiseAbs().maxCoeff() < 1e-12);
  REQUIRE_FALSE(f.has_clone());

  // An absolute pose with a clone held moves the (correlated) clone and shrinks its covariance.
  REQUIRE(f.clone_pose());
  for (int k = 41; k <= 60; ++k)
    REQUIRE(f.propagate(fusion::ImuSample{static_cast<int64_t>(k) * 2500000, acc, gyro}) ==
            fusion::PredictStatus::Ok);
  const PoseClone c1 = f.clone();
  const Matrix6d Pc1 = f.clone_covariance();
  Vector3d hp;
  Quaterniond hq;
  fusion::measure_pose(f.state(), &hp, &hq);
  REQUIRE(f.update_pose(f.state().t_ns, hp + Vector3d(0.05, 0, 0), hq, Matrix6d::Identity() * 1e-6) ==
          fusion::UpdateStatus::Applied);
  REQUIRE((f.clone().p_w_i - c1.p_w_i).norm() > 1e-4);
  REQUIRE(f.clone_covariance().trace() < Pc1.trace());
  REQUIRE(f.clone().t_ns == c1.t_ns);
  REQUIRE(c1.t_ns == 100000000);
  // Delayed absolute poses within the buffer (0.5 s), before the clone and after it: replayed (the one
  // before the clone re-takes it, moved by the pose), clone time kept; before the buffer: TooOld.
  Vector3d hp2;
  Quaterniond hq2;
  fusion::measure_pose(f.state(), &hp2, &hq2);
  REQUIRE(f.update_pose(-1, hp2, hq2, Matrix6d::Identity() * 1e-4) == fusion::UpdateStatus::TooOld);
  const PoseClone c2 = f.clone();
  REQUIRE(f.update_pose(90000000, hp2, hq2, Matrix6d::Identity() * 1e-2) == fusion::UpdateStatus::Applied);
  REQUIRE(f.last_update().replayed_imu > 0);
  // Re-applied: the relative update at 100 ms and the absolute pose at 150 ms (the clone is not a pose).
  REQUIRE(f.last_update().replayed_poses == 2);
  REQUIRE(f.clone().t_ns == c1.t_ns);
  REQUIRE((f.clone().p_w_i - c2.p_w_i).norm() > 1e-6);
  REQUIRE(f.update_pose(120000000, hp2, hq2, Matrix6d::Identity() * 1e-2) == fusion::UpdateStatus::Applied);
  REQUIRE(f.last_update().replayed_imu > 0);
  REQUIRE(f.has_clone());
  REQUIRE(f.clone().t_ns == c1.t_ns);
  REQUIRE(f.clone_cross_covariance().allFinite());
}

TEST_CASE("relative pose covariance equals the numerically differentiated composition", "[fusion][relative]") {
  std::mt19937_64 rng(41);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    const Vector3d p_a(u(rng), u(rng), u(rng)), p_b(u(rng), u(rng), u(rng));
    const Quaterniond q_a = random_q(rng, 3.0), q_b = random_q(rng, 3.0);
    Matrix6d A = Matrix6d::Random(), B = Matrix6d::Random();
    const Matrix6d S_a = A * A.transpose() + 0.1 * Matrix6d::Identity();
    const Matrix6d S_b = B * B.transpose() + 0.1 * Matrix6d::Identity();
    Vector3d p_z;
    Quaterniond q_z;
    Matrix6d S_z;
    fusion::relative_pose(p_a, q_a, S_a, p_b, q_b, S_b, &p_z, &q_z, &S_z);
    // Independent: z from the poses directly, and its Jacobians by central
    // differences of the perturbed composition on the manifold.
    REQUIRE((p_z - q_a.conjugate() * (p_b - p_a)).norm() < 1e-12);
    REQUIRE(q_z.angularDistance(q_a.conjugate() * q_b) < 1e-12);
    auto z_minus = [&](const Vector6d& e_a, const Vector6d& e_b) {
      const Vector3d pa = p_a + e_a.head<3>(), pb = p_b + e_b.head<3>();
      const Quaterniond qa = q_a * fusion::exp_so3(e_a.tail<3>()), qb = q_b * fusion::exp_so3(e_b.tail<3>());
      Vector6d d;
      d << qa.conjugate() * (pb - pa) - p_z, fusion::log_so3(q_z.conjugate() * (qa.conjugate() * qb));
      return d;
    };
    Matrix6d J_a, J_b;
    const double h = 1e-6;
    for (int k = 0; k < 6; ++k) {
      const Vector6d e = Vector6d::Unit(k) * h;
      J_a.col(k) = (z_minus(e, Vector6d::Zero()) - z_minus(-e, Vector6d::Zero())) / (2 * h);
      J_b.col(k) = (z_minus(Vector6d::Zero(), e) - z_minus(Vector6d::Zero(), -e)) / (2 * h);
    }
    const Matrix6d expect = J_a * S_a * J_a.transpose() + J_b * S_b * J_b.transpose();
    REQUIRE((S_z - expect).cwiseAbs().maxCoeff() < 1e-6 * expect.cwiseAbs().maxCoeff());
  }
}

TEST_CASE("relative pose: a scale error along the translation adds its sample covariance", "[fusion][relative]") {
  // Independent: z_p = (1 + s) p + e with s ~ N(0, sigma^2) and e ~ N(0, S_p)
  // drawn many times; the sample covariance of z_p must match S_z after
  // add_scale_noise, and the rotation rows and columns must be untouched.
  std::mt19937_64 rng(43);
  std::normal_distribution<double> n01(0.0, 1.0);
  const Vector3d p(0.3, -0.1, 0.05);
  Matrix6d A = Matrix6d::Random();
  const Matrix6d S = 1e-4 * (A * A.transpose() + 0.1 * Matrix6d::Identity());
  const double sigma = 0.05;
  Matrix6d S_z = S;
  fusion::add_scale_noise(p, sigma, &S_z);
  const Matrix3d L = S.topLeftCorner<3, 3>().llt().matrixL();
  const int n = 400000;
  Matrix3d C = Matrix3d::Zero();
  for (int i = 0; i < n; ++i) {
    const Vector3d d = sigma * n01(rng) * p + L * Vector3d(n01(rng), n01(rng), n01(rng));
    C += d * d.transpose();
  }
  C /= n;
  // Sampling error of a covariance entry: about sqrt(2 / n) of its scale, 0.2 %.
  const Matrix3d expect = S_z.topLeftCorner<3, 3>();
  INFO("sample\n" << C << "\nadd_scale_noise\n" << expect);
  REQUIRE((C - expect).cwiseAbs().maxCoeff() < 0.02 * expect.diagonal().maxCoeff());
  // The added part is rank one along p, and nothing else changes.
  REQUIRE((S_z - S).block<3, 3>(0, 3).cwiseAbs().maxCoeff() == 0.0);
  REQUIRE((S_z - S).block<3, 3>(3, 0).cwiseAbs().maxCoeff() == 0.0);
  REQUIRE((S_z - S).bottomRightCorner<3, 3>().cwiseAbs().maxCoeff() == 0.0);
  REQUIRE(((S_z - S).topLeftCorner<3, 3>() * p.unitOrthogonal()).norm() < 1e-15);
  REQUIRE(p.dot((S_z - S).topLeftCorner<3, 3>() * p) == Approx(sigma * sigma * p.squaredNorm() * p.squaredNorm()));
  // sigma 0 leaves the covariance as it was.
  Matrix6d S0 = S;
  fusion::add_scale_noise(p, 0.0, &S0);
  REQUIRE(S0 == S);
}

TEST_CASE("relative pose: the rotation-translation ambiguity adds the motions that keep the scene's image", "[fusion][relative]") {
  // Independent: for a small rotation eps about x or y of the second camera,
  // solve for the sideways translation t (t_z = 0) that keeps the image of
  // the scene point on the optical axis at depth d where it was (X_2 =
  // R^T (X - t) with x = y = 0), by Newton on the projection. The column
  // [t / eps; e] of each axis e, times sigma^2, is what S_z must gain.
  const double d = 0.8, sigma = 0.01, eps = 1e-6;
  const Vector3d X(0, 0, d);
  Matrix6d expect = Matrix6d::Zero();
  for (int axis = 0; axis < 2; ++axis) {
    const Vector3d e = Vector3d::Unit(axis);
    const Matrix3d Rt = fusion::exp_so3(eps * e).toRotationMatrix().transpose();
    Eigen::Vector2d t = Eigen::Vector2d::Zero();
    auto image = [&](const Eigen::Vector2d& tt) {
      const Vector3d Y = Rt * (X - Vector3d(tt.x(), tt.y(), 0));
      return Eigen::Vector2d(Y.x() / Y.z(), Y.y() / Y.z());
    };
    for (int it = 0; it < 5; ++it) {
      Eigen::Matrix2d J;
      const double h = 1e-7;
      for (int k = 0; k < 2; ++k) {
        Eigen::Vector2d dt = Eigen::Vector2d::Zero();
        dt(k) = h;
        J.col(k) = (image(t + dt) - image(t - dt)) / (2 * h);
      }
      t -= J.inverse() * image(t);
    }
    REQUIRE(image(t).norm() < 1e-12);
    Eigen::Matrix<double, 6, 1> g;
    g << t.x() / eps, t.y() / eps, 0, e;
    expect += sigma * sigma * g * g.transpose();
  }
  Matrix6d A = Matrix6d::Random();
  const Matrix6d S = 1e-8 * (A * A.transpose() + 0.1 * Matrix6d::Identity());
  Matrix6d S_z = S;
  fusion::add_ambiguity_noise(d, sigma, &S_z);
  INFO("added\n" << (S_z - S) << "\nexpected\n" << expect);
  REQUIRE(((S_z - S) - expect).cwiseAbs().maxCoeff() < 1e-6 * expect.cwiseAbs().maxCoeff());
  // A residual along the ambiguity (2 sigma of rotation about y with its
  // translation) was over 100 sigma off; now it is 2 sigma. A sideways translation
  // without the rotation is still far off: only the coupled direction opens.
  Eigen::Matrix<double, 6, 1> along, apart;
  along << -2 * sigma * d, 0, 0, 0, 2 * sigma, 0;
  apart << -2 * sigma * d, 0, 0, 0, 0, 0;
  REQUIRE(along.dot(S.llt().solve(along)) > 1e4);
  REQUIRE(along.dot(S_z.llt().solve(along)) == Approx(4.0).epsilon(0.01));
  REQUIRE(apart.dot(S_z.llt().solve(apart)) > 1e4);
  // Roll and the translation along z are untouched; sigma 0 changes nothing.
  REQUIRE((S_z - S).row(2).cwiseAbs().maxCoeff() == 0.0);
  REQUIRE((S_z - S).row(5).cwiseAbs().maxCoeff() == 0.0);
  Matrix6d S0 = S;
  fusion::add_ambiguity_noise(d, 0.0, &S0);
  REQUIRE(S0 == S);
}

TEST_CASE("relative pose: a pose whose rotation is fixed keeps the translation error given the rotation", "[fusion][relative]") {
  // Independent: draw [t; r] ~ N(0, S) many times; the error of t given r is
  // t - B r with B the regression of t on r fitted to the samples themselves
  // (least squares), and its sample covariance must match the conditioned
  // translation block. Also the closed form: the inverse of the translation
  // block of S^-1.
  std::mt19937_64 rng(47);
  std::normal_distribution<double> n01(0.0, 1.0);
  // A pose covariance with the ambiguity's strong coupling of sideways
  // translation and rotation about the other axis, as BIT-VO's.
  Matrix6d A = Matrix6d::Random();
  Matrix6d S = 1e-6 * (A * A.transpose() + 0.05 * Matrix6d::Identity());
  fusion::add_ambiguity_noise(1.5, 0.01, &S);
  Matrix6d C = S;
  REQUIRE(fusion::condition_on_rotation(&C));
  const Matrix3d expect_closed = S.inverse().topLeftCorner<3, 3>().inverse();
  const Matrix3d C_tt = C.topLeftCorner<3, 3>();
  INFO("conditioned\n" << C_tt << "\nclosed form\n" << expect_closed);
  REQUIRE((C_tt - expect_closed).cwiseAbs().maxCoeff() < 1e-9 * expect_closed.cwiseAbs().maxCoeff());
  const Eigen::Matrix<double, 6, 6> L = S.llt().matrixL();
  const int n = 200000;
  Matrix3d Str = Matrix3d::Zero(), Srr = Matrix3d::Zero();
  std::vector<Vector6d> x(n);
  for (int i = 0; i < n; ++i) {
    Vector6d u;
    for (int k = 0; k < 6; ++k) u(k) = n01(rng);
    x[i] = L * u;
    Str += x[i].head<3>() * x[i].tail<3>().transpose();
    Srr += x[i].tail<3>() * x[i].tail<3>().transpose();
  }
  const Matrix3d B = Str * Srr.inverse();
  Matrix3d E = Matrix3d::Zero();
  for (const Vector6d& xi : x) {
    const Vector3d e = xi.head<3>() - B * xi.tail<3>();
    E += e * e.transpose();
  }
  E /= n;
  INFO("sample of t given r\n" << E);
  REQUIRE((E - C_tt).cwiseAbs().maxCoeff() < 0.02 * C_tt.diagonal().maxCoeff());
  // The ambiguity is gone: the conditioned sideways variance is far below the marginal.
  REQUIRE(C(0, 0) < 0.1 * S(0, 0));
  REQUIRE(C(1, 1) < 0.1 * S(1, 1));
  // The rotation block keeps its marginal; no cross terms are left.
  REQUIRE(C.bottomRightCorner<3, 3>() == S.bottomRightCorner<3, 3>());
  REQUIRE(C.topRightCorner<3, 3>().cwiseAbs().maxCoeff() == 0.0);
  REQUIRE(C.bottomLeftCorner<3, 3>().cwiseAbs().maxCoeff() == 0.0);
  // A block-diagonal covariance is already conditioned.
  Matrix6d D = Matrix6d::Zero();
  D.topLeftCorner<3, 3>() = S.topLeftCorner<3, 3>();
  D.bottomRightCorner<3, 3>() = S.bottomRightCorner<3, 3>();
  Matrix6d D2 = D;
  REQUIRE(fusion::condition_on_rotation(&D2));
  REQUIRE((D2 - D).cwiseAbs().maxCoeff() < 1e-18);
  // A rotation block that is not positive definite: refused, S untouched.
  Matrix6d bad = S;
  bad.bottomRightCorner<3, 3>().setZero();
  const Matrix6d bad0 = bad;
  REQUIRE_FALSE(fusion::condition_on_rotation(&bad));
  REQUIRE(bad == bad0);
}

TEST_CASE("relative pose: its NEES against the truth has the dof of direction and rotation", "[fusion][relative]") {
  // Independent: relative poses drawn around a true one with errors from a
  // correlated S_z (and a scale error along the translation, which the
  // direction must ignore). The mean NEES must be 2 and 3, within about 4
  // standard errors of the mean (sqrt(2 dof / n)).
  std::mt19937_64 rng(53);
  std::normal_distribution<double> n01(0.0, 1.0);
  const Vector3d p_true(0.08, -0.03, 0.12);
  const Eigen::Quaterniond q_true = fusion::exp_so3(Vector3d(0.02, -0.05, 0.01));
  Matrix6d A = Matrix6d::Random();
  const Matrix6d S = 1e-7 * (A * A.transpose() + 0.1 * Matrix6d::Identity());
  const Eigen::Matrix<double, 6, 6> L = S.llt().matrixL();
  const int n = 20000;
  double dir = 0, rot = 0;
  for (int i = 0; i < n; ++i) {
    Vector6d u;
    for (int k = 0; k < 6; ++k) u(k) = n01(rng);
    const Vector6d e = L * u;
    const double lambda = 0.3 * (1 + 0.1 * n01(rng));  // map units per metre, wandering
    const Vector3d p_z = lambda * p_true + e.head<3>();
    const Eigen::Quaterniond q_z = q_true * fusion::exp_so3(Vector3d(e.tail<3>()));
    // S_z in map units: the translation error is e's, drawn in them.
    const std::optional<fusion::RelativePoseNees> r = fusion::relative_pose_nees(p_z, q_z, S, p_true, q_true);
    REQUIRE(r.has_value());
    dir += r->direction;
    rot += r->rotation;
  }
  dir /= n;
  rot /= n;
  INFO("mean NEES direction " << dir << ", rotation " << rot);
  REQUIRE(std::abs(dir - 2.0) < 4 * std::sqrt(4.0 / n) + 0.02);
  REQUIRE(std::abs(rot - 3.0) < 4 * std::sqrt(6.0 / n));
  // The exact truth scores zero at any scale.
  const std::optional<fusion::RelativePoseNees> zero = fusion::relative_pose_nees(0.7 * p_true, q_true, S, p_true, q_true);
  REQUIRE(zero.has_value());
  REQUIRE(zero->direction < 1e-20);
  REQUIRE(zero->rotation < 1e-20);
  // No motion, a zero translation or a broken covariance: no score.
  REQUIRE_FALSE(fusion::relative_pose_nees(Vector3d::Zero(), q_true, S, p_true, q_true).has_value());
  REQUIRE_FALSE(fusion::relative_pose_nees(p_true, q_true, S, Vector3d::Zero(), q_true).has_value());
  REQUIRE_FALSE(fusion::relative_pose_nees(p_true, q_true, Matrix6d::Zero(), p_true, q_true).has_value());
}

// ---------------------------------------------------------------------------
// Delayed relative poses (Ekf::clone_pose(t), Ekf::update_relative(t, ...)).

namespace {

using fusion::UpdateStatus;

// A relative VO event: the first is the clone, each later one
// z = T_v_c(previous)^-1 T_v_c(t) of the noise-free camera path plus noise.
struct RelEvent {
  int64_t t_ns = 0;
  size_t k = 0;  // the last IMU sample at or before t_ns
  Vector3d zp = Vector3d::Zero();
  Quaterniond zq = Quaterniond::Identity();
};

// An absolute VO pose T_v_c(t) of the noise-free path plus noise.
struct AbsEvent {
  int64_t t_ns = 0;
  size_t k = 0;
  Vector3d p = Vector3d::Zero();
  Quaterniond q = Quaterniond::Identity();
};

struct Stream {
  std::vector<fusion::ImuSample> imu;  // noisy, biased, 400 Hz
  NominalState x0;                     // the truth at imu[0] perturbed by P0
  MatrixEd P0;
  Matrix6d R;
  std::vector<RelEvent> rel;
  std::vector<AbsEvent> abs;
  std::shared_ptr<sim::Trajectory> path;
  double lambda = 0.5;
  Quaterniond q_w_v;
};

// sim::Trajectory over [0, T] s; relative events every `interval` s from
// 0.05 s + offset (offset 0: on IMU samples), every `outlier_every`-th one
// (> 0) shifted by 0.3 vision units; absolute poses at the relative events'
// times + abs_shift (s) if abs_shift is finite.
Stream make_stream(uint64_t seed, double T, double interval, double offset, int outlier_every,
                   double abs_shift = std::numeric_limits<double>::quiet_NaN()) {
  Stream s;
  s.path = std::make_shared<sim::Trajectory>(sim::TrajectoryParams{});
  s.q_w_v = fusion::exp_so3(Vector3d(0.1, -0.05, 0.7));
  const Vector3d p_i_c(0.006, 0.04, 0.07);
  s.R = Matrix6d::Zero();
  s.R.diagonal() << Vector3d::Constant(1.5e-3 * 1.5e-3), Vector3d::Constant(3e-3 * 3e-3);
  const Matrix6d L = s.R.llt().matrixL();
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  auto gauss = [&](int n) {
    Eigen::VectorXd v(n);
    for (int i = 0; i < n; ++i) v(i) = n01(rng);
    return v;
  };
  sim::ImuOptions io;
  io.seed = seed + 11;
  io.bias_gyro0 = 0.003 * gauss(3);
  io.bias_acc0 = 0.05 * gauss(3);
  const std::vector<sim::ImuSample> raw = sim::simulate_imu(*s.path, 0.0, T, io);
  for (const sim::ImuSample& m : raw) s.imu.push_back(fusion_test::to_fusion(m));
  NominalState ref;
  ref.q_w_v = s.q_w_v;
  fusion::EkfOptions opt;
  s.P0 = fusion::anchor_gauge(ref, 0.01 * prior_P(), opt.gravity_w, 1e-6);
  const MatrixEd L0 = s.P0.llt().matrixL();
  s.x0 = fusion::boxplus(fusion_test::true_state(*s.path, raw[0], s.lambda, s.q_w_v), fusion_test::fixed_p_i_c_draw(L0, gauss(ErrorIndex::p_ic)));
  auto camera = [&](int64_t t_ns, Vector3d* p, Quaterniond* q) {
    const sim::State st = s.path->at(1e-9 * static_cast<double>(t_ns));
    *p = st.p_w_b + st.q_w_b * p_i_c;  // q_i_c = identity
    *q = st.q_w_b;
  };
  auto last_sample = [&](int64_t t_ns) {
    size_t k = 0;
    while (k + 1 < s.imu.size() && s.imu[k + 1].t_ns <= t_ns) ++k;
    return k;
  };
  Vector3d p_prev = Vector3d::Zero();
  Quaterniond q_prev = Quaterniond::Identity();
  for (int i = 0;; ++i) {
    const double t = 0.05 + offset + i * interval;
    if (t > T - 0.05) break;
    RelEvent e;
    e.t_ns = std::llround(t * 1e9);
    e.k = last_sample(e.t_ns);
    Vector3d p;
    Quaterniond q;
    camera(e.t_ns, &p, &q);
    if (i > 0) {
      const fusion::Vector6d n = L * gauss(6);
      e.zp = s.lambda * (q_prev.conjugate() * (p - p_prev)) + n.head<3>();
      e.zq = q_prev.conjugate() * q * fusion::exp_so3(n.tail<3>());
      if (outlier_every > 0 && i % outlier_every == 0) e.zp += Vector3d(0.3, 0.0, 0.0);
    }
    s.rel.push_back(e);
    p_prev = p;
    q_prev = q;
    if (std::isfinite(abs_shift)) {
      AbsEvent a;
      a.t_ns = e.t_ns + std::llround(abs_shift * 1e9);
      if (a.t_ns < s.imu.front().t_ns || a.t_ns > s.imu.back().t_ns) continue;
      a.k = last_sample(a.t_ns);
      Vector3d pa;
      Quaterniond qa;
      camera(a.t_ns, &pa, &qa);
      const fusion::Vector6d n = L * gauss(6);
      a.p = s.lambda * (s.q_w_v.conjugate() * pa) + n.head<3>();  // p_w_v = 0
      a.q = s.q_w_v.conjugate() * qa * fusion::exp_so3(n.tail<3>());
      s.abs.push_back(a);
    }
  }
  return s;
}

struct Delivery {
  int rel_min = 0, rel_max = 0;  // relative events arrive after this many more IMU samples (uniform)
  int abs_delay = 0;             // absolute poses: the same, fixed
  uint64_t seed = 1;
};

struct RunResult {
  std::unique_ptr<fusion::Ekf> f;
  std::vector<UpdateStatus> rel_status, abs_status;
  int replayed_imu = 0, replayed_poses = 0, delayed_updates = 0, min_replayed_imu = 1 << 30;
  double delayed_update_s = 0;  // wall time of the delayed update_relative calls
};

// Feeds the stream. An event is handled right after the IMU sample at
// (its last sample + its delay); events of the same kind keep their order,
// relative ones before absolute ones at the same sample. Relative events
// with no delay use the original un-timestamped calls, between samples after
// a sample interpolated at their time (as the pipeline's to_frame_time).
// A gated relative pose is followed by a clone at its time (as the pipeline).
RunResult run_stream(const Stream& s, const Delivery& d) {
  RunResult out;
  fusion::EkfOptions opt;
  out.f = std::make_unique<fusion::Ekf>(opt);
  fusion::Ekf& f = *out.f;
  REQUIRE(f.initialize(s.x0, s.P0) == fusion::InitStatus::Ok);
  std::mt19937_64 rng(d.seed);
  std::uniform_int_distribution<int> delay(d.rel_min, d.rel_max);
  std::vector<size_t> rel_at, abs_at;
  for (const RelEvent& e : s.rel)
    rel_at.push_back(std::min(s.imu.size() - 1, std::max(e.k + static_cast<size_t>(delay(rng)),
                                                           rel_at.empty() ? 0 : rel_at.back())));
  for (const AbsEvent& a : s.abs) abs_at.push_back(std::min(s.imu.size() - 1, a.k + static_cast<size_t>(d.abs_delay)));
  size_t nr = 0, na = 0;
  for (size_t k = 0; k < s.imu.size(); ++k) {
    REQUIRE(f.propagate(s.imu[k]) == fusion::PredictStatus::Ok);
    for (; nr < s.rel.size() && rel_at[nr] == k; ++nr) {
      const RelEvent& e = s.rel[nr];
      const bool now = e.k == k && (e.t_ns == s.imu[k].t_ns || k + 1 < s.imu.size());
      if (now && f.state().t_ns < e.t_ns) {
        const fusion::ImuSample &p = s.imu[k], &q = s.imu[k + 1];
        const double u = static_cast<double>(e.t_ns - p.t_ns) / static_cast<double>(q.t_ns - p.t_ns);
        const fusion::ImuSample m{e.t_ns, (1 - u) * p.acc + u * q.acc, (1 - u) * p.gyro + u * q.gyro};
        REQUIRE(f.propagate(m) == fusion::PredictStatus::Ok);
      }
      if (nr == 0) {
        REQUIRE((now ? f.clone_pose() : f.clone_pose(e.t_ns)));
        continue;
      }
      const auto t0 = std::chrono::steady_clock::now();
      const UpdateStatus st = now ? f.update_relative(e.zp, e.zq, s.R) : f.update_relative(e.t_ns, e.zp, e.zq, s.R);
      const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      out.rel_status.push_back(st);
      if (e.k < k) {
        out.delayed_update_s += dt;
        ++out.delayed_updates;
        out.replayed_imu += f.last_update().replayed_imu;
        out.min_replayed_imu = std::min(out.min_replayed_imu, f.last_update().replayed_imu);
      }
      out.replayed_poses += f.last_update().replayed_poses;
      if (st != UpdateStatus::Applied) REQUIRE((now ? f.clone_pose() : f.clone_pose(e.t_ns)));
      REQUIRE(f.has_clone());
    }
    for (; na < s.abs.size() && abs_at[na] == k; ++na) {
      const AbsEvent& a = s.abs[na];
      out.abs_status.push_back(f.update_pose(a.t_ns, a.p, a.q, s.R));
      out.replayed_poses += f.last_update().replayed_poses;
    }
  }
  REQUIRE(nr == s.rel.size());
  REQUIRE(na == s.abs.size());
  return out;
}

// Largest difference of two filters: state (boxminus), covariance, clone.
double state_diff(const fusion::Ekf& a, const fusion::Ekf& b) {
  REQUIRE(a.state().t_ns == b.state().t_ns);
  REQUIRE(a.has_clone() == b.has_clone());
  double d = fusion::boxminus(a.state(), b.state()).norm();
  if (a.has_clone()) {
    REQUIRE(a.clone().t_ns == b.clone().t_ns);
    d = std::max(d, (a.clone().p_w_i - b.clone().p_w_i).norm());
    d = std::max(d, a.clone().q_w_i.angularDistance(b.clone().q_w_i));
  }
  return d;
}
double covariance_diff(const fusion::Ekf& a, const fusion::Ekf& b) {
  double d = (a.covariance() - b.covariance()).cwiseAbs().maxCoeff();
  if (a.has_clone() && b.has_clone()) {
    d = std::max(d, (a.clone_covariance() - b.clone_covariance()).cwiseAbs().maxCoeff());
    d = std::max(d, (a.clone_cross_covariance() - b.clone_cross_covariance()).cwiseAbs().maxCoeff());
  }
  return d;
}

// Exact equality of everything a caller can see (a rejected call must not touch it).
void require_untouched(const fusion::Ekf& f, const NominalState& x, const MatrixEd& P, bool clone,
                       const PoseClone& c, const Matrix6d& P_cc, const fusion::MatrixEx6d& P_xc,
                       const fusion::Ekf::BufferSizes& b) {
  REQUIRE(f.state().t_ns == x.t_ns);
  REQUIRE(fusion::boxminus(f.state(), x).norm() == 0.0);
  REQUIRE(f.covariance() == P);
  REQUIRE(f.has_clone() == clone);
  REQUIRE(f.clone().t_ns == c.t_ns);
  REQUIRE(f.clone().p_w_i == c.p_w_i);
  REQUIRE(f.clone().q_w_i.coeffs() == c.q_w_i.coeffs());
  REQUIRE(f.clone_covariance() == P_cc);
  REQUIRE(f.clone_cross_covariance() == P_xc);
  REQUIRE(f.buffer_sizes().snapshots == b.snapshots);
  REQUIRE(f.buffer_sizes().imu == b.imu);
  REQUIRE(f.buffer_sizes().events == b.events);
}

}  // namespace

TEST_CASE("delayed relative poses give the in-order result", "[fusion][relative][delayed]") {
  struct Case {
    const char* name;
    double interval, offset;
    int rel_min, rel_max;
  };
  // On IMU samples at 10 Hz, 1-3 samples late; between samples (1.1 ms after
  // one) at 100 Hz, 5-7 samples late: each arrives after the next frame's time.
  const Case cases[] = {{"10 Hz on samples, 1-3 samples late", 0.1, 0.0, 1, 3},
                        {"100 Hz between samples, 5-7 samples late", 0.01, 0.0011, 5, 7}};
  for (const Case& c : cases) {
    INFO(c.name);
    const Stream s = make_stream(7, 3.0, c.interval, c.offset, 9);
    const RunResult a = run_stream(s, Delivery{0, 0, 0, 1});
    const RunResult b = run_stream(s, Delivery{c.rel_min, c.rel_max, 0, 2});
    REQUIRE(a.rel_status == b.rel_status);
    const auto applied = std::count(a.rel_status.begin(), a.rel_status.end(), UpdateStatus::Applied);
    const auto gated = std::count(a.rel_status.begin(), a.rel_status.end(), UpdateStatus::Outlier);
    REQUIRE(applied + gated == static_cast<long>(a.rel_status.size()));
    REQUIRE(gated >= static_cast<long>(a.rel_status.size()) / 9 - 1);  // the injected outliers are gated
    REQUIRE(gated <= static_cast<long>(a.rel_status.size()) / 9 + 1);
    REQUIRE(b.delayed_updates == static_cast<int>(b.rel_status.size()));
    REQUIRE(b.min_replayed_imu >= c.rel_min);  // every one went through the buffer
    const double ds = state_diff(*a.f, *b.f), dc = covariance_diff(*a.f, *b.f);
    std::printf("[relative][delayed] %s: %ld applied, %ld gated; |state diff| %.2g, |P diff| %.2g; "
                "%.1f us per delayed relative update (%.2f IMU samples replayed on average)\n",
                c.name, static_cast<long>(applied), static_cast<long>(gated), ds, dc,
                1e6 * b.delayed_update_s / b.delayed_updates,
                static_cast<double>(b.replayed_imu) / b.delayed_updates);
    REQUIRE(ds < 1e-9);
    REQUIRE(dc < 1e-12);
    // Not vacuous: the relative poses hold the position (IMU-only drifts metres in 3 s).
    const fusion::ImuSample& last = s.imu.back();
    const sim::State st = s.path->at(1e-9 * static_cast<double>(last.t_ns));
    REQUIRE((b.f->state().p_w_i - st.p_w_b).norm() < 0.05);
  }
}

TEST_CASE("delayed relative poses across absolute poses and clones re-apply them", "[fusion][relative][delayed]") {
  // Relative poses at 10 Hz on samples, absolute ones 5 ms (2 samples) after each; the relative
  // poses 3 samples late: each replay crosses the absolute pose applied meanwhile.
  const Stream s = make_stream(8, 2.0, 0.1, 0.0, 0, 0.005);
  REQUIRE(s.abs.size() >= 15);
  const RunResult a = run_stream(s, Delivery{0, 0, 0, 1});
  const RunResult b = run_stream(s, Delivery{3, 3, 0, 1});
  // Absolute poses 5 ms before each relative one, 4 samples late: each replay crosses the relative
  // update and its reclone.
  const Stream s2 = make_stream(8, 2.0, 0.1, 0.0, 0, -0.005);
  const RunResult a2 = run_stream(s2, Delivery{0, 0, 0, 1});
  const RunResult c2 = run_stream(s2, Delivery{0, 0, 4, 1});
  for (const RunResult* r : {&a, &b, &a2, &c2}) {
    REQUIRE(std::count(r->rel_status.begin(), r->rel_status.end(), UpdateStatus::Applied) ==
            static_cast<long>(r->rel_status.size()));
    REQUIRE(std::count(r->abs_status.begin(), r->abs_status.end(), UpdateStatus::Applied) ==
            static_cast<long>(r->abs_status.size()));
  }
  REQUIRE(a.replayed_poses == 0);
  REQUIRE(a2.replayed_poses == 0);
  // Every delayed relative pose re-applied the absolute pose (all but possibly the last ones).
  REQUIRE(b.replayed_poses >= static_cast<int>(s.rel.size()) - 2);
  // Every delayed absolute pose re-applied the relative update (and its clone) it crossed.
  REQUIRE(c2.replayed_poses >= static_cast<int>(s2.abs.size()) - 2);
  REQUIRE(state_diff(*a.f, *b.f) < 1e-9);
  REQUIRE(covariance_diff(*a.f, *b.f) < 1e-12);
  REQUIRE(state_diff(*a2.f, *c2.f) < 1e-9);
  REQUIRE(covariance_diff(*a2.f, *c2.f) < 1e-12);
  // The absolute poses matter (the test would not see them lost): without them the end differs.
  Stream none = s;
  none.abs.clear();
  const RunResult n = run_stream(none, Delivery{0, 0, 0, 1});
  REQUIRE(state_diff(*a.f, *n.f) > 1e-6);

  // A clone taken late equals the one taken on time; a drop is replayed too.
  fusion::Ekf on_time, late;
  REQUIRE(on_time.initialize(s.x0, s.P0) == fusion::InitStatus::Ok);
  REQUIRE(late.initialize(s.x0, s.P0) == fusion::InitStatus::Ok);
  for (size_t k = 0; k <= 40; ++k) {
    REQUIRE(on_time.propagate(s.imu[k]) == fusion::PredictStatus::Ok);
    REQUIRE(late.propagate(s.imu[k]) == fusion::PredictStatus::Ok);
    if (k == 20) REQUIRE(on_time.clone_pose());
    if (k == 23) REQUIRE(late.clone_pose(s.imu[20].t_ns));
  }
  REQUIRE(late.clone().t_ns == s.imu[20].t_ns);
  REQUIRE(state_diff(on_time, late) < 1e-12);
  REQUIRE(covariance_diff(on_time, late) < 1e-15);
  late.drop_clone();
  REQUIRE_FALSE(late.has_clone());
  REQUIRE(late.propagate(s.imu[41]) == fusion::PredictStatus::Ok);
  REQUIRE(late.propagate(s.imu[42]) == fusion::PredictStatus::Ok);
  // An absolute pose from before the drop (and before the clone): the replay re-clones, then drops.
  Vector3d hp;
  Quaterniond hq;
  fusion::measure_pose(late.state(), &hp, &hq);
  REQUIRE(late.update_pose(s.imu[10].t_ns, hp, hq, Matrix6d::Identity() * 1e-2) == UpdateStatus::Applied);
  REQUIRE(late.last_update().replayed_imu == 32);
  REQUIRE_FALSE(late.has_clone());
  // Relative events keep their order: a clone older than the drop is refused.
  REQUIRE_FALSE(late.clone_pose(s.imu[39].t_ns));
  REQUIRE(late.clone_pose(s.imu[41].t_ns));
}

TEST_CASE("rejected delayed relative poses leave the state untouched", "[fusion][relative][delayed]") {
  const Stream s = make_stream(9, 1.2, 0.1, 0.0011, 0);
  fusion::EkfOptions opt;
  fusion::Ekf f(opt);
  REQUIRE(f.initialize(s.x0, s.P0) == fusion::InitStatus::Ok);
  // Before any clone: NoClone, also for a past time.
  for (size_t k = 0; k <= 10; ++k) REQUIRE(f.propagate(s.imu[k]) == fusion::PredictStatus::Ok);
  REQUIRE(f.update_relative(s.imu[5].t_ns, Vector3d::Zero(), Quaterniond::Identity(), s.R) == UpdateStatus::NoClone);
  // Events 0..3 on time (between samples: extrapolated, then redone by the next sample).
  size_t k = 11, i = 0;
  auto feed_to = [&](size_t k_end) {
    for (; k <= k_end; ++k) REQUIRE(f.propagate(s.imu[k]) == fusion::PredictStatus::Ok);
  };
  for (; i < 4; ++i) {
    feed_to(s.rel[i].k);
    if (i == 0) REQUIRE(f.clone_pose(s.rel[i].t_ns));
    else REQUIRE(f.update_relative(s.rel[i].t_ns, s.rel[i].zp, s.rel[i].zq, s.R) == UpdateStatus::Applied);
    REQUIRE(f.clone().t_ns == s.rel[i].t_ns);
  }
  feed_to(s.rel[4].k + 3);  // event 4 is now 3 samples late (between samples)
  const NominalState x = f.state();
  const MatrixEd P = f.covariance();
  const PoseClone c = f.clone();
  const Matrix6d P_cc = f.clone_covariance();
  const fusion::MatrixEx6d P_xc = f.clone_cross_covariance();
  const fusion::Ekf::BufferSizes b = f.buffer_sizes();
  const RelEvent& e = s.rel[4];
  auto untouched = [&] { require_untouched(f, x, P, true, c, P_cc, P_xc, b); };

  // Older than its clone (event 3's reclone): TooOld.
  REQUIRE(f.update_relative(s.rel[3].t_ns - 2500000, e.zp, e.zq, s.R) == UpdateStatus::TooOld);
  untouched();
  REQUIRE_FALSE(f.clone_pose(s.rel[3].t_ns - 1));
  untouched();
  // Before the buffer (0.5 s): TooOld.
  REQUIRE(f.update_relative(s.imu[0].t_ns - 1, e.zp, e.zq, s.R) == UpdateStatus::TooOld);
  untouched();
  // Beyond the extrapolation limit (5 ms): TooNew. Bad input: statuses.
  REQUIRE(f.update_relative(x.t_ns + 6000000, e.zp, e.zq, s.R) == UpdateStatus::TooNew);
  REQUIRE(f.update_relative(e.t_ns, Vector3d(std::nan(""), 0, 0), e.zq, s.R) == UpdateStatus::InvalidMeasurement);
  Matrix6d Rbad = s.R;
  Rbad(1, 1) = -1;
  REQUIRE(f.update_relative(e.t_ns, e.zp, e.zq, Rbad) == UpdateStatus::InvalidCovariance);
  untouched();
  // A delayed outlier (0.2 vision units off, between samples) is gated; nothing moves.
  REQUIRE(f.update_relative(e.t_ns, e.zp + Vector3d(0, 0.2, 0), e.zq, s.R) == UpdateStatus::Outlier);
  REQUIRE(f.last_update().mahalanobis_sq > opt.gate_chi2);
  REQUIRE(f.last_update().replayed_imu == 3);
  untouched();
  // The good one at the same time passes, moves the state and reclones there.
  REQUIRE(f.update_relative(e.t_ns, e.zp, e.zq, s.R) == UpdateStatus::Applied);
  REQUIRE(f.last_update().mahalanobis_sq < opt.gate_chi2);
  REQUIRE(f.last_update().replayed_imu == 3);
  REQUIRE(f.clone().t_ns == e.t_ns);
  REQUIRE(f.state().t_ns == x.t_ns);
  REQUIRE(fusion::boxminus(f.state(), x).norm() > 1e-6);
  // Now the clone is at e.t_ns: the old one's time is TooOld. A drop, then NoClone after it.
  REQUIRE(f.update_relative(s.rel[3].t_ns, e.zp, e.zq, s.R) == UpdateStatus::TooOld);
  f.drop_clone();
  REQUIRE(f.update_relative(f.state().t_ns, e.zp, e.zq, s.R) == UpdateStatus::NoClone);
  REQUIRE(f.update_relative(e.t_ns, e.zp, e.zq, s.R) == UpdateStatus::TooOld);  // older than the drop

  // A clone long ago, no update since: a relative pose from before the buffer is TooOld.
  fusion::Ekf g(opt);
  REQUIRE(g.initialize(s.x0, s.P0) == fusion::InitStatus::Ok);
  REQUIRE(g.propagate(s.imu[0]) == fusion::PredictStatus::Ok);
  REQUIRE(g.clone_pose());
  for (size_t j = 1; j < 300; ++j) REQUIRE(g.propagate(s.imu[j]) == fusion::PredictStatus::Ok);  // 0.75 s
  const NominalState gx = g.state();
  const MatrixEd gP = g.covariance();
  const fusion::Ekf::BufferSizes gb = g.buffer_sizes();
  REQUIRE(g.update_relative(s.imu[50].t_ns, e.zp, e.zq, s.R) == UpdateStatus::TooOld);
  require_untouched(g, gx, gP, true, g.clone(), g.clone_covariance(), g.clone_cross_covariance(), gb);
  REQUIRE(g.update_relative(s.imu[150].t_ns, e.zp, e.zq, Matrix6d::Identity()) == UpdateStatus::Applied);
}

TEST_CASE("the delayed-measurement buffers stay bounded over a long run", "[fusion][relative][delayed]") {
  // 60 s at 400 Hz, relative poses every 0.1 s, each 1-3 samples late.
  const Stream s = make_stream(10, 60.0, 0.1, 0.0, 0);
  fusion::EkfOptions opt;
  fusion::Ekf f(opt);
  REQUIRE(f.initialize(s.x0, s.P0) == fusion::InitStatus::Ok);
  std::mt19937_64 rng(3);
  std::uniform_int_distribution<int> delay(1, 3);
  size_t i = 0, at = s.rel[0].k + 1;
  fusion::Ekf::BufferSizes worst;
  int applied = 0;
  for (size_t k = 0; k < s.imu.size(); ++k) {
    REQUIRE(f.propagate(s.imu[k]) == fusion::PredictStatus::Ok);
    if (i < s.rel.size() && k == at) {
      if (i == 0) REQUIRE(f.clone_pose(s.rel[0].t_ns));
      else if (f.update_relative(s.rel[i].t_ns, s.rel[i].zp, s.rel[i].zq, s.R) == UpdateStatus::Applied) ++applied;
      else REQUIRE(f.clone_pose(s.rel[i].t_ns));
      if (++i < s.rel.size()) at = s.rel[i].k + static_cast<size_t>(delay(rng));
    }
    const fusion::Ekf::BufferSizes b = f.buffer_sizes();
    worst.snapshots = std::max(worst.snapshots, b.snapshots);
    worst.imu = std::max(worst.imu, b.imu);
    worst.events = std::max(worst.events, b.events);
  }
  REQUIRE(i == s.rel.size());
  REQUIRE(applied >= static_cast<int>(s.rel.size()) - 3);
  // buffer_s of samples (400 Hz), of events (10 Hz) and of snapshots (one per
  // sample and per update), plus the one kept at or before the horizon.
  const double B = opt.buffer_s;
  std::printf("[relative][delayed] 60 s: at most %zu snapshots, %zu IMU samples, %zu events buffered (buffer %.1f s)\n",
              worst.snapshots, worst.imu, worst.events, B);
  REQUIRE(worst.imu <= static_cast<size_t>(B * 400) + 1);
  REQUIRE(worst.events <= static_cast<size_t>(B * 10) + 2);
  REQUIRE(worst.snapshots <= static_cast<size_t>(B * (400 + 10)) + 3);
  // And the buffer is really used: at least buffer_s of samples is kept.
  REQUIRE(worst.imu >= static_cast<size_t>(B * 400));
  // Relative poses only: the position drifts slowly (IMU-only: hundreds of metres after 60 s).
  REQUIRE((f.state().p_w_i - s.path->at(1e-9 * static_cast<double>(s.imu.back().t_ns)).p_w_b).norm() < 1.0);
}
