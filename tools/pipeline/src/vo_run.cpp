#include "pipeline/vo_run.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <utility>

namespace pipeline {

void VoRunOptions::validate() const {
  front_end.validate();
  if (noise != "off" && noise != "device") throw std::invalid_argument("VoRunOptions: noise must be 'off' or 'device'");
  odometry.validate();
  if (!(std::isfinite(gyro_bias_sigma) && gyro_bias_sigma >= 0))
    throw std::invalid_argument("VoRunOptions: gyro_bias_sigma must be finite and >= 0 (rad/s)");
  gyro_limits.validate();
  stages.validate();
}

void GyroLimits::validate() const {
  auto pos = [](double v, const char* name) {
    if (!(std::isfinite(v) && v > 0)) throw std::invalid_argument(std::string("GyroLimits: ") + name + " must be finite and > 0");
  };
  pos(max_rate_rad_s, "max_rate_rad_s");
  pos(max_jump_rad_s, "max_jump_rad_s");
  pos(max_gap_s, "max_gap_s");
}

namespace {

bitvo::OdometryOptions with_camera(bitvo::OdometryOptions o, const dataset::PinholeRadTan& camera) {
  o.camera = camera;
  return o;
}

const VoRunOptions& validated(const VoRunOptions& o) {
  o.validate();
  return o;
}

}  // namespace

VoRunner::VoRunner(const dataset::PinholeRadTan& camera, const VoRunOptions& o, const std::optional<ImuInfo>& imu)
    : opt_(validated(o)), vo_(with_camera(o.odometry, camera)), imu_(imu) {
  if (opt_.gyro_aided && !imu_) throw std::invalid_argument("VoRunOptions: gyro_aided needs a source with an IMU");
}

std::optional<bitvo::RotationIncrement> VoRunner::gyro_increment(const SourceFrame& sf) {
  const std::optional<int64_t> t_prev = last_frame_ns_;
  const std::optional<fusion::ImuSample> held = last_imu_;
  last_frame_ns_ = sf.t_ns;
  for (const fusion::ImuSample& m : sf.imu)
    if (m.t_ns <= sf.t_ns && (!last_imu_ || m.t_ns >= last_imu_->t_ns)) last_imu_ = m;
  if (!t_prev) return std::nullopt;  // the first frame: nothing to integrate yet
  const std::optional<Eigen::Quaterniond> q =
      sf.t_ns > *t_prev ? integrate_gyro(held, sf.imu, sf.imu_next, *t_prev, sf.t_ns, gyro_bias_, opt_.gyro_limits)
                        : std::nullopt;
  if (!q) {
    ++r_.gyro_faults;
    return std::nullopt;
  }
  const double dt = static_cast<double>(sf.t_ns - *t_prev) * 1e-9;
  const double n = imu_->noise.gyro_noise_density, b = opt_.gyro_bias_sigma;
  bitvo::RotationIncrement inc;
  inc.q_cprev_c = (imu_->q_i_c.conjugate() * *q * imu_->q_i_c).normalized();
  inc.sigma_rad = std::sqrt(n * n * dt + b * b * dt * dt);
  return inc;
}

VoFrame VoRunner::process(const SensedFrame& sensed) {
  const SourceFrame& sf = sensed.source;
  VoFrame vf;
  vf.source_us = sensed.source_us;
  vf.frontend_us = sensed.frontend_us;
  vf.device_time_us = sensed.readout.cost.device_time_us;
  r_.source_s += sensed.source_us * 1e-6;
  const std::optional<bitvo::RotationIncrement> gyro = opt_.gyro_aided ? gyro_increment(sf) : std::nullopt;
  vf.stats = vo_.process(sensed.readout, gyro ? &*gyro : nullptr);
  if (vf.stats.gyro_prior) ++r_.gyro_frames;
  vf.gt_T_w_c = sf.gt_T_w_c;
  if (r_.frames == 0) t_first_ = sf.t_ns;
  ++r_.frames;
  host_us_.add(vf.stats.time_us);
  fe_us_.add(vf.frontend_us);
  switch (vf.stats.status) {
    case bitvo::TrackingStatus::Lost: ++r_.lost; break;
    case bitvo::TrackingStatus::BadFrame: ++r_.bad_frames; break;
    case bitvo::TrackingStatus::BadTimestamp: ++r_.bad_stamps; break;
    default: break;
  }
  if (vf.stats.pose_valid) {
    ++r_.tracked;
    if (!r_.initialised) r_.first_pose_s = static_cast<double>(sf.t_ns - t_first_) * 1e-9;
    r_.initialised = true;
    r_.estimate.push_back(eval::Pose{sf.t_ns, vf.stats.T_v_c.p, vf.stats.T_v_c.q});
  }
  r_.maps = std::max(r_.maps, vf.stats.map_id);
  // The truth of frames in stamp order only (a late frame's would break the
  // association, which needs increasing stamps; BIT-VO ignores such a frame).
  if (sf.gt_T_w_c && (r_.groundtruth.empty() || sf.gt_T_w_c->t_ns > r_.groundtruth.back().t_ns)) {
    r_.groundtruth.push_back(*sf.gt_T_w_c);
    if (last_gt_) r_.path_length_m += (sf.gt_T_w_c->p_w_b - *last_gt_).norm();
    last_gt_ = sf.gt_T_w_c->p_w_b;
  }
  return vf;
}

void VoRunner::reserve(size_t frames) {
  r_.estimate.reserve(frames);
  r_.groundtruth.reserve(frames);
}

VoRunResult VoRunner::take_result() {
  VoRunResult r = std::move(r_);
  r_ = VoRunResult{};
  r.median_host_us = host_us_.median();
  r.median_frontend_us = fe_us_.median();
  r.pipelined = opt_.stages.pipelined;
  r.ate_sim3 = try_evaluate(r.groundtruth, r.estimate, eval::Alignment::Sim3);
  return r;
}

void drop_series(eval::EvalResult* e) {
  // swap with empties: clear() alone would keep the capacity
  std::vector<double>().swap(e->t_s);
  std::vector<double>().swap(e->ate_trans_series);
  eval::Trajectory().swap(e->est_aligned);
  eval::Trajectory().swap(e->gt_associated);
}

std::optional<eval::EvalResult> try_evaluate(const eval::Trajectory& gt, const eval::Trajectory& est, eval::Alignment a) {
  if (est.size() < 3 || gt.size() < 3) return std::nullopt;
  eval::EvalOptions eo;
  eo.align = a;
  eo.t_max_diff_s = 1e-4;  // the same frame stamps on both sides
  try {
    eval::EvalResult r = eval::evaluate(gt, est, eo);
    if (r.pairs < 3) return std::nullopt;
    return r;
  } catch (const std::exception&) {
    return std::nullopt;  // degenerate (e.g. all poses at one point): reported as no figure
  }
}

std::optional<Eigen::Quaterniond> integrate_gyro(const std::optional<fusion::ImuSample>& held,
                                                 const std::vector<fusion::ImuSample>& samples,
                                                 const std::optional<fusion::ImuSample>& next, int64_t t0_ns,
                                                 int64_t t1_ns, const Eigen::Vector3d& bias, const GyroLimits& limits) {
  auto usable = [&](const fusion::ImuSample& m) { return m.gyro.allFinite() && m.gyro.norm() <= limits.max_rate_rad_s; };
  auto jumps = [&](const fusion::ImuSample& m, const fusion::ImuSample& before) {
    return (m.gyro - before.gyro).norm() > limits.max_jump_rad_s;
  };
  const auto max_gap_ns = static_cast<int64_t>(limits.max_gap_s * 1e9);
  if (!held || !usable(*held) || held->t_ns > t0_ns || t1_ns < t0_ns) return std::nullopt;
  // The knots of the rate: held, the samples in (t0, t1], then next.
  std::vector<const fusion::ImuSample*> knots = {&*held};
  for (const fusion::ImuSample& m : samples) {
    if (m.t_ns <= knots.back()->t_ns || m.t_ns > t1_ns) continue;  // stale or later: not in (t0, t1]
    if (!usable(m) || jumps(m, *knots.back())) return std::nullopt;
    knots.push_back(&m);
  }
  const bool have_next = next && next->t_ns > knots.back()->t_ns && usable(*next) && !jumps(*next, *knots.back());
  if (have_next) knots.push_back(&*next);
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  for (size_t k = 0; k < knots.size(); ++k) {
    const int64_t a = knots[k]->t_ns;
    const int64_t b = k + 1 < knots.size() ? knots[k + 1]->t_ns : std::max(a, t1_ns);  // the last rate is held
    const int64_t lo = std::max(a, t0_ns), hi = std::min(b, t1_ns);
    if (hi <= lo) continue;
    if (b - a > max_gap_ns) return std::nullopt;  // no sample for too long: the rate is not known
    Eigen::Vector3d w = knots[k]->gyro;
    if (k + 1 < knots.size()) {  // the mean of the linear rate over [lo, hi]
      const double f = (0.5 * static_cast<double>(lo + hi) - static_cast<double>(a)) / static_cast<double>(b - a);
      w += f * (knots[k + 1]->gyro - knots[k]->gyro);
    }
    q = q * bitvo::exp_so3((w - bias) * (static_cast<double>(hi - lo) * 1e-9));
  }
  return q.normalized();
}

VoRunResult run_vo(FrameSource& src, const VoRunOptions& o, const std::function<void(const VoFrame&)>& on_frame) {
  const auto wall0 = std::chrono::steady_clock::now();
  VoRunner runner(src.camera(), o, src.imu());
  SensorStage sensor(src.camera(), o.front_end, o.noise);
  runner.reserve(src.size());
  for_each_sensed(src, sensor, o.stages, [&](const SensedFrame& sensed) {
    const VoFrame vf = runner.process(sensed);
    if (on_frame) on_frame(vf);
  });
  VoRunResult r = runner.take_result();
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return r;
}

}  // namespace pipeline
