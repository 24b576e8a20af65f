// Relative measurement mode by stochastic cloning (fusion/relative.hpp):
// Jacobians against numerical differentiation on the manifold, cloning and
// cross-covariance propagation against an independent product of
// imu_step transitions, bad input, and a simulated run where relative VO
// poses keep the position drift far below IMU-only dead reckoning.
#include <catch2/catch.hpp>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <cstdio>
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
using fusion::Matrix25d;
using fusion::Matrix6d;
using fusion::Matrix6x25d;
using fusion::NominalState;
using fusion::PoseClone;
using fusion::Vector25d;
using fusion::Vector6d;

using fusion_test::prior_P;
using fusion_test::random_q;
using fusion_test::random_state;

// h(x, c) as a 6-vector difference on the manifold: [dp; Log(h0^-1 h)].
Vector6d h_minus(const PoseClone& c, const NominalState& x, const PoseClone& c0, const NominalState& x0,
                 const Vector3d& p_i_c) {
  Vector3d p, p0;
  Quaterniond q, q0;
  fusion::measure_relative(c, x, p_i_c, &p, &q);
  fusion::measure_relative(c0, x0, p_i_c, &p0, &q0);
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
    Matrix6x25d Hx;
    Matrix6d Hc;
    fusion::relative_jacobian(c, x, p_i_c, &Hx, &Hc);
    Matrix6x25d Nx;
    Matrix6d Nc;
    for (int j = 0; j < fusion::kErrorDim; ++j) {
      Vector25d e = Vector25d::Zero();
      e(j) = eps;
      const Vector6d a = h_minus(c, fusion::boxplus(x, e), c, x, p_i_c);
      const Vector6d b = h_minus(c, fusion::boxplus(x, Vector25d(-e)), c, x, p_i_c);
      Nx.col(j) = (a - b) / (2 * eps);
    }
    for (int j = 0; j < 6; ++j) {
      Vector6d e = Vector6d::Zero();
      e(j) = eps;
      const Vector6d a = h_minus(fusion::boxplus(c, e), x, c, x, p_i_c);
      const Vector6d b = h_minus(fusion::boxplus(c, Vector6d(-e)), x, c, x, p_i_c);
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
      fusion::measure_relative(c, x, p_i_c, &p, nullptr);
      return Vector3d(p + Vector3d(0.3, -0.2, 0.1));
    }();
    Quaterniond zq;
    fusion::measure_relative(c, x, p_i_c, nullptr, &zq);
    zq = zq * fusion::exp_so3(Vector3d(0.3, -0.3, 0.25));
    Matrix6x25d Rx;
    Matrix6d Rc;
    fusion::relative_residual(c, x, p_i_c, zp, zq, &Rx, &Rc);
    for (int j = 0; j < fusion::kErrorDim; ++j) {
      Vector25d e = Vector25d::Zero();
      e(j) = eps;
      const Vector6d a = fusion::relative_residual(c, fusion::boxplus(x, e), p_i_c, zp, zq, nullptr, nullptr);
      const Vector6d b = fusion::relative_residual(c, fusion::boxplus(x, Vector25d(-e)), p_i_c, zp, zq, nullptr, nullptr);
      REQUIRE((Rx.col(j) + (a - b) / (2 * eps)).cwiseAbs().maxCoeff() < 1e-6);
    }
    for (int j = 0; j < 6; ++j) {
      Vector6d e = Vector6d::Zero();
      e(j) = eps;
      const Vector6d a = fusion::relative_residual(fusion::boxplus(c, e), x, p_i_c, zp, zq, nullptr, nullptr);
      const Vector6d b = fusion::relative_residual(fusion::boxplus(c, Vector6d(-e)), x, p_i_c, zp, zq, nullptr, nullptr);
      REQUIRE((Rc.col(j) + (a - b) / (2 * eps)).cwiseAbs().maxCoeff() < 1e-6);
    }
  }
}

