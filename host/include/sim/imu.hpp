// Synthetic IMU of the sequence simulator (issue 4), from a trajectory's
// analytic derivatives.
//
//   gyro  = omega_b + b_g + n_g
//   accel = R_w_b^T (a_w - g_w) + b_a + n_a,   g_w = gravity (default (0, 0, -9.81) m/s^2)
//
// Discrete white noise n ~ N(0, sigma^2) per axis with sigma = density / sqrt(dt);
// biases follow random walks b_{k+1} = b_k + rw * sqrt(dt) * N(0, 1), sample k
// reporting b_k. dt = 1 / rate_hz.
//
// Defaults: the accelerometer figures are the seed paper's (0.001865 m/s^2/sqrt(Hz),
// 0.002 m/s^3/sqrt(Hz)). The paper prints the gyroscope values in accelerometer
// units, so the gyroscope uses the EuRoC ADIS16448 calibration
// (../shared/data/euroc/V1_01_easy_head/mav0/imu0/sensor.yaml):
// 1.6968e-04 rad/s/sqrt(Hz) noise density, 1.9393e-05 rad/s^2/sqrt(Hz) random walk.
//
// Turn-on biases: the biases at the first sample are bias_*0 plus, per axis,
// N(0, bias_*0_sigma^2), as a real IMU's differ at each power-up (EuRoC's
// ADIS16448 starts V1_01 at 0.077 rad/s and 0.066 m/s^2 on its largest axes). They are
// drawn from a second std::mt19937_64 seeded with `seed` ^ kTurnOnSeedSalt
// (accel xyz, then gyro xyz), so the noise samples are the same with or
// without them.
//
// Deterministic: one std::mt19937_64 seeded with `seed`, drawn in a fixed order
// (per sample: gyro noise xyz, accel noise xyz, gyro bias step xyz, accel bias step xyz).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "sim/trajectory.hpp"

namespace sim {

struct ImuNoise {
  double acc_noise_density = 0.001865;   // m/s^2/sqrt(Hz)
  double acc_random_walk = 0.002;        // m/s^3/sqrt(Hz)
  double gyro_noise_density = 1.6968e-04;  // rad/s/sqrt(Hz)
  double gyro_random_walk = 1.9393e-05;    // rad/s^2/sqrt(Hz)
};

struct ImuOptions {
  double rate_hz = 400.0;
  bool noise = true;        // false: exact specific force and angular rate (biases stay at their initial values)
  uint64_t seed = 1;
  ImuNoise params;
  Eigen::Vector3d bias_acc0 = Eigen::Vector3d::Zero();   // m/s^2, initial accelerometer bias
  Eigen::Vector3d bias_gyro0 = Eigen::Vector3d::Zero();  // rad/s, initial gyroscope bias
  double bias_acc0_sigma = 0.0;   // m/s^2 per axis, >= 0: turn-on accelerometer bias drawn about bias_acc0
  double bias_gyro0_sigma = 0.0;  // rad/s per axis, >= 0: turn-on gyroscope bias drawn about bias_gyro0
  Eigen::Vector3d gravity = Eigen::Vector3d(0.0, 0.0, -9.81);  // m/s^2, world frame
  void validate() const;  // throws std::invalid_argument naming the field
};

struct ImuSample {
  double t = 0;      // s (exactly t0 + k / rate_hz)
  int64_t t_ns = 0;  // round(t * 1e9)
  Eigen::Vector3d acc = Eigen::Vector3d::Zero();        // m/s^2, body frame
  Eigen::Vector3d gyro = Eigen::Vector3d::Zero();       // rad/s, body frame
  Eigen::Vector3d bias_acc = Eigen::Vector3d::Zero();   // true biases of this sample
  Eigen::Vector3d bias_gyro = Eigen::Vector3d::Zero();
};

inline constexpr uint64_t kTurnOnSeedSalt = 0x9e3779b97f4a7c15ULL;

// The initial biases of a record under `opt` (turn-on draws included).
// Throws std::invalid_argument on invalid options.
void initial_biases(const ImuOptions& opt, Eigen::Vector3d* bias_acc, Eigen::Vector3d* bias_gyro);

// Samples at t0 + k / rate_hz for k = 0, 1, ... while <= t1 (+1e-9 s).
// Throws std::invalid_argument on invalid options (ImuOptions::validate) or
// t1 < t0.
std::vector<ImuSample> simulate_imu(const Path& traj, double t0, double t1, const ImuOptions& opt = {});

// The noise-free measurement at a state (no bias, no noise).
void ideal_imu(const State& s, const Eigen::Vector3d& gravity, Eigen::Vector3d* acc, Eigen::Vector3d* gyro);

}  // namespace sim
