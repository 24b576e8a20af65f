// Random filter states, a prior and the simulator's ground truth as filter
// states, shared by the fusion tests (tests/test_fusion_*.cpp); conventions
// as fusion/ekf.hpp.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "fusion/ekf.hpp"
#include "fusion/so3.hpp"
#include "sim/imu.hpp"
#include "sim/trajectory.hpp"

namespace fusion_test {

// A rotation about a random axis by up to max_angle [rad].
inline Eigen::Quaterniond random_q(std::mt19937_64& rng, double max_angle) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Eigen::Vector3d axis(u(rng), u(rng), u(rng));
  return fusion::exp_so3(axis.normalized() * max_angle * std::abs(u(rng)));
}

// A plausible state (metres, m/s, rad; scale about 0.5); t_ns is left 0.
inline fusion::NominalState random_state(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  fusion::NominalState x;
  x.p_w_i = Eigen::Vector3d(u(rng), u(rng), 1.0 + u(rng));
  x.v_w_i = 0.5 * Eigen::Vector3d(u(rng), u(rng), u(rng));
  x.q_w_i = random_q(rng, 3.0);
  x.b_g = 0.01 * Eigen::Vector3d(u(rng), u(rng), u(rng));
  x.b_a = 0.1 * Eigen::Vector3d(u(rng), u(rng), u(rng));
  x.lambda = 0.5 + 0.2 * u(rng);
  x.q_i_c = random_q(rng, 1.0);
  x.p_w_v = 0.3 * Eigen::Vector3d(u(rng), u(rng), u(rng));
  x.q_w_v = random_q(rng, 3.0);
  x.p_i_c = Eigen::Vector3d(0.006, 0.04, 0.07) + 0.03 * Eigen::Vector3d(u(rng), u(rng), u(rng));
  return x;
}

// A diagonal prior of the 28-dim error state (1-sigma: 1 cm, 5 cm/s, 1-3 deg, ...;
// p_i_c 1 cm, used only where it is estimated).
inline fusion::MatrixEd prior_P() {
  fusion::VectorEd s;
  s << Eigen::Vector3d::Constant(0.01), Eigen::Vector3d::Constant(0.05), Eigen::Vector3d(0.02, 0.02, 0.05),
      Eigen::Vector3d::Constant(0.003), Eigen::Vector3d::Constant(0.05), 0.1, Eigen::Vector3d::Constant(0.01),
      Eigen::Vector3d::Constant(0.05), Eigen::Vector3d::Constant(0.05), Eigen::Vector3d::Constant(0.01);
  return s.cwiseAbs2().asDiagonal();
}

// A draw L n of the prior's error with p_i_c held fixed: n covers the
// states before p_i_c (its rows of the Cholesky factor L are the last, so
// the others do not depend on them) and p_i_c's error is zero.
inline fusion::VectorEd fixed_p_i_c_draw(const fusion::MatrixEd& L, const Eigen::VectorXd& n) {
  constexpr int k = fusion::ErrorIndex::p_ic;
  fusion::VectorEd e = fusion::VectorEd::Zero();
  e.head<k>() = L.topLeftCorner<k, k>() * n;
  return e;
}

// The simulator's IMU sample as the filter's.
inline fusion::ImuSample to_fusion(const sim::ImuSample& s) { return fusion::ImuSample{s.t_ns, s.acc, s.gyro}; }

// The true filter state at an IMU sample of `path`: the body's pose and
// velocity at the sample's time, the sample's true biases, and the given
// vision part (q_i_c identity).
inline fusion::NominalState true_state(const sim::Path& path, const sim::ImuSample& s, double lambda,
                                       const Eigen::Quaterniond& q_w_v,
                                       const Eigen::Vector3d& p_w_v = Eigen::Vector3d::Zero()) {
  const sim::State st = path.at(s.t);
  fusion::NominalState x;
  x.t_ns = s.t_ns;
  x.p_w_i = st.p_w_b;
  x.v_w_i = st.v_w;
  x.q_w_i = st.q_w_b;
  x.b_g = s.bias_gyro;
  x.b_a = s.bias_acc;
  x.lambda = lambda;
  x.p_w_v = p_w_v;
  x.q_w_v = q_w_v;
  return x;
}

}  // namespace fusion_test