TEST_CASE("cloning copies the pose covariance and the cross-covariance follows F", "[fusion][relative]") {
  std::mt19937_64 rng(9);
  NominalState x0 = random_state(rng);
  x0.t_ns = 0;
  // A full (correlated) prior, so the copied blocks are not trivially diagonal.
  Eigen::Matrix<double, 25, 25> A = Eigen::Matrix<double, 25, 25>::Random() * 0.02;
  const Matrix25d P0 = prior_P() + A * A.transpose();
  fusion::Ekf f;
  REQUIRE(f.initialize(x0, P0) == fusion::InitStatus::Ok);
  const Vector3d acc(0.3, -0.2, 9.9), gyro(0.2, -0.1, 0.3);
  REQUIRE(f.propagate(fusion::ImuSample{0, acc, gyro}) == fusion::PredictStatus::Ok);
  REQUIRE(f.clone_pose());
  REQUIRE(f.has_clone());
  const int idx[6] = {0, 1, 2, 6, 7, 8};
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) REQUIRE(f.clone_covariance()(i, j) == P0(idx[i], idx[j]));
    for (int j = 0; j < 25; ++j) REQUIRE(f.clone_cross_covariance()(j, i) == P0(j, idx[i]));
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
  Eigen::Matrix<double, 25, 6> expect;
  for (int i = 0; i < 6; ++i) expect.col(i) = P0.col(idx[i]);
  expect.topRows<15>() = (Phi * expect.topRows<15>()).eval();
  REQUIRE((f.clone_cross_covariance() - expect).cwiseAbs().maxCoeff() < 1e-12);
  REQUIRE(f.clone().p_w_i == x0.p_w_i);  // the clone stays fixed
  // The augmented covariance is a valid covariance.
  Eigen::MatrixXd Pa(31, 31);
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
  REQUIRE(f.covariance() == prior_P());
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
  opt.p_i_c = p_i_c;
  NominalState ref;
  ref.q_w_v = q_w_v;
  const Matrix25d P0 = fusion::anchor_gauge(ref, prior_var_scale * prior_P(), opt.gravity_w, 1e-6);
  const Matrix25d L0 = P0.llt().matrixL();
  fusion::Ekf f(opt);
  REQUIRE(f.initialize(fusion::boxplus(truth(imu[0]), L0 * gauss(25)), P0) == fusion::InitStatus::Ok);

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
    const Vector25d e = fusion::boxminus(xt, f.state());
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
  Eigen::MatrixXd Pa(31, 31);
  Pa << f.covariance(), f.clone_cross_covariance(), f.clone_cross_covariance().transpose(), f.clone_covariance();
  Vector3d zp;
  Quaterniond zq;
  fusion::measure_relative(cb, xb, opt.p_i_c, &zp, &zq);
  zp += Vector3d(0.01, -0.02, 0.015);
  zq = zq * fusion::exp_so3(Vector3d(0.01, 0.02, -0.01));
  Matrix6d R = Matrix6d::Identity() * 1e-4;
  R(0, 4) = R(4, 0) = 2e-5;
  Matrix6x25d Hx;
  Matrix6d Hc;
  const Vector6d r = fusion::relative_residual(cb, xb, opt.p_i_c, zp, zq, &Hx, &Hc);
  Eigen::MatrixXd H(6, 31);
  H << Hx, Hc;
  const Eigen::MatrixXd S = H * Pa * H.transpose() + R;
  const Eigen::MatrixXd K = Pa * H.transpose() * S.inverse();
  const Eigen::VectorXd dx = K * r;
  const Eigen::MatrixXd IKH = Eigen::MatrixXd::Identity(31, 31) - K * H;
  const Eigen::MatrixXd Pn = IKH * Pa * IKH.transpose() + K * R * K.transpose();
  REQUIRE(f.update_relative(zp, zq, R, false) == fusion::UpdateStatus::Applied);
  REQUIRE(f.last_update().mahalanobis_sq == Approx(r.dot(S.inverse() * r)).epsilon(1e-9));
  REQUIRE(fusion::boxminus(f.state(), fusion::boxplus(xb, Vector25d(dx.head<25>()))).norm() < 1e-12);
  REQUIRE((f.covariance() - Pn.topLeftCorner(25, 25)).cwiseAbs().maxCoeff() < 1e-12);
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
  fusion::measure_pose(f.state(), opt.p_i_c, &hp, &hq);
  REQUIRE(f.update_pose(f.state().t_ns, hp + Vector3d(0.05, 0, 0), hq, Matrix6d::Identity() * 1e-6) ==
          fusion::UpdateStatus::Applied);
  REQUIRE((f.clone().p_w_i - c1.p_w_i).norm() > 1e-4);
  REQUIRE(f.clone_covariance().trace() < Pc1.trace());
  REQUIRE(f.clone().t_ns == c1.t_ns);
  REQUIRE(c1.t_ns == 100000000);
  // Within the buffer (0.5 s) but before the clone: cleared, so TooOld. After it: replayed, clone kept.
  Vector3d hp2;
  Quaterniond hq2;
  fusion::measure_pose(f.state(), opt.p_i_c, &hp2, &hq2);
  REQUIRE(f.update_pose(90000000, hp2, hq2, Matrix6d::Identity() * 1e-4) == fusion::UpdateStatus::TooOld);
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
