// The real-IMU mode of the simulator (sim/sequence.hpp: real_imu_sequence).
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "dataset/euroc.hpp"
#include "sim/sequence.hpp"

namespace sim {

Sequence real_imu_sequence(const std::string& euroc_root, SequenceOptions opt, const SplineOptions& spline) {
  if (spline.time_scale != 1.0)
    throw std::invalid_argument("real-IMU mode: time_scale must be 1 (a measured IMU cannot be played at another speed)");
  const dataset::EurocSequence seq = dataset::read_euroc(euroc_root);
  const std::vector<dataset::GroundTruthState>& gt = seq.require_ground_truth();
  const std::vector<dataset::ImuSample>& raw = seq.require_imu();
  if (raw.size() < 2) throw std::invalid_argument(euroc_root + ": the IMU has fewer than 2 samples");

  eval::Trajectory poses;
  poses.reserve(gt.size());
  for (const dataset::GroundTruthState& g : gt) poses.push_back(eval::Pose{g.t_ns, g.p_w_b, g.q_w_b});
  SplineOptions so = spline;
  so.orientation = SplineOrientation::FromSamples;
  auto path = std::make_shared<const SplinePath>(poses, so);
  const int64_t t0 = path->t0_ns();

  // Frames only where both the flight's ground truth and the IMU exist.
  const double imu_end = static_cast<double>(raw.back().t_ns - t0) * 1e-9;
  if (imu_end <= 0) throw std::invalid_argument(euroc_root + ": the IMU ends before the ground truth starts");
  const double span = std::min(path->duration(), imu_end);
  if (opt.duration_s <= 0) opt.duration_s = span;
  if (opt.duration_s > span + 1e-9)
    throw std::invalid_argument("duration " + std::to_string(opt.duration_s) + " s exceeds the " + std::to_string(span) +
                                " s covered by both the ground truth and the IMU of " + euroc_root);
  const dataset::ImuNoise noise = seq.filter_imu_noise();  // the stated figures, raised to the recording's vibration
  opt.imu.rate_hz = noise.rate_hz;
  opt.imu.params.gyro_noise_density = noise.gyro_noise_density;
  opt.imu.params.gyro_random_walk = noise.gyro_random_walk;
  opt.imu.params.acc_noise_density = noise.accel_noise_density;
  opt.imu.params.acc_random_walk = noise.accel_random_walk;

  std::vector<ImuSample> imu;
  size_t j = 0;
  for (const dataset::ImuSample& r : raw) {
    ImuSample m;
    m.t_ns = r.t_ns;
    m.t = static_cast<double>(r.t_ns - t0) * 1e-9;
    m.acc = r.accel_m_s2;
    m.gyro = r.gyro_rad_s;
    while (j + 1 < gt.size() && std::llabs(gt[j + 1].t_ns - r.t_ns) <= std::llabs(gt[j].t_ns - r.t_ns)) ++j;
    m.bias_acc = gt[j].bias_accel;
    m.bias_gyro = gt[j].bias_gyro;
    imu.push_back(m);
  }
  return Sequence(path, std::move(imu), t0, opt);
}

}  // namespace sim
