#include "sim/sequence.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>

namespace sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRoomMargin = 0.3;  // m: the camera keeps at least this from the walls

const SequenceOptions& validated(const SequenceOptions& o) {
  o.validate();
  return o;
}

std::shared_ptr<const Path> checked(std::shared_ptr<const Path> p, const SequenceOptions& o) {
  if (!p) throw std::invalid_argument("sim::Sequence: no path");
  if (o.duration_s > p->duration() + 1e-9)
    throw std::invalid_argument("SequenceOptions: duration_s " + std::to_string(o.duration_s) +
                                " s exceeds the path's " + std::to_string(p->duration()) + " s");
  return p;
}

}  // namespace

void SequenceOptions::validate() const {
  auto positive = [](double v) { return v > 0 && std::isfinite(v); };
  if (!positive(duration_s)) throw std::invalid_argument("SequenceOptions: duration_s must be > 0");
  if (!positive(fps)) throw std::invalid_argument("SequenceOptions: fps must be > 0");
  imu.validate();
  if (!(blur_exposure_s >= 0) || blur_exposure_s > 1.0 / fps + 1e-12)
    throw std::invalid_argument("SequenceOptions: blur_exposure_s must be in [0, 1 / fps]");
  if (blur_samples < 1) throw std::invalid_argument("SequenceOptions: blur_samples must be >= 1");
  if (!(gain_amplitude >= 0 && gain_amplitude < 1)) throw std::invalid_argument("SequenceOptions: gain_amplitude must be in [0, 1)");
  if (!positive(gain_period_s)) throw std::invalid_argument("SequenceOptions: gain_period_s must be > 0");
  if (!(gain_step_sigma >= 0) || !std::isfinite(gain_step_sigma))
    throw std::invalid_argument("SequenceOptions: gain_step_sigma must be >= 0");
  if (!positive(gain_step_interval_s)) throw std::invalid_argument("SequenceOptions: gain_step_interval_s must be > 0");
  if (camera.width <= 0 || camera.height <= 0) throw std::invalid_argument("SequenceOptions: camera size must be positive");
  textures.validate();
}

Room room_for(const Path& path, double duration_s, const CameraExtrinsics& ext, const Room& room, bool fit) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
  double t_out = -1;
  Eigen::Vector3d p_out = Eigen::Vector3d::Zero();
  const int n = std::max(2, static_cast<int>(std::ceil(duration_s * 100.0)) + 1);  // every 10 ms
  for (int i = 0; i < n; ++i) {
    const double t = duration_s * i / (n - 1);
    const Eigen::Vector3d p = camera_pose(path.at(t).pose(), ext).p_w_b;
    if (!p.allFinite()) throw std::invalid_argument("sim: the path is not finite at t = " + std::to_string(t) + " s");
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
    const bool inside = p.x() > room.x_min + kRoomMargin && p.x() < room.x_max - kRoomMargin &&
                        p.y() > room.y_min + kRoomMargin && p.y() < room.y_max - kRoomMargin &&
                        p.z() > room.z_min + kRoomMargin && p.z() < room.z_max - kRoomMargin;
    if (!inside && t_out < 0) {
      t_out = t;
      p_out = p;
    }
  }
  if (t_out < 0) return room;
  if (!fit)
    throw std::invalid_argument("sim: the camera leaves the room at t = " + std::to_string(t_out) + " s (position " +
                                std::to_string(p_out.x()) + ", " + std::to_string(p_out.y()) + ", " +
                                std::to_string(p_out.z()) + " m)");
  Room r;
  r.x_min = lo.x() - 2.0;
  r.x_max = hi.x() + 2.0;
  r.y_min = lo.y() - 2.0;
  r.y_max = hi.y() + 2.0;
  r.z_min = lo.z() - 1.0;
  r.z_max = hi.z() + 1.5;
  return r;
}

Sequence::Sequence(std::shared_ptr<const Path> path, const SequenceOptions& opt, bool real, int64_t t0_ns)
    : path_(checked(std::move(path), validated(opt))),
      opt_(opt),
      real_imu_(real),
      t0_ns_(t0_ns),
      renderer_(room_for(*path_, opt.duration_s, opt.extrinsics, opt.room, opt.fit_room), opt.camera, opt.textures) {
  frames_ = static_cast<size_t>(std::floor(opt_.duration_s * opt_.fps + 1e-9)) + 1;
  if (opt_.gain_step_sigma > 0) {
    std::mt19937_64 rng(opt_.gain_seed);
    std::normal_distribution<double> N(0.0, opt_.gain_step_sigma);
    const auto steps = static_cast<size_t>(std::floor(opt_.duration_s / opt_.gain_step_interval_s)) + 1;
    for (size_t i = 0; i < steps; ++i) step_gain_.push_back(i == 0 ? 1.0 : std::exp(N(rng)));
  }
}

