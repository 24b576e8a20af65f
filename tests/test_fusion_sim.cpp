// The iterated EKF (fusion/) on simulated data (host/include/sim/): IMU-only
// drift on noise-free paths, and Monte Carlo runs of the full filter with
// synthetic VO poses (known scale, T_w_v, Gaussian noise from a given 6x6
// covariance, delivered late) for convergence and NEES consistency.
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>
#include <vector>

#include "fusion/ekf.hpp"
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
using fusion::NominalState;
using fusion::VectorEd;

using fusion_test::prior_P;
using fusion_test::to_fusion;

// Chi-square quantile by the Wilson-Hilferty approximation (accurate to
// <0.5 % for dof >= 30, the only use here).
double chi2_quantile(double dof, double z) {
  const double c = 2.0 / (9.0 * dof);
  const double b = 1.0 - c + z * std::sqrt(c);
  return dof * b * b * b;
}

struct World {
  double lambda = 0.5;  // vision units per metre
  Quaterniond q_w_v = fusion::exp_so3(Vector3d(0.1, -0.05, 0.7));
  Vector3d p_w_v = Vector3d(0.3, -0.2, 0.1);
  Vector3d p_i_c = Vector3d(0.006, 0.04, 0.07);
};

NominalState truth_at(const sim::Path& path, const sim::ImuSample& imu, const World& w) {
  return fusion_test::true_state(path, imu, w.lambda, w.q_w_v, w.p_w_v);
}

}  // namespace

TEST_CASE("IMU-only propagation reproduces noise-free simulated paths", "[fusion]") {
  const World w;
  std::vector<std::shared_ptr<const sim::Path>> paths;
  paths.push_back(std::make_shared<sim::Trajectory>(sim::TrajectoryParams{}));
  paths.push_back(sim::path_from_spec("C"));
  for (const auto& path : paths) {
    const double T = std::min(4.0, path->duration());
    sim::ImuOptions io;
    io.noise = false;
    const std::vector<sim::ImuSample> imu = sim::simulate_imu(*path, 0.0, T, io);
    fusion::Ekf f;
    REQUIRE(f.initialize(truth_at(*path, imu[0], w), prior_P()) == fusion::InitStatus::Ok);
    double worst_p = 0, worst_r = 0;
    for (const sim::ImuSample& s : imu) {
      REQUIRE(f.propagate(to_fusion(s)) == fusion::PredictStatus::Ok);
      const NominalState t = truth_at(*path, s, w);
      worst_p = std::max(worst_p, (f.state().p_w_i - t.p_w_i).norm());
      worst_r = std::max(worst_r, fusion::log_so3(t.q_w_i.conjugate() * f.state().q_w_i).norm());
    }
    std::printf("[fusion] IMU-only %.1f s, noise-free: max position error %.3g m, rotation %.3g rad\n", T, worst_p,
                worst_r);
    // Midpoint rates over 2.5 ms steps: the drift is tiny, far below the
    // ~0.5 m/s^2 * T^2 a wrong model (e.g. a gravity sign) would give.
    REQUIRE(worst_p < 1e-3);
    REQUIRE(worst_r < 1e-4);
    // The covariance grew from the prior, stays symmetric.
    REQUIRE(f.covariance()(0, 0) > prior_P()(0, 0));
    REQUIRE((f.covariance() - f.covariance().transpose()).norm() < 1e-15);
  }
}

