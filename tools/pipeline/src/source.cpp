#include "pipeline/source.hpp"

#include <filesystem>

namespace pipeline {
namespace {

// Moves the samples of [*pos, ...) with stamps <= t_ns into `out`, and peeks
// at the next one. `stamp` and `convert` adapt the source's sample type.
template <class Sample, class Convert>
void take_imu(const std::vector<Sample>& all, size_t* pos, int64_t t_ns, SourceFrame& f, const Convert& convert) {
  f.imu.clear();
  while (*pos < all.size() && all[*pos].t_ns <= t_ns) f.imu.push_back(convert(all[(*pos)++]));
  f.imu_next.reset();
  if (*pos < all.size()) f.imu_next = convert(all[*pos]);
}

fusion::ImuSample from_sim(const sim::ImuSample& s) { return fusion::ImuSample{s.t_ns, s.acc, s.gyro}; }
fusion::ImuSample from_euroc(const dataset::ImuSample& s) { return fusion::ImuSample{s.t_ns, s.accel_m_s2, s.gyro_rad_s}; }

}  // namespace

bool SimSource::next(SourceFrame& f) {
  if (!seq_.next(frame_)) return false;
  f.t_ns = frame_.t_ns;
  f.image = frame_.image;
  f.gt_T_w_c = frame_.T_w_c;
  take_imu(seq_.imu(), &imu_pos_, f.t_ns, f, from_sim);
  return true;
}

std::optional<ImuInfo> SimSource::imu() const {
  const sim::SequenceOptions& o = seq_.options();
  ImuInfo i;
  i.q_i_c = o.extrinsics.q_b_c;  // the simulator's body is the IMU
  i.p_i_c = o.extrinsics.p_b_c;
  i.noise.acc_noise_density = o.imu.params.acc_noise_density;
  i.noise.acc_random_walk = o.imu.params.acc_random_walk;
  i.noise.gyro_noise_density = o.imu.params.gyro_noise_density;
  i.noise.gyro_random_walk = o.imu.params.gyro_random_walk;
  i.gravity_w = o.imu.gravity;
  i.rate_hz = o.imu.rate_hz;
  return i;
}

EurocSource::EurocSource(const std::string& root, const dataset::ReadOptions& read) : seq_(dataset::read_euroc(root, read)) {
  const dataset::CameraCalibration& cal = seq_.require_camera();
  const dataset::SensorFit fit = dataset::make_fit(cal.camera.width, cal.camera.height);
  camera_ = dataset::fit_camera(cal.camera, fit);
  T_b_c_.p_b_c = cal.T_b_c.topRightCorner<3, 1>();
  T_b_c_.q_b_c = Eigen::Quaterniond(Eigen::Matrix3d(cal.T_b_c.topLeftCorner<3, 3>())).normalized();
  stream_ = std::make_unique<dataset::ImageStream>(seq_.require_images(), fit);
  name_ = std::filesystem::path(root).filename().string();
  if (name_ == "mav0" || name_.empty()) name_ = std::filesystem::path(root).parent_path().filename().string();
}

bool EurocSource::next(SourceFrame& f) {
  std::optional<dataset::Frame> fr = stream_->next();
  if (!fr) return false;
  f.t_ns = fr->t_ns;
  f.image = std::move(fr->image);
  f.gt_T_w_c.reset();
  const auto& gt = seq_.ground_truth;
  while (gt_pos_ + 1 < gt.size() && gt[gt_pos_ + 1].t_ns <= f.t_ns) ++gt_pos_;
  if (gt_pos_ + 1 < gt.size() && gt[gt_pos_].t_ns <= f.t_ns && gt[gt_pos_ + 1].t_ns - gt[gt_pos_].t_ns <= 50'000'000) {
    const auto& a = gt[gt_pos_];
    const auto& b = gt[gt_pos_ + 1];
    const double u = static_cast<double>(f.t_ns - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
    eval::Pose T_w_b;
    T_w_b.t_ns = f.t_ns;
    T_w_b.p_w_b = (1 - u) * a.p_w_b + u * b.p_w_b;
    T_w_b.q_w_b = a.q_w_b.slerp(u, b.q_w_b);
    f.gt_T_w_c = sim::camera_pose(T_w_b, T_b_c_);
  }
  take_imu(seq_.imu, &imu_pos_, f.t_ns, f, from_euroc);
  return true;
}

std::optional<ImuInfo> EurocSource::imu() const {
  if (seq_.imu.empty()) return std::nullopt;
  const dataset::ImuNoise n = seq_.imu_noise ? *seq_.imu_noise : dataset::default_imu_noise(seq_.imu);
  // T_i_c = T_b_i^-1 T_b_c (EuRoC's imu0 has T_BS = identity; honoured anyway).
  const Eigen::Matrix3d R_b_i = n.T_b_i.topLeftCorner<3, 3>();
  const Eigen::Vector3d p_b_i = n.T_b_i.topRightCorner<3, 1>();
  ImuInfo i;
  i.q_i_c = Eigen::Quaterniond(R_b_i.transpose() * T_b_c_.q_b_c.toRotationMatrix()).normalized();
  i.p_i_c = R_b_i.transpose() * (T_b_c_.p_b_c - p_b_i);
  i.noise.acc_noise_density = n.accel_noise_density;
  i.noise.acc_random_walk = n.accel_random_walk;
  i.noise.gyro_noise_density = n.gyro_noise_density;
  i.noise.gyro_random_walk = n.gyro_random_walk;
  i.rate_hz = n.rate_hz;
  return i;
}

}  // namespace pipeline
