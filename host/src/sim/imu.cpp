#include "sim/imu.hpp"

#include <cmath>
#include <random>
#include <stdexcept>

namespace sim {

void ideal_imu(const State& s, const Eigen::Vector3d& gravity, Eigen::Vector3d* acc, Eigen::Vector3d* gyro) {
  *acc = s.q_w_b.toRotationMatrix().transpose() * (s.a_w - gravity);
  *gyro = s.omega_b;
}

void ImuOptions::validate() const {
  if (!(rate_hz > 0) || !std::isfinite(rate_hz)) throw std::invalid_argument("sim::ImuOptions: rate_hz must be > 0");
  auto valid = [](double v) { return v >= 0 && std::isfinite(v); };
  if (!valid(bias_acc0_sigma)) throw std::invalid_argument("sim::ImuOptions: bias_acc0_sigma must be finite and >= 0 (m/s^2)");
  if (!valid(bias_gyro0_sigma)) throw std::invalid_argument("sim::ImuOptions: bias_gyro0_sigma must be finite and >= 0 (rad/s)");
}

void initial_biases(const ImuOptions& opt, Eigen::Vector3d* bias_acc, Eigen::Vector3d* bias_gyro) {
  opt.validate();
  *bias_acc = opt.bias_acc0;
  *bias_gyro = opt.bias_gyro0;
  if (opt.bias_acc0_sigma == 0 && opt.bias_gyro0_sigma == 0) return;
  std::mt19937_64 rng(opt.seed ^ kTurnOnSeedSalt);
  std::normal_distribution<double> N01(0.0, 1.0);
  for (int i = 0; i < 3; ++i) (*bias_acc)[i] += opt.bias_acc0_sigma * N01(rng);
  for (int i = 0; i < 3; ++i) (*bias_gyro)[i] += opt.bias_gyro0_sigma * N01(rng);
}

std::vector<ImuSample> simulate_imu(const Path& traj, double t0, double t1, const ImuOptions& opt) {
  opt.validate();
  if (!(t1 >= t0)) throw std::invalid_argument("sim::simulate_imu: t1 < t0");
  const double dt = 1.0 / opt.rate_hz;
  const auto n = static_cast<size_t>(std::floor((t1 - t0) * opt.rate_hz + 1e-9 * opt.rate_hz)) + 1;
  std::mt19937_64 rng(opt.seed);
  std::normal_distribution<double> N01(0.0, 1.0);
  auto draw = [&]() { return Eigen::Vector3d(N01(rng), N01(rng), N01(rng)); };
  const double sg = opt.params.gyro_noise_density / std::sqrt(dt);
  const double sa = opt.params.acc_noise_density / std::sqrt(dt);
  const double rg = opt.params.gyro_random_walk * std::sqrt(dt);
  const double ra = opt.params.acc_random_walk * std::sqrt(dt);
  Eigen::Vector3d ba, bg;
  initial_biases(opt, &ba, &bg);
  std::vector<ImuSample> out;
  out.reserve(n);
  for (size_t k = 0; k < n; ++k) {
    ImuSample m;
    m.t = t0 + static_cast<double>(k) * dt;
    m.t_ns = static_cast<int64_t>(std::llround(m.t * 1e9));
    ideal_imu(traj.at(m.t), opt.gravity, &m.acc, &m.gyro);
    m.bias_acc = ba;
    m.bias_gyro = bg;
    m.acc += ba;
    m.gyro += bg;
    if (opt.noise) {
      m.gyro += sg * draw();
      m.acc += sa * draw();
      bg += rg * draw();
      ba += ra * draw();
    }
    out.push_back(m);
  }
  return out;
}

}  // namespace sim