Sequence::Sequence(std::shared_ptr<const Path> path, const SequenceOptions& opt) : Sequence(std::move(path), opt, false, 0) {
  imu_ = simulate_imu(*path_, 0.0, opt_.duration_s, opt_.imu);
}

Sequence::Sequence(std::shared_ptr<const Path> path, std::vector<ImuSample> imu, int64_t t0_ns, const SequenceOptions& opt)
    : Sequence(std::move(path), opt, true, t0_ns) {
  for (ImuSample& m : imu)
    if (m.t >= -1e-12 && m.t <= opt_.duration_s + 1e-12) imu_.push_back(std::move(m));
  if (imu_.empty()) throw std::invalid_argument("sim::Sequence: no IMU sample within [0, duration]");
}

int64_t Sequence::stamp(double t) const { return t0_ns_ + static_cast<int64_t>(std::llround(t * 1e9)); }

double Sequence::gain(double t) const {
  double g = 1.0 + opt_.gain_amplitude * std::sin(2.0 * kPi * t / opt_.gain_period_s);
  if (!step_gain_.empty()) {
    const auto i = std::min(step_gain_.size() - 1, static_cast<size_t>(std::max(0.0, std::floor(t / opt_.gain_step_interval_s))));
    g *= step_gain_[i];
  }
  return g;
}

bool Sequence::next(SimFrame& f) {
  if (next_ >= frames_) return false;
  f.index = next_;
  f.t = static_cast<double>(next_) / opt_.fps;
  f.t_ns = stamp(f.t);
  f.T_w_b = path_->at(f.t).pose();
  f.T_w_b.t_ns = f.t_ns;
  f.T_w_c = camera_pose(f.T_w_b, opt_.extrinsics);
  f.gain = gain(f.t);
  const double E = opt_.blur_exposure_s;
  if (E == 0 && f.gain == 1.0) {
    renderer_.render(f.T_w_c.p_w_b, f.T_w_c.q_w_b, f.image);
  } else {
    const int n = E > 0 ? opt_.blur_samples : 1;
    const double a = std::max(0.0, f.t - 0.5 * E), b = std::min(opt_.duration_s, f.t + 0.5 * E);
    acc_.assign(static_cast<size_t>(opt_.camera.width) * static_cast<size_t>(opt_.camera.height), 0.0f);
    for (int i = 0; i < n; ++i) {
      const double ts = E > 0 ? a + (b - a) * (i + 0.5) / n : f.t;
      const eval::Pose c = camera_pose(path_->at(ts).pose(), opt_.extrinsics);
      renderer_.accumulate(c.p_w_b, c.q_w_b, static_cast<float>(f.gain / n), acc_);
    }
    f.image.rows = opt_.camera.height;
    f.image.cols = opt_.camera.width;
    f.image.data.resize(acc_.size());
    for (size_t i = 0; i < acc_.size(); ++i)
      f.image.data[i] = static_cast<uint8_t>(std::clamp(acc_[i] + 0.5f, 0.0f, 255.0f));
  }
  ++next_;
  return true;
}

std::vector<TruthSample> Sequence::ground_truth() const {
  std::vector<TruthSample> out;
  out.reserve(imu_.size());
  for (const ImuSample& m : imu_) {
    TruthSample s;
    s.t_ns = m.t_ns;
    s.state = path_->at(std::clamp(m.t, 0.0, opt_.duration_s));
    s.bias_acc = m.bias_acc;
    s.bias_gyro = m.bias_gyro;
    out.push_back(s);
  }
  return out;
}

double Sequence::path_length_m() const {
  const int n = std::max(2, static_cast<int>(std::ceil(opt_.duration_s * 1000.0)) + 1);
  double L = 0;
  Eigen::Vector3d last = path_->at(0).p_w_b;
  for (int i = 1; i < n; ++i) {
    const Eigen::Vector3d p = path_->at(opt_.duration_s * i / (n - 1)).p_w_b;
    L += (p - last).norm();
    last = p;
  }
  return L;
}

}  // namespace sim
