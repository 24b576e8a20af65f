// The simulator's command-line options, shared by `bitvio simulate` and the
// commands that run on a simulated sequence in memory (docs/simulator.md).
#pragma once

#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "dataset/euroc.hpp"
#include "sim/sequence.hpp"
#include "sim/suite.hpp"

namespace bitvio_cli {

struct SimArgs {
  std::string trajectory = "circle";
  std::string real_imu;  // EuRoC folder: real-IMU mode along its ground truth
  double duration = 0;   // s; 0: the path's own duration (4 s for the analytic kinds)
  double fps = 300.0, imu_rate = 400.0, time_scale = 1.0;
  uint64_t seed = 1, texture_seed = 1, gain_seed = 1;
  bool no_imu_noise = false;
  double turn_on_acc_bias = 0, turn_on_gyro_bias = 0;  // m/s^2, rad/s per axis
  std::vector<std::string> texture_images;
  double texture_share = 0.5;
  double blur_exposure = 0;
  int blur_samples = 8;
  double gain_amplitude = 0, gain_period = 3.0, gain_steps = 0, gain_step_interval = 0.5;
};

inline void add_sim_options(CLI::App* c, SimArgs& a) {
  c->add_option("--trajectory", a.trajectory,
                "circle | straight | curve | zigzag | A..H | kinds joined by '+' | file:PATH (TUM or EuRoC) (default circle)");
  c->add_option("--real-imu", a.real_imu, "EuRoC folder with imu0 and ground truth: its measured IMU, images along its flight")
      ->type_name("DIR");
  c->add_option("--duration", a.duration, "seconds (default: the whole path; 4 for the analytic kinds)");
  c->add_option("--time-scale", a.time_scale, "file: trajectories played this many times slower (default 1)");
  c->add_option("--fps", a.fps, "camera rate [Hz] (default 300)");
  c->add_option("--imu-rate", a.imu_rate, "IMU rate [Hz] (default 400)");
  c->add_option("--seed", a.seed, "IMU noise seed (default 1)");
  c->add_flag("--no-imu-noise", a.no_imu_noise, "exact IMU (no white noise, no bias walk)");
  c->add_option("--turn-on-acc-bias", a.turn_on_acc_bias,
                "std of the accelerometer's initial bias per axis [m/s^2], drawn from the IMU seed (default 0)");
  c->add_option("--turn-on-gyro-bias", a.turn_on_gyro_bias,
                "std of the gyroscope's initial bias per axis [rad/s], drawn from the IMU seed (default 0)");
  c->add_option("--texture-seed", a.texture_seed, "seed of the room's procedural textures (default 1)");
  c->add_option("--texture-image", a.texture_images, "image file shown on wall posters (repeatable)")->type_name("FILE");
  c->add_option("--texture-share", a.texture_share, "share of posters showing an image (default 0.5)");
  c->add_option("--blur-exposure", a.blur_exposure, "motion blur: exposure time [s], at most 1/fps (default 0: none)");
  c->add_option("--blur-samples", a.blur_samples, "renders averaged per blurred frame (default 8)");
  c->add_option("--gain-amplitude", a.gain_amplitude, "exposure change: relative sinusoid amplitude (default 0)");
  c->add_option("--gain-period", a.gain_period, "exposure change: sinusoid period [s] (default 3)");
  c->add_option("--gain-steps", a.gain_steps, "exposure change: log-gain std of random steps (default 0)");
  c->add_option("--gain-step-interval", a.gain_step_interval, "exposure change: seconds between steps (default 0.5)");
  c->add_option("--gain-seed", a.gain_seed, "seed of the exposure steps (default 1)");
}

// The synthetic IMU the options describe (--no-imu-noise: the exact IMU,
// no bias at all).
inline sim::ImuOptions imu_options(const SimArgs& a) {
  sim::ImuOptions o;
  o.rate_hz = a.imu_rate;
  o.seed = a.seed;
  o.noise = !a.no_imu_noise;
  if (o.noise) {
    o.bias_acc0_sigma = a.turn_on_acc_bias;
    o.bias_gyro0_sigma = a.turn_on_gyro_bias;
  }
  return o;
}

// Builds the sequence the options describe. Throws std::exception with a
// message naming the option or file.
inline sim::Sequence make_sequence(const SimArgs& a) {
  sim::SequenceOptions o;
  o.fps = a.fps;
  o.imu = imu_options(a);
  o.textures.seed = a.texture_seed;
  o.textures.image_share = a.texture_share;
  for (const std::string& f : a.texture_images) o.textures.images.push_back(dataset::load_grey(f));
  o.blur_exposure_s = a.blur_exposure;
  o.blur_samples = a.blur_samples;
  o.gain_amplitude = a.gain_amplitude;
  o.gain_period_s = a.gain_period;
  o.gain_step_sigma = a.gain_steps;
  o.gain_step_interval_s = a.gain_step_interval;
  o.gain_seed = a.gain_seed;
  if (!(a.duration >= 0) || !std::isfinite(a.duration)) throw std::invalid_argument("--duration must be >= 0");
  if (!(a.turn_on_acc_bias >= 0) || !std::isfinite(a.turn_on_acc_bias))
    throw std::invalid_argument("--turn-on-acc-bias must be finite and >= 0 (m/s^2)");
  if (!(a.turn_on_gyro_bias >= 0) || !std::isfinite(a.turn_on_gyro_bias))
    throw std::invalid_argument("--turn-on-gyro-bias must be finite and >= 0 (rad/s)");
  sim::SplineOptions spline;
  spline.time_scale = a.time_scale;
  spline.validate();
  if (!a.real_imu.empty()) {
    if (a.turn_on_acc_bias > 0 || a.turn_on_gyro_bias > 0)  // the measured IMU has its own biases
      throw std::invalid_argument("--turn-on-acc-bias and --turn-on-gyro-bias apply to the synthetic IMU, not to --real-imu");
    o.duration_s = a.duration;  // 0: the whole ground truth
    return sim::real_imu_sequence(a.real_imu, o, spline);
  }
  if (a.time_scale != 1.0 && a.trajectory.rfind("file:", 0) != 0)
    throw std::invalid_argument("--time-scale applies to file: trajectories only");
  std::shared_ptr<const sim::Path> path;
  try {
    path = sim::path_from_spec(a.trajectory, spline);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("--trajectory " + a.trajectory + ": " + e.what());
  }
  if (a.duration > path->duration() + 1e-9)
    throw std::invalid_argument("--duration " + std::to_string(a.duration) + " s exceeds the trajectory's " +
                                std::to_string(path->duration()) + " s");
  o.duration_s = a.duration > 0 ? a.duration : std::isfinite(path->duration()) ? path->duration() : 4.0;
  return sim::Sequence(path, o);
}

}  // namespace bitvio_cli