namespace {

// Monte Carlo runs of the full filter; REQUIREs convergence and NEES bounds.
void monte_carlo(int max_iterations) {
  const World w;
  const auto path = std::make_shared<sim::Trajectory>(sim::TrajectoryParams{});  // circle, 0.625 m/s^2 centripetal
  const double T = 8.0, vo_rate = 30.0, latency_s = 0.012;
  const int runs = 20;
  // VO noise: 1.5 mm (vision units, = 3 mm metric at lambda 0.5) and 3 mrad, correlated.
  Matrix6d Rvo = Matrix6d::Zero();
  Rvo.diagonal() << 1.5e-3 * 1.5e-3, 1.5e-3 * 1.5e-3, 2.0e-3 * 2.0e-3, 3e-3 * 3e-3, 3e-3 * 3e-3, 2e-3 * 2e-3;
  Rvo(0, 4) = Rvo(4, 0) = 0.4 * 1.5e-3 * 3e-3;
  Rvo(1, 3) = Rvo(3, 1) = -0.3 * 1.5e-3 * 3e-3;
  const Matrix6d Lvo = Rvo.llt().matrixL();
  // The gauge (global position and yaw, shared by the IMU world and the
  // vision frame) is unobservable and the EKF is inconsistent along it
  // (docs/fusion.md): it is anchored (p_w_v and the yaw of q_w_v held at
  // 1e-6); roll and pitch of q_w_v, lambda, q_i_c stay free.
  fusion::EkfOptions opt;
  opt.max_iterations = max_iterations;
  REQUIRE(opt.anchor_gauge);
  NominalState ref;
  ref.q_w_v = w.q_w_v;
  const MatrixEd P0 = fusion::anchor_gauge(ref, prior_P(), opt.gravity_w, 1e-6);
  const MatrixEd L0 = P0.llt().matrixL();

  const int checkpoints = static_cast<int>(T) - 1;  // at t = 2, 3, ..., T s
  std::vector<double> nees_pose(checkpoints, 0.0), nees_full(checkpoints, 0.0);
  double worst_scale = 0, worst_pos = 0, prop_s = 0, upd_s = 0;
  long prop_n = 0, upd_n = 0, applied = 0, rejected = 0, iterations = 0;

  for (int run = 0; run < runs; ++run) {
    std::mt19937_64 rng(1000 + run);
    std::normal_distribution<double> n01;
    auto gauss = [&](int n) {
      Eigen::VectorXd v(n);
      for (int i = 0; i < n; ++i) v(i) = n01(rng);
      return v;
    };
    sim::ImuOptions io;
    io.seed = 77 + run;
    io.bias_gyro0 = 0.003 * gauss(3);
    io.bias_acc0 = 0.05 * gauss(3);
    const std::vector<sim::ImuSample> imu = sim::simulate_imu(*path, 0.0, T, io);

    // Initial estimate drawn from the prior around the truth (so NEES is meaningful).
    const NominalState x_true0 = truth_at(*path, imu[0], w);
    const VectorEd e0 = fusion_test::fixed_p_i_c_draw(L0, gauss(ErrorIndex::p_ic));
    fusion::Ekf f(opt);
    REQUIRE(f.initialize(fusion::boxplus(x_true0, e0), P0) == fusion::InitStatus::Ok);

    // VO poses at 30 Hz (between IMU samples), each delivered latency_s late.
    struct Vo {
      int64_t t_ns;
      Vector3d p;
      Quaterniond q;
    };
    std::vector<Vo> vo;
    for (int k = 1; k / vo_rate <= T - latency_s; ++k) {
      const int64_t t_ns = std::llround(k / vo_rate * 1e9);
      const sim::State s = path->at(1e-9 * static_cast<double>(t_ns));
      const Vector3d p_w_c = s.p_w_b + s.q_w_b * w.p_i_c;
      const Vector3d p_true = w.lambda * (w.q_w_v.conjugate() * (p_w_c - w.p_w_v));
      const Quaterniond q_true = w.q_w_v.conjugate() * s.q_w_b;
      const fusion::Vector6d n = Lvo * gauss(6);
      vo.push_back({t_ns, p_true + n.head<3>(), q_true * fusion::exp_so3(n.tail<3>())});
    }
    size_t next_vo = 0;
    int next_check = 0;
    for (const sim::ImuSample& s : imu) {
      const auto t0 = std::chrono::steady_clock::now();
      const fusion::PredictStatus ps = f.propagate(to_fusion(s));
      prop_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      ++prop_n;
      REQUIRE(ps == fusion::PredictStatus::Ok);
      while (next_vo < vo.size() && vo[next_vo].t_ns + std::llround(latency_s * 1e9) <= s.t_ns) {
        const auto t1 = std::chrono::steady_clock::now();
        const fusion::UpdateStatus us = f.update_pose(vo[next_vo].t_ns, vo[next_vo].p, vo[next_vo].q, Rvo);
        upd_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
        ++upd_n;
        if (us == fusion::UpdateStatus::Applied) {
          ++applied;
          iterations += f.last_update().iterations;
        } else {
          REQUIRE(us == fusion::UpdateStatus::Outlier);  // chi2 99.9 % gate: rare false rejections allowed
          ++rejected;
        }
        ++next_vo;
      }
      REQUIRE(f.state().t_ns == s.t_ns);
      if (next_check < checkpoints && s.t_ns == std::llround((next_check + 2) * 1e9)) {
        const NominalState xt = truth_at(*path, s, w);
        const VectorEd e = fusion::boxminus(xt, f.state());
        const MatrixEd& P = f.covariance();
        Eigen::Matrix<double, 6, 1> ep;
        ep << e.segment<3>(ErrorIndex::p), e.segment<3>(ErrorIndex::theta);
        Matrix6d Pp;
        Pp << P.block<3, 3>(0, 0), P.block<3, 3>(0, 6), P.block<3, 3>(6, 0), P.block<3, 3>(6, 6);
        nees_pose[next_check] += ep.dot(Pp.ldlt().solve(ep)) / runs;
        // Full state less the anchored gauge (p_w_v and the yaw of q_w_v): 21 dof.
        const Vector3d u = f.state().q_w_v.conjugate() * Vector3d::UnitZ();
        const Vector3d b1 = u.unitOrthogonal(), b2 = u.cross(b1);
        Eigen::Matrix<double, 21, fusion::kErrorDim> Tsel = Eigen::Matrix<double, 21, fusion::kErrorDim>::Zero();
        Tsel.leftCols<19>().setIdentity();
        Tsel.block<1, 3>(19, ErrorIndex::theta_wv) = b1.transpose();
        Tsel.block<1, 3>(20, ErrorIndex::theta_wv) = b2.transpose();
        const Eigen::Matrix<double, 21, 1> es = Tsel * e;
        const Eigen::Matrix<double, 21, 21> Ps = Tsel * P * Tsel.transpose();
        nees_full[next_check] += es.dot(Ps.ldlt().solve(es)) / runs;
        ++next_check;
      }
    }
    REQUIRE(next_check == checkpoints);
    const NominalState xt = truth_at(*path, imu.back(), w);
    worst_scale = std::max(worst_scale, std::abs(f.state().lambda / w.lambda - 1.0));
    worst_pos = std::max(worst_pos, (f.state().p_w_i - xt.p_w_i).norm());
    REQUIRE(fusion::boxminus(f.state(), xt).allFinite());
  }
  double mean_pose = 0, mean_full = 0;
  for (int c = 0; c < checkpoints; ++c) {
    mean_pose += nees_pose[c] / checkpoints;
    mean_full += nees_full[c] / checkpoints;
  }
  // 95 % two-sided bounds of the Monte Carlo average NEES at one time (N runs):
  // chi2(dof N) / N. The averages over the checkpoints are held to the same bounds.
  const double z = 1.959964;
  const double lo6 = chi2_quantile(6.0 * runs, -z) / runs, hi6 = chi2_quantile(6.0 * runs, z) / runs;
  const double lo25 = chi2_quantile(21.0 * runs, -z) / runs, hi25 = chi2_quantile(21.0 * runs, z) / runs;
  std::printf("[fusion] max_iterations %d, %d runs x %.0f s: worst |scale err| %.2f %%, worst |p err| %.3g m, "
              "ANEES pose %.2f [%.2f, %.2f], full less gauge (21) %.2f [%.2f, %.2f]\n",
              max_iterations, runs, T, 100 * worst_scale, worst_pos, mean_pose, lo6, hi6, mean_full, lo25, hi25);
  for (int c = 0; c < checkpoints; ++c)
    std::printf("[fusion]   t = %d s: ANEES pose %.2f, full %.2f\n", c + 2, nees_pose[c], nees_full[c]);
  std::printf("[fusion] propagate %.2f us, update (incl. replay of ~5 IMU samples) %.2f us, %.2f iterations, "
              "%ld applied, %ld gated\n",
              1e6 * prop_s / prop_n, 1e6 * upd_s / upd_n, static_cast<double>(iterations) / applied, applied, rejected);
  REQUIRE(worst_scale < 0.03);
  REQUIRE(worst_pos < 0.05);
  REQUIRE(mean_pose > lo6);
  REQUIRE(mean_pose < hi6);
  REQUIRE(mean_full > lo25);
  REQUIRE(mean_full < hi25);
  REQUIRE(rejected <= applied / 100);
}

}  // namespace

// The default iterated update. (The one-shot EKF, max_iterations = 1, passes
// on these seeds but not on all: after a poor first linearisation at a 20 %
// scale error it can diverge for a while; docs/fusion.md.)
TEST_CASE("full iterated EKF on simulated VO + IMU converges and is consistent", "[fusion]") {
  REQUIRE(fusion::EkfOptions{}.max_iterations == 5);
  monte_carlo(5);
}
