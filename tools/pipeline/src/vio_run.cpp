#include "pipeline/vio_run.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <numbers>
#include <random>
#include <stdexcept>
#include <utility>
#include <vector>

#include "fusion/relative.hpp"
#include "fusion/so3.hpp"

namespace pipeline {

fusion::EkfOptions bitvo_ekf_options() {
  fusion::EkfOptions o;
  o.scale_random_walk = 0.1;
  return o;
}

fusion::ViAlignOptions bitvo_align_options() {
  fusion::ViAlignOptions o;
  o.vo_sigma_p_m = 5e-3;
  return o;
}

const char* to_string(VioMode m) { return m == VioMode::Relative ? "relative" : "absolute"; }

VioMode parse_vio_mode(const std::string& s) {
  if (s == "relative") return VioMode::Relative;
  if (s == "absolute") return VioMode::Absolute;
  throw std::invalid_argument("fusion mode must be 'relative' or 'absolute', not '" + s + "'");
}

const char* to_string(VioInit i) {
  switch (i) {
    case VioInit::None: return "none";
    case VioInit::Still: return "still start";
    case VioInit::Aligned: return "visual-inertial alignment";
  }
  return "?";
}

size_t VioWarnings::total() const {
  return imu_nonfinite + imu_out_of_order + imu_gaps + imu_spikes + vo_covariance_repaired + vo_covariance_rejected +
         vo_outliers + vo_gate_bypassed + vo_rejected + map_changes + scale_refits + scale_refit_fallbacks +
         filter_failures + frames_out_of_order;
}

void ImuCheckOptions::validate() const {
  auto pos = [](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v)) throw std::invalid_argument(std::string("ImuCheckOptions: ") + name + " must be > 0");
  };
  pos(max_acc_m_s2, "max_acc_m_s2");
  pos(max_gyro_rad_s, "max_gyro_rad_s");
  pos(max_acc_jump_m_s2, "max_acc_jump_m_s2");
  pos(max_gyro_jump_rad_s, "max_gyro_jump_rad_s");
  if (max_spike_run < 1) throw std::invalid_argument("ImuCheckOptions: max_spike_run must be >= 1");
}

void VioRunOptions::validate() const {
  vo.validate();
  ekf.validate();
  align.validate();
  imu_check.validate();
  vo_faults.validate();
  if (imu_noise) {
    try {
      imu_noise->validate();
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string("VioRunOptions: imu_noise: ") + e.what());
    }
  }
  auto pos = [](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v)) throw std::invalid_argument(std::string("VioRunOptions: ") + name + " must be > 0");
  };
  auto nonneg = [](double v, const char* name) {
    if (!(v >= 0) || !std::isfinite(v)) throw std::invalid_argument(std::string("VioRunOptions: ") + name + " must be >= 0");
  };
  pos(relative_interval_s, "relative_interval_s");
  nonneg(absolute_interval_s, "absolute_interval_s");
  pos(vo_covariance_scale, "vo_covariance_scale");
  pos(gyro_vo_covariance_scale, "gyro_vo_covariance_scale");
  nonneg(relative_scale_sigma, "relative_scale_sigma");
  nonneg(ambiguity_sigma_rad, "ambiguity_sigma_rad");
  if (!(output_smoothing_s >= 0) || !std::isfinite(output_smoothing_s))
    throw std::invalid_argument("VioRunOptions: output_smoothing_s must be >= 0");
  pos(still_window_s, "still_window_s");
  if (!(still_max_window_s >= still_window_s) || !std::isfinite(still_max_window_s))
    throw std::invalid_argument("VioRunOptions: still_max_window_s must be >= still_window_s");
  pos(still_onset_s, "still_onset_s");
  pos(still_onset_sigmas, "still_onset_sigmas");
  nonneg(still_guard_s, "still_guard_s");
  pos(scale_window_s, "scale_window_s");
  pos(min_scale_motion_m, "min_scale_motion_m");
  pos(max_dead_reckoning_s, "max_dead_reckoning_s");
  if (align_windows < 1) throw std::invalid_argument("VioRunOptions: align_windows must be >= 1");
  pos(align_agreement_sigmas, "align_agreement_sigmas");
  if (align_refute_poses < 0) throw std::invalid_argument("VioRunOptions: align_refute_poses must be >= 0");
  nonneg(scale_min_rel_sigma, "scale_min_rel_sigma");
  pos(scale_max_rel_sigma, "scale_max_rel_sigma");
  if (scale_refit_outliers < 0) throw std::invalid_argument("VioRunOptions: scale_refit_outliers must be >= 0");
  if (!(scale_refit_ratio > 1) || !std::isfinite(scale_refit_ratio))
    throw std::invalid_argument("VioRunOptions: scale_refit_ratio must be > 1");
  pos(scale_refit_min_motion_m, "scale_refit_min_motion_m");
  pos(scale_refit_timeout_s, "scale_refit_timeout_s");
  if (!(scale_refit_fallback_rel_sigma >= 0) || !std::isfinite(scale_refit_fallback_rel_sigma))
    throw std::invalid_argument("VioRunOptions: scale_refit_fallback_rel_sigma must be >= 0");
  pos(still_velocity_sigma, "still_velocity_sigma");
  pos(still_tilt_sigma, "still_tilt_sigma");
  pos(still_yaw_sigma, "still_yaw_sigma");
  pos(still_gyro_bias_sigma, "still_gyro_bias_sigma");
  pos(gyro_bias_sigma, "gyro_bias_sigma");
  pos(acc_bias_sigma, "acc_bias_sigma");
  pos(still_acc_bias_sigma, "still_acc_bias_sigma");
  pos(extrinsic_rotation_sigma, "extrinsic_rotation_sigma");
  pos(extrinsic_translation_sigma, "extrinsic_translation_sigma");
  nonneg(vo_latency_s, "vo_latency_s");
  if (vo_latency_s > 0) {
    if (mode != VioMode::Relative)
      throw std::invalid_argument("VioRunOptions: vo_latency_s > 0 needs the relative mode (absolute anchors at arrival)");
    if (!(vo_latency_s < ekf.buffer_s))
      throw std::invalid_argument("VioRunOptions: vo_latency_s must be below ekf.buffer_s (" +
                                  std::to_string(ekf.buffer_s) + " s): the filter's history must still hold the pose");
    if (!(vo_latency_s < scale_window_s))
      throw std::invalid_argument("VioRunOptions: vo_latency_s must be below scale_window_s");
  }
}

namespace {

using Eigen::Quaterniond;
using Eigen::Vector3d;
using fusion::ErrorIndex;
using fusion::MatrixEd;
using fusion::Matrix6d;

double seconds(int64_t ns) { return static_cast<double>(ns) * 1e-9; }

bool finite(const fusion::ImuSample& s) { return s.acc.allFinite() && s.gyro.allFinite(); }

// IMU screening (ImuCheckOptions): drops what cannot be used, replaces spikes.
class ImuScreen {
 public:
  ImuScreen(const ImuCheckOptions& o, double max_gap_s, VioWarnings* w) : o_(o), max_gap_s_(max_gap_s), w_(w) {}

  std::optional<fusion::ImuSample> check(const fusion::ImuSample& s) {
    if (!finite(s)) {
      ++w_->imu_nonfinite;
      return std::nullopt;
    }
    if (has_last_ && s.t_ns <= last_.t_ns) {
      ++w_->imu_out_of_order;
      return std::nullopt;
    }
    if (has_last_ && seconds(s.t_ns - last_.t_ns) > max_gap_s_) ++w_->imu_gaps;
    const bool out_of_range = s.acc.norm() > o_.max_acc_m_s2 || s.gyro.norm() > o_.max_gyro_rad_s;
    if (out_of_range || (jumps(s) && spike_run_ < o_.max_spike_run)) {
      ++w_->imu_spikes;
      ++spike_run_;
      if (!has_last_) return std::nullopt;  // nothing to hold yet (counted as a spike)
      last_.t_ns = s.t_ns;
      return last_;
    }
    spike_run_ = 0;
    last_ = s;
    has_last_ = true;
    return s;
  }
  // Whether s would pass as it is (no state change): used for the peeked sample.
  bool plausible(const fusion::ImuSample& s) const {
    return finite(s) && has_last_ && s.t_ns > last_.t_ns && s.acc.norm() <= o_.max_acc_m_s2 &&
           s.gyro.norm() <= o_.max_gyro_rad_s && !jumps(s);
  }
  bool has_last() const { return has_last_; }
  const fusion::ImuSample& last() const { return last_; }

 private:
  bool jumps(const fusion::ImuSample& s) const {
    return has_last_ && ((s.acc - last_.acc).norm() > o_.max_acc_jump_m_s2 || (s.gyro - last_.gyro).norm() > o_.max_gyro_jump_rad_s);
  }
  ImuCheckOptions o_;
  double max_gap_s_;
  VioWarnings* w_;
  bool has_last_ = false;
  fusion::ImuSample last_;
  int spike_run_ = 0;
};

}  // namespace

std::optional<Matrix6d> repair_pose_covariance(const Matrix6d& S, double scale, VioWarnings* w) {
  if (!S.allFinite()) {
    ++w->vo_covariance_rejected;
    return std::nullopt;
  }
  // Judged and repaired in units of each block's largest variance, C = D N D:
  // the translation is in map units, whose scale drifts by orders of magnitude
  // over a long run, so a floor relative to the raw matrix's largest
  // eigenvalue (a rotation's) would swamp a small map's translation.
  const Matrix6d Cs = scale * S;
  double s_t = Cs.diagonal().head<3>().cwiseAbs().maxCoeff(), s_r = Cs.diagonal().tail<3>().cwiseAbs().maxCoeff();
  if (!(s_t > 0)) s_t = s_r;
  if (!(s_r > 0)) s_r = s_t;
  if (!(s_t > 0)) s_t = s_r = 1;  // all zero: rejected below
  Eigen::Matrix<double, 6, 1> d;
  d << Eigen::Vector3d::Constant(std::sqrt(s_t)), Eigen::Vector3d::Constant(std::sqrt(s_r));
  Matrix6d N = d.cwiseInverse().asDiagonal() * Cs * d.cwiseInverse().asDiagonal();
  bool repaired = false;
  if ((N - N.transpose()).cwiseAbs().maxCoeff() > 1e-9 * std::max(N.cwiseAbs().maxCoeff(), 1e-300)) repaired = true;
  N = (0.5 * (N + N.transpose())).eval();  // eval: no aliasing of N with its transpose
  Eigen::SelfAdjointEigenSolver<Matrix6d> es(N);
  const double floor = 1e-9 * es.eigenvalues().maxCoeff();
  if (!(es.eigenvalues().minCoeff() > floor)) {
    if (!(es.eigenvalues().maxCoeff() > 0)) {  // nothing to keep: no information on the pose
      ++w->vo_covariance_rejected;
      return std::nullopt;
    }
    const Eigen::Matrix<double, 6, 1> ev = es.eigenvalues().cwiseMax(floor);
    N = es.eigenvectors() * ev.asDiagonal() * es.eigenvectors().transpose();
    N = (0.5 * (N + N.transpose())).eval();
    repaired = true;
  }
  if (!repaired) return (0.5 * (Cs + Cs.transpose())).eval();
  ++w->vo_covariance_repaired;
  Matrix6d C = d.asDiagonal() * N * d.asDiagonal();
  return (0.5 * (C + C.transpose())).eval();
}

namespace {

struct VoPose {
  int64_t t_ns = 0;
  Vector3d p;
  Quaterniond q;
  Matrix6d S;
  std::optional<eval::Pose> gt_T_w_c;  // the true camera at its frame (evaluation only)
};

// A VO pose beside the filter's camera pose at the same frame (lambda fit).
struct ScalePair {
  VoPose vo;
  eval::Pose T_w_c;
};

// A BIT-VO pose on its way to the filter (VioRunOptions::vo_latency_s), with
// what its own frame knew: the IMU sample after it (alignment) and the
// filter's camera pose then (scale fit; none if the filter had not started).
struct PendingPose {
  bitvo::FrameStats stats;
  std::optional<fusion::ImuSample> imu_next;
  std::optional<eval::Pose> T_w_c;
  std::optional<eval::Pose> gt_T_w_c;  // the true camera at its frame, if the source has it
};

class Vio {
 public:
  Vio(const VioRunOptions& o, const ImuInfo& imu) : o_(o), screen_(o.imu_check, o.ekf.max_imu_gap_s, &w_) {
    o_.ekf.imu = imu.noise;
    o_.ekf.gravity_w = imu.gravity_w;
    o_.align.q_i_c = imu.q_i_c;
    o_.align.p_i_c = imu.p_i_c + o.vo_faults.p_i_c_error;
    o_.align.gravity_w = imu.gravity_w;
    o_.align.imu = imu.noise;
    q_i_c_ = imu.q_i_c;
    p_i_c_ = o_.align.p_i_c;  // the calibration as given (a miscalibration fault included)
    o_.validate();
    ekf_ = fusion::Ekf(o_.ekf);
    imu_only_ = ekf_;
    latency_ns_ = static_cast<int64_t>(std::llround(o_.vo_latency_s * 1e9));
  }

  VioFrame step(const SourceFrame& sf, const VoFrame& vf) {
    const auto t0 = std::chrono::steady_clock::now();
    if (!t_first_) t_first_ = sf.t_ns;
    // A frame stamped not after the previous one came late (or its stamp is
    // wrong): the filter is past it, so it gets no pose (its IMU samples,
    // if any, are still screened and used).
    const bool late = last_frame_ns_ && sf.t_ns <= *last_frame_ns_;
    if (late) ++w_.frames_out_of_order;
    else last_frame_ns_ = sf.t_ns;
    for (const fusion::ImuSample& raw : sf.imu)
      if (std::optional<fusion::ImuSample> s = screen_.check(raw)) feed(*s);
    if (running_ && !late) to_frame_time(sf);

    VioFrame out;
    out.vo = vf;
    // The filter's camera at this frame before its updates: the pose's pair
    // for the scale fit, and the output's smoothing.
    const std::optional<eval::Pose> before =
        running_ && !late ? std::optional(camera(ekf_.state(), sf.t_ns)) : std::nullopt;
    if (vf.stats.pose_valid && !late) {
      std::optional<fusion::ImuSample> next;
      if (sf.imu_next && screen_.plausible(*sf.imu_next)) next = *sf.imu_next;
      pending_.push_back(PendingPose{vf.stats, next, before, vf.gt_T_w_c});
    }
    // Those that have arrived by this frame, in order (all of them at once
    // without latency: this frame's own pose).
    if (!late)
      while (!pending_.empty() && pending_.front().stats.t_ns + latency_ns_ <= sf.t_ns) {
        fuse(pending_.front(), sf, &out);
        pending_.pop_front();
      }
    if (running_ && !late) {
      out.valid = true;
      out.fusing = fusing_;
      out.lambda = ekf_.state().lambda;
      out.T_w_c_filter = camera(ekf_.state(), sf.t_ns);
      out.T_w_c = smooth(before, out.T_w_c_filter);
      out.T_w_c_imu_only = camera(imu_only_.state(), sf.t_ns);
    }
    out.filter_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
    return out;
  }

  // The poses still on their way when the sequence ends arrive after its
  // last frame: fused at their own times (counted in updates() and the
  // final state, in no frame's output).
  void finish() {
    if (pending_.empty()) return;
    SourceFrame end;
    end.t_ns = ekf_.state().t_ns;
    VioFrame scratch;
    for (; !pending_.empty(); pending_.pop_front()) fuse(pending_.front(), end, &scratch);
  }

  VioInit init() const { return init_; }
  const VioWarnings& warnings() const { return w_; }
  double filter_start_s() const { return filter_start_s_; }
  double still_window_s() const { return still_window_s_; }
  double fusion_start_s() const { return fusion_start_s_; }
  double lambda_initial() const { return lambda_initial_; }
  double lambda() const { return ekf_.state().lambda; }
  const Vector3d& gyro_bias() const { return ekf_.state().b_g; }  // zero until the filter starts
  const Vector3d& p_i_c_calibration() const { return p_i_c_; }
  const Vector3d& p_i_c() const { return ekf_.state().p_i_c; }
  Vector3d p_i_c_sigma() const {
    return ekf_.covariance().diagonal().segment<3>(ErrorIndex::p_ic).cwiseMax(0.0).cwiseSqrt();
  }
  size_t updates() const { return updates_; }
  std::optional<fusion::ViAlignStatus> align_status() const { return align_status_; }
  size_t realignments() const { return realignments_; }
  size_t align_disagreements() const { return align_disagreements_; }
  size_t alignments_refuted() const { return alignments_refuted_; }
  double mean_nis() const { return updates_ ? nis_sum_ / static_cast<double>(updates_) : 0.0; }
  RelativeNees relative_nees() const {
    RelativeNees n = nees_;
    if (n.poses > 0) {
      n.direction /= static_cast<double>(n.poses);
      n.rotation /= static_cast<double>(n.poses);
    }
    return n;
  }

 private:
  // The published camera: the filter's, plus the corrections of its updates
  // spread over output_smoothing_s. An update's jump (before -> now) goes
  // into the offset, which then decays exponentially, so the output is
  // continuous and converges to the filter's.
  eval::Pose smooth(const std::optional<eval::Pose>& before, const eval::Pose& now) {
    if (!(o_.output_smoothing_s > 0)) return now;
    if (smooth_t_ns_) {
      const double k = std::exp(-seconds(now.t_ns - *smooth_t_ns_) / o_.output_smoothing_s);
      off_p_ *= k;
      off_theta_ *= k;
    }
    smooth_t_ns_ = now.t_ns;
    if (before) {
      off_p_ += before->p_w_b - now.p_w_b;
      // q_now Exp(theta') = q_before Exp(theta): the output does not move at the update.
      off_theta_ = fusion::log_so3(now.q_w_b.conjugate() * before->q_w_b * fusion::exp_so3(off_theta_));
    } else {
      off_p_.setZero();
      off_theta_.setZero();
    }
    return eval::Pose{now.t_ns, now.p_w_b + off_p_, (now.q_w_b * fusion::exp_so3(off_theta_)).normalized()};
  }

  // The camera pose of a filter state (the state's own q_i_c estimate).
  eval::Pose camera(const fusion::NominalState& x, int64_t t_ns) const {
    return eval::Pose{t_ns, x.p_w_i + x.q_w_i * x.p_i_c, (x.q_w_i * x.q_i_c).normalized()};
  }

  void propagate(const fusion::ImuSample& s) {
    for (fusion::Ekf* f : {&ekf_, &imu_only_})
      if (f->propagate(s) == fusion::PredictStatus::NumericalFailure) ++w_.filter_failures;
  }

  // One screened IMU sample.
  void feed(const fusion::ImuSample& s) {
    recent_.push_back(s);
    const int64_t keep = static_cast<int64_t>((o_.align.min_duration_s + 2.0 * o_.align.keyframe_interval_s + 2.0) * 1e9);
    while (!recent_.empty() && s.t_ns - recent_.front().t_ns > keep) recent_.pop_front();
    if (running_) {
      propagate(s);
      if (still_min_ > 0) extend_still(s);
      return;
    }
    if (init_tried_still_) return;  // waiting for the visual-inertial alignment
    still_.push_back(s);
    if (seconds(s.t_ns - still_.front().t_ns) < o_.still_window_s) return;
    // The shortest window decides whether this is a still start at all; the
    // filter starts on it at once, so the published poses begin there.
    const fusion::GravityAlignment g = fusion::attitude_from_gravity(still_, o_.ekf.gravity_w);
    if (g.status != fusion::AlignStatus::Ok) {
      init_tried_still_ = true;
      still_.clear();
      return;
    }
    still_min_ = still_.size();
    start_still(g);
    propagate(s);  // primes the filters with the rates at their start
    extend_still(s);
  }

  // The still window grows while the IMU stays still. At a motion onset (or
  // still_max_window_s) the filters restart from the whole window's estimate
  // at its last sample and re-integrate the samples after it: the start's
  // pose and velocity are unchanged (at rest), its tilt and gyro bias better.
  void extend_still(const fusion::ImuSample& s) {
    if (s.t_ns != still_.back().t_ns) still_.push_back(s);
    size_t end = still_.size();  // the window is still_[0, end)
    if (seconds(s.t_ns - still_.front().t_ns) < o_.still_max_window_s) {
      const std::optional<size_t> onset = fusion::motion_onset(still_, o_.ekf.imu, o_.still_onset_s, o_.still_onset_sigmas);
      if (!onset) return;
      const int64_t t_end = still_[*onset].t_ns - static_cast<int64_t>(o_.still_guard_s * 1e9);
      end = *onset;
      while (end > still_min_ && still_[end - 1].t_ns > t_end) --end;
    }
    init_tried_still_ = true;
    std::vector<fusion::ImuSample> later(still_.begin() + static_cast<std::ptrdiff_t>(end), still_.end());
    still_.resize(end);
    const fusion::GravityAlignment g = fusion::attitude_from_gravity(still_, o_.ekf.gravity_w);
    // A longer window that fails the test the shortest one passed: keep the start.
    if (end > still_min_ && g.status == fusion::AlignStatus::Ok) {
      pause_fusion();  // nothing can have been fused from rest, but no pair may straddle the restart
      start_still(g);
      propagate(still_.back());
      for (const fusion::ImuSample& l : later) propagate(l);
    }
    still_.clear();
    still_.shrink_to_fit();
    still_min_ = 0;
  }

  // Starts (or, refining, restarts) both filters at the last sample of still_.
  void start_still(const fusion::GravityAlignment& g) {
    fusion::NominalState x;
    x.t_ns = still_.back().t_ns;
    x.q_w_i = g.q_w_i;
    x.b_g = g.b_g;
    x.b_a = g.b_a;
    x.q_i_c = q_i_c_;
    x.p_i_c = p_i_c_;
    still_window_s_ = seconds(still_.back().t_ns - still_.front().t_ns);
    start(x, still_covariance(g, still_window_s_), VioInit::Still);
  }

  static double sq(double v) { return v * v; }

  // The prior of a still start. While still, the accelerometer reads
  // f + b_a with f = R_w_i^T (-g_w). Along u = f / |f| the known |g_w|
  // gives b_a (GravityAlignment::b_a), to the noise of the window's mean
  // (floored at still_acc_bias_sigma). Across u a tilt error and the bias
  // are one unknown: with the attitude taken from the mean reading and no
  // bias across u, the true errors satisfy [f]x dtheta + db_a = 0, i.e.
  // dtheta = [u]x db_a / |f|. Left independent,
  // they would claim a world-acceleration error of |g| sigma_tilt from the
  // start (and wreck the first VO updates); coupled, the error appears only
  // as the body turns, as it does in reality. Added: the tilt left by the
  // accelerometer noise over the window, and the yaw (the gauge) about u.
  // The gyro bias is the mean rate, known to its noise over the window.
  MatrixEd still_covariance(const fusion::GravityAlignment& g, double window_s) const {
    MatrixEd P = base_covariance();
    const Vector3d f = g.q_w_i.conjugate() * (-o_.ekf.gravity_w);
    const Vector3d u = f.normalized();
    const Eigen::Matrix3d A = fusion::skew(u) / f.norm();
    const double T = std::max(window_s, 1e-3);
    const double acc_mean_noise = o_.ekf.imu.acc_noise_density / std::sqrt(T);
    const Eigen::Matrix3d uu = u * u.transpose();
    const Eigen::Matrix3d P_bb = sq(o_.acc_bias_sigma) * (Eigen::Matrix3d::Identity() - uu) +
                                 sq(std::max(acc_mean_noise, o_.still_acc_bias_sigma)) * uu;
    const double tilt_noise = acc_mean_noise / f.norm();
    P.block<3, 3>(ErrorIndex::p, ErrorIndex::p) = 1e-6 * Eigen::Matrix3d::Identity();
    P.block<3, 3>(ErrorIndex::v, ErrorIndex::v) = sq(o_.still_velocity_sigma) * Eigen::Matrix3d::Identity();
    P.block<3, 3>(ErrorIndex::theta, ErrorIndex::theta) = A * P_bb * A.transpose() +
                                                          sq(std::max(tilt_noise, o_.still_tilt_sigma)) * Eigen::Matrix3d::Identity() +
                                                          sq(o_.still_yaw_sigma) * u * u.transpose();
    P.block<3, 3>(ErrorIndex::theta, ErrorIndex::b_a) = A * P_bb;
    P.block<3, 3>(ErrorIndex::b_a, ErrorIndex::theta) = (A * P_bb).transpose();
    P.block<3, 3>(ErrorIndex::b_a, ErrorIndex::b_a) = P_bb;
    const double bg = std::max(o_.ekf.imu.gyro_noise_density / std::sqrt(T), o_.still_gyro_bias_sigma);
    P.block<3, 3>(ErrorIndex::b_g, ErrorIndex::b_g) = sq(bg) * Eigen::Matrix3d::Identity();
    return P;
  }

  // Biases, extrinsic rotation and the (unused until fitted) vision block.
  MatrixEd base_covariance() const {
    MatrixEd P = MatrixEd::Identity();
    P.block<3, 3>(ErrorIndex::b_g, ErrorIndex::b_g) *= sq(o_.gyro_bias_sigma);
    P.block<3, 3>(ErrorIndex::b_a, ErrorIndex::b_a) *= sq(o_.acc_bias_sigma);
    P.block<3, 3>(ErrorIndex::theta_ic, ErrorIndex::theta_ic) *= sq(o_.extrinsic_rotation_sigma);
    P.block<3, 3>(ErrorIndex::p_ic, ErrorIndex::p_ic) *= sq(o_.extrinsic_translation_sigma);
    return P;
  }

  void start(const fusion::NominalState& x, const MatrixEd& P, VioInit how) {
    if (ekf_.initialize(x, P) != fusion::InitStatus::Ok) {
      ++w_.filter_failures;
      return;
    }
    imu_only_ = ekf_;
    running_ = true;
    init_ = how;
    last_constrained_ns_ = x.t_ns;
    // A still start's restart keeps it: the published poses began at the first.
    if (filter_start_s_ < 0) filter_start_s_ = seconds(x.t_ns - *t_first_);
  }

  // Brings both filters to the frame's stamp, interpolating the rates
  // between the last sample and the next one (held if that one is unusable).
  void to_frame_time(const SourceFrame& sf) {
    if (!screen_.has_last() || ekf_.state().t_ns >= sf.t_ns) return;
    const fusion::ImuSample& a = screen_.last();
    if (a.t_ns >= sf.t_ns) return;
    fusion::ImuSample m{sf.t_ns, a.acc, a.gyro};
    if (sf.imu_next && screen_.plausible(*sf.imu_next)) {
      const fusion::ImuSample& b = *sf.imu_next;
      const double u = static_cast<double>(sf.t_ns - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
      m.acc = (1 - u) * a.acc + u * b.acc;
      m.gyro = (1 - u) * a.gyro + u * b.gyro;
    }
    propagate(m);
  }

  // A pose arriving at frame `now` (its own frame without latency).
  void fuse(const PendingPose& pd, const SourceFrame& now, VioFrame* out) {
    const bitvo::FrameStats& st = pd.stats;
    std::optional<Matrix6d> S =
        repair_pose_covariance(st.covariance, st.gyro_prior ? o_.gyro_vo_covariance_scale : o_.vo_covariance_scale, &w_);
    if (!S) return;
    // After the repair S is positive definite, so this cannot fail; if it
    // did, the pose would be rejected (counted), not fused unconditioned.
    if (st.gyro_prior && o_.condition_gyro_poses && !fusion::condition_on_rotation(&*S)) {
      ++w_.vo_covariance_rejected;
      return;
    }
    const VoPose cur{st.t_ns, st.T_v_c.p, st.T_v_c.q, *S, pd.gt_T_w_c};
    if (st.map_id != map_id_) {
      if (fusing_) ++w_.map_changes;
      map_id_ = st.map_id;
      pause_fusion();
      refit_since_ns_.reset();
    }
    if (!running_) {
      if (init_tried_still_) try_align(cur, pd.imu_next, now, false);
      return;
    }
    // Decided at the first pose of the map's scale window.
    if (!fusing_ && scale_.empty() && align_.empty())
      realign_ = realign_wanted_ || (!refit_since_ns_ && seconds(cur.t_ns - last_constrained_ns_) > o_.max_dead_reckoning_s);
    if (!fusing_ && realign_) {
      // The filter has dead-reckoned too long for its velocity to anchor a
      // scale fit (accelerometer bias), or its alignment was refuted: align
      // afresh from the VO and the IMU.
      try_align(cur, pd.imu_next, now, true);
      return;
    }
    if (!fusing_) {
      if (!pd.T_w_c) return;  // the filter started after its frame: no pair
      scale_.push_back(ScalePair{cur, *pd.T_w_c});
      if (fit_scale()) {
        refit_since_ns_.reset();
        begin_fusion(cur);
        ref_T_w_c_ = pd.T_w_c;  // the fit changed lambda only
      } else if (refit_since_ns_ && seconds(cur.t_ns - *refit_since_ns_) >= o_.scale_refit_timeout_s) {
        refit_since_ns_.reset();
        if (resume_scale()) {
          begin_fusion(cur);
          ref_T_w_c_ = pd.T_w_c;
        }
      }
      return;
    }
    if (o_.mode == VioMode::Relative) {
      if (clone_wanted_) {
        if (ekf_.clone_pose(cur.t_ns)) {
          clone_wanted_ = false;
          ref_ = cur;
          ref_T_w_c_ = pd.T_w_c;
        }
        return;
      }
      if (seconds(cur.t_ns - ref_.t_ns) < o_.relative_interval_s - 1e-6) return;
      Vector3d p_z;
      Quaterniond q_z;
      Matrix6d S_z;
      fusion::relative_pose(ref_.p, ref_.q, ref_.S, cur.p, cur.q, cur.S, &p_z, &q_z, &S_z);
      fusion::add_scale_noise(p_z, o_.relative_scale_sigma, &S_z);
      fusion::add_ambiguity_noise(st.scene_depth, o_.ambiguity_sigma_rad, &S_z);
      const bool off_scale = scale_off(p_z, pd.T_w_c);
      score_relative(p_z, q_z, S_z, cur);
      out->update = ekf_.update_relative(cur.t_ns, p_z, q_z, S_z, true);
      ref_ = cur;
      ref_T_w_c_ = pd.T_w_c;
      if (*out->update != fusion::UpdateStatus::Applied && !ekf_.clone_pose(cur.t_ns)) ++w_.filter_failures;
      count(cur.t_ns, out);
      gated_run_ = *out->update == fusion::UpdateStatus::Outlier && off_scale ? gated_run_ + 1 : 0;
      // Fitting lambda at once from the run's own poses was tried: better on
      // a clean scale step, worse on suite E with black frames (docs/results.md).
      if (o_.scale_refit_outliers > 0 && gated_run_ >= o_.scale_refit_outliers) {
        pause_fusion();
        const bool aligned = init_ == VioInit::Aligned || realignments_ > 0;  // the state came from an alignment
        if (aligned && updates_ < updates_at_align_ + static_cast<size_t>(o_.align_refute_poses)) {
          // The alignment itself is refuted: a refit against the filter it
          // set up would inherit its velocity and tilt.
          ++alignments_refuted_;
          realign_wanted_ = true;
        } else {
          ++w_.scale_refits;
          refit_since_ns_ = cur.t_ns;
        }
      }
    } else {
      if (seconds(cur.t_ns - ref_.t_ns) < o_.absolute_interval_s - 1e-6) return;
      out->update = ekf_.update_pose(cur.t_ns, cur.p, cur.q, cur.S);
      ref_ = cur;
      count(cur.t_ns, out);
    }
  }

  // Whether a relative translation p_z (vision units) over lambda is more
  // than scale_refit_ratio off the filter's camera path since the clone
  // (either way). No verdict without both camera poses or enough motion.
  bool scale_off(const Vector3d& p_z, const std::optional<eval::Pose>& T_now) const {
    if (!ref_T_w_c_ || !T_now) return false;
    const double d_m = (T_now->p_w_b - ref_T_w_c_->p_w_b).norm();
    if (d_m < o_.scale_refit_min_motion_m) return false;
    const double ratio = p_z.norm() / (ekf_.state().lambda * d_m);
    return !(ratio < o_.scale_refit_ratio && ratio * o_.scale_refit_ratio > 1.0);
  }

  // Until the next scale fit (or alignment): a new map, or a scale that no
  // longer fits this one.
  void pause_fusion() {
    fusing_ = false;
    clone_wanted_ = false;
    gated_run_ = 0;
    ekf_.drop_clone();
    scale_.clear();
    align_.clear();
    align_passed_.clear();
  }

  // The relative pose z from ref_ to cur against the truth, if both frames
  // have it and the true camera moved by at least 1 cm (a shorter motion's
  // direction is mostly noise).
  void score_relative(const Vector3d& p_z, const Quaterniond& q_z, const Matrix6d& S_z, const VoPose& cur) {
    if (!ref_.gt_T_w_c || !cur.gt_T_w_c) return;
    const eval::Pose &a = *ref_.gt_T_w_c, &b = *cur.gt_T_w_c;
    const Vector3d p_true = a.q_w_b.conjugate() * (b.p_w_b - a.p_w_b);
    constexpr double kMinTrueMotionM = 0.01;
    if (!(p_true.norm() >= kMinTrueMotionM)) return;
    const std::optional<fusion::RelativePoseNees> n =
        fusion::relative_pose_nees(p_z, q_z, S_z, p_true, a.q_w_b.conjugate() * b.q_w_b);
    if (!n) return;
    ++nees_.poses;
    nees_.direction += n->direction;
    nees_.rotation += n->rotation;
  }

  void count(int64_t pose_t_ns, VioFrame* out) {
    out->nis = ekf_.last_update().mahalanobis_sq;
    out->update_pose_t_ns = pose_t_ns;
    switch (*out->update) {
      case fusion::UpdateStatus::Applied:
        out->updated = true;
        ++updates_;
        last_constrained_ns_ = pose_t_ns;
        nis_sum_ += out->nis;
        if (fusion_start_s_ < 0) fusion_start_s_ = seconds(pose_t_ns - *t_first_);
        if (ekf_.last_update().gate_bypassed) ++w_.vo_gate_bypassed;
        break;
      case fusion::UpdateStatus::Outlier: ++w_.vo_outliers; break;
      default: ++w_.vo_rejected; break;
    }
  }

  // Lambda by least squares over the buffered pairs: the VO's camera
  // displacements d_v (in the earlier camera's frame, vision units) against
  // the filter's d_m (same, metres), d_v = lambda d_m, pairs about
  // relative_interval_s apart and not overlapping.
  bool fit_scale() {
    const ScalePair& f = scale_.front();
    const ScalePair& l = scale_.back();
    if (seconds(l.vo.t_ns - f.vo.t_ns) < o_.scale_window_s) return false;
    double path = 0;
    for (size_t k = 1; k < scale_.size(); ++k) path += (scale_[k].T_w_c.p_w_b - scale_[k - 1].T_w_c.p_w_b).norm();
    if (path < o_.min_scale_motion_m) return trim_scale();
    std::vector<Vector3d> dv, dm;
    for (size_t i = 0, j = 1; j < scale_.size(); ++j) {
      if (seconds(scale_[j].vo.t_ns - scale_[i].vo.t_ns) < o_.relative_interval_s - 1e-6) continue;
      dv.push_back(scale_[i].vo.q.conjugate() * (scale_[j].vo.p - scale_[i].vo.p));
      dm.push_back(scale_[i].T_w_c.q_w_b.conjugate() * (scale_[j].T_w_c.p_w_b - scale_[i].T_w_c.p_w_b));
      i = j;
    }
    double num = 0, den = 0;
    for (size_t k = 0; k < dv.size(); ++k) {
      num += dv[k].dot(dm[k]);
      den += dm[k].squaredNorm();
    }
    if (dv.size() < 3 || !(den > 0) || !(num > 0)) return trim_scale();
    const double lambda = num / den;
    double res = 0;
    for (size_t k = 0; k < dv.size(); ++k) res += (dv[k] - lambda * dm[k]).squaredNorm();
    const double rel = std::sqrt(res / (3.0 * static_cast<double>(dv.size()) - 1.0) / den) / lambda;
    if (!std::isfinite(rel) || rel > o_.scale_max_rel_sigma) return trim_scale();
    fusion::NominalState x = ekf_.state();
    MatrixEd P = ekf_.covariance();
    x.lambda = lambda;
    P.row(ErrorIndex::lambda).setZero();
    P.col(ErrorIndex::lambda).setZero();
    P(ErrorIndex::lambda, ErrorIndex::lambda) = sq(std::max(rel, o_.scale_min_rel_sigma) * lambda);
    if (o_.mode == VioMode::Absolute) anchor_vision(l.vo, &x, &P);
    if (ekf_.initialize(x, P) != fusion::InitStatus::Ok) {
      ++w_.filter_failures;
      return trim_scale();
    }
    if (lambda_initial_ == 0) lambda_initial_ = lambda;
    return true;
  }

  // A refit that timed out: the filter's lambda stands, less certain.
  bool resume_scale() {
    ++w_.scale_refit_fallbacks;
    const fusion::NominalState x = ekf_.state();
    MatrixEd P = ekf_.covariance();
    const double var = sq(o_.scale_refit_fallback_rel_sigma * x.lambda);
    // Raising a diagonal entry keeps P positive definite.
    P(ErrorIndex::lambda, ErrorIndex::lambda) = std::max(P(ErrorIndex::lambda, ErrorIndex::lambda), var);
    scale_.clear();
    if (ekf_.initialize(x, P) == fusion::InitStatus::Ok) return true;
    ++w_.filter_failures;
    return false;
  }

  // Keeps the scale window from growing without bound while it waits.
  bool trim_scale() {
    while (scale_.size() > 2 && seconds(scale_.back().vo.t_ns - scale_.front().vo.t_ns) > 3.0 * o_.scale_window_s)
      scale_.pop_front();
    return false;
  }

  // Absolute mode: the vision frame placed so that the filter predicts the
  // current VO pose exactly; its position and yaw are the gauge (anchored),
  // its roll and pitch keep the filter's attitude uncertainty.
  void anchor_vision(const VoPose& cur, fusion::NominalState* x, MatrixEd* P) const {
    const Quaterniond q_w_c = (x->q_w_i * x->q_i_c).normalized();
    x->q_w_v = (q_w_c * cur.q.conjugate()).normalized();
    x->p_w_v = x->p_w_i + x->q_w_i * x->p_i_c - x->q_w_v * (cur.p / x->lambda);
    for (int b : {ErrorIndex::p_wv, ErrorIndex::theta_wv}) {
      P->middleRows(b, 3).setZero();
      P->middleCols(b, 3).setZero();
    }
    P->block<3, 3>(ErrorIndex::theta_wv, ErrorIndex::theta_wv) = P->block<3, 3>(ErrorIndex::theta, ErrorIndex::theta);
    *P = fusion::anchor_gauge(*x, *P, o_.ekf.gravity_w, 1e-6);
  }

  void begin_fusion(const VoPose& cur) {
    fusing_ = true;
    ref_ = cur;
    ref_T_w_c_.reset();
    scale_.clear();
    clone_wanted_ = false;
    if (o_.mode != VioMode::Relative || ekf_.clone_pose(cur.t_ns)) return;
    // A late pose older than the filter's history: the scale fit has just
    // re-initialised the filter at the pose's arrival, which clears it. The
    // clone waits for the first pose at or after that.
    if (latency_ns_ > 0 && cur.t_ns < ekf_.state().t_ns) clone_wanted_ = true;
    else ++w_.filter_failures;
  }

  // Visual-inertial alignment over the first VO poses of a map: the moving
  // start, or (restart) a filter that dead-reckoned too long, which is
  // re-initialised from it (the IMU-only twin keeps running as it was).
  // cur arrives at frame `now` with imu_next, the sample after its own frame.
  void try_align(const VoPose& cur, const std::optional<fusion::ImuSample>& imu_next, const SourceFrame& now,
                 bool restart) {
    align_.push_back(fusion::VisualPose{cur.t_ns, cur.p, cur.q});
    if (seconds(align_.back().t_ns - align_.front().t_ns) < o_.align.min_duration_s) return;
    // The samples so far and the next one (peeked), which brackets its frame;
    // with latency the samples so far already run past it.
    std::vector<fusion::ImuSample> imu(recent_.begin(), recent_.end());
    if (imu_next && (imu.empty() || imu_next->t_ns > imu.back().t_ns)) imu.push_back(*imu_next);
    const fusion::ViAlignment a = fusion::align_visual_inertial(align_, imu, o_.align);
    align_status_ = a.status;
    if (a.status != fusion::ViAlignStatus::Ok) {
      // Not enough motion yet: slide the window (bounded) and try again later.
      while (align_.size() > 2 && seconds(align_.back().t_ns - align_.front().t_ns) > 3.0 * o_.align.min_duration_s)
        align_.erase(align_.begin());
      return;
    }
    // Confirmation by the next disjoint windows (align_windows).
    const PassedAlignment pa{a.lambda, a.lambda_rel_sigma * a.lambda};
    if (!align_passed_.empty()) {
      const PassedAlignment& prev = align_passed_.back();
      if (!(std::abs(pa.lambda - prev.lambda) <= o_.align_agreement_sigmas * std::hypot(pa.sigma, prev.sigma))) {
        align_passed_.clear();
        ++align_disagreements_;
      }
    }
    align_passed_.push_back(pa);
    if (static_cast<int>(align_passed_.size()) < o_.align_windows) {
      align_.clear();
      return;
    }
    align_passed_.clear();
    MatrixEd P = base_covariance();
    P.block<3, 3>(ErrorIndex::p, ErrorIndex::p) = 1e-6 * Eigen::Matrix3d::Identity();
    P.block<3, 3>(ErrorIndex::v, ErrorIndex::v) = sq(std::max(a.v_sigma, o_.still_velocity_sigma)) * Eigen::Matrix3d::Identity();
    P.block<3, 3>(ErrorIndex::theta, ErrorIndex::theta) =
        sq(std::max(a.tilt_sigma, o_.still_tilt_sigma)) * Eigen::Matrix3d::Identity();
    P(ErrorIndex::lambda, ErrorIndex::lambda) = sq(std::max(a.lambda_rel_sigma, o_.scale_min_rel_sigma) * a.lambda);
    if (restart) {
      fusion::NominalState x = a.state;
      x.b_a = ekf_.state().b_a;
      if (ekf_.initialize(x, P) != fusion::InitStatus::Ok) {
        ++w_.filter_failures;
        return;
      }
      ++realignments_;
    } else {
      start(a.state, P, VioInit::Aligned);
      if (!running_) return;
    }
    // Re-propagate from the alignment's last keyframe to the arrival frame.
    for (const fusion::ImuSample& s : recent_)
      if (s.t_ns >= a.state.t_ns) propagate(s);
    to_frame_time(now);
    if (o_.mode == VioMode::Absolute) {
      fusion::NominalState x = ekf_.state();
      MatrixEd Pn = ekf_.covariance();
      anchor_vision(cur, &x, &Pn);
      if (ekf_.initialize(x, Pn) != fusion::InitStatus::Ok) ++w_.filter_failures;
    }
    lambda_initial_ = a.lambda;
    align_.clear();
    realign_wanted_ = false;
    updates_at_align_ = updates_;
    begin_fusion(cur);
  }

  VioRunOptions o_;
  VioWarnings w_;
  ImuScreen screen_;
  Quaterniond q_i_c_;
  Vector3d p_i_c_ = Vector3d::Zero();  // m, camera in IMU (the source's calibration)
  fusion::Ekf ekf_, imu_only_;
  bool running_ = false, fusing_ = false, init_tried_still_ = false;
  VioInit init_ = VioInit::None;
  std::optional<int64_t> t_first_, last_frame_ns_;
  std::vector<fusion::ImuSample> still_;
  size_t still_min_ = 0;  // samples of the shortest still window while it grows (0: not growing)
  double still_window_s_ = 0;  // s, the still start's window (the refined one if it grew)
  std::deque<fusion::ImuSample> recent_;
  std::vector<fusion::VisualPose> align_;
  // The alignments of this map that passed, waiting for confirmation by the
  // next disjoint window (align_windows): lambda and its 1-sigma.
  struct PassedAlignment {
    double lambda, sigma;
  };
  std::vector<PassedAlignment> align_passed_;
  size_t align_disagreements_ = 0;
  // Poses fused before the last alignment: a refit trigger within
  // align_refute_poses of it realigns (realign_wanted_) instead.
  bool realign_wanted_ = false;
  size_t updates_at_align_ = 0, alignments_refuted_ = 0;
  std::deque<ScalePair> scale_;
  int map_id_ = -1;
  VoPose ref_;  // the VO pose of the clone (Relative) or of the last update (Absolute)
  std::optional<eval::Pose> ref_T_w_c_;  // the filter's camera at ref_ before its update (Relative; scale_off)
  double filter_start_s_ = -1, fusion_start_s_ = -1, lambda_initial_ = 0;
  size_t updates_ = 0;
  double nis_sum_ = 0;
  RelativeNees nees_;  // sums (relative_nees() takes the means)
  std::optional<fusion::ViAlignStatus> align_status_;
  int64_t last_constrained_ns_ = 0;  // the filter's start or its last fused pose
  size_t realignments_ = 0;
  bool realign_ = false;  // this map is aligned afresh, not scale-fitted
  std::deque<PendingPose> pending_;  // BIT-VO's poses on their way (vo_latency_s)
  int64_t latency_ns_ = 0;
  bool clone_wanted_ = false;  // fusing, but the first clone waits (begin_fusion)
  std::optional<int64_t> smooth_t_ns_;  // the output's smoothing: last frame, offset (world position, camera rotation)
  Vector3d off_p_ = Vector3d::Zero(), off_theta_ = Vector3d::Zero();
  std::optional<int64_t> refit_since_ns_;  // a refit of this map waits since the pose at this time
  int gated_run_ = 0;          // consecutive gated off-scale poses of this map (scale_refit_outliers)
};

// VioRunOptions::vo_faults on the link from BIT-VO to the filter.
class VoFaultInjector {
 public:
  explicit VoFaultInjector(const VoFaultOptions& o) : o_(o), rng_(o.seed ^ 0x5851F42D4C957F2Dull) {}

  // filter_lambda: the filter's current scale (vision units per metre), the
  // last resort for outlier_m.
  VoFault apply(const SourceFrame& sf, VoFrame* vf, double filter_lambda) {
    if (!t0_) t0_ = sf.t_ns;
    bitvo::FrameStats& st = vf->stats;
    if (!st.pose_valid) return VoFault::None;
    track_scale(st, sf.gt_T_w_c);
    // One draw per pose, blacked out or not, so the outliers fall on the same
    // poses with or without a blackout.
    const bool outlier = o_.outlier_share > 0 && std::uniform_real_distribution<double>(0.0, 1.0)(rng_) < o_.outlier_share;
    const Vector3d dir = outlier ? random_direction() : Vector3d::UnitX();
    const Vector3d axis = outlier ? random_direction() : Vector3d::UnitX();
    if (o_.blackout.contains(seconds(sf.t_ns - *t0_))) {
      st.pose_valid = false;
      ++counts_.blacked_out;
      return VoFault::Blackout;
    }
    const VoFault scaled = scale_step(sf, &st);
    if (!outlier) return scaled;
    const double units_per_m = scale(filter_lambda);
    st.T_v_c.p += dir * (o_.outlier_m * units_per_m);
    st.T_v_c.q = (st.T_v_c.q * fusion::exp_so3(axis * (o_.outlier_deg * std::numbers::pi / 180.0))).normalized();
    ++counts_.outliers;
    return VoFault::Outlier;
  }
  const VoFaultCounts& counts() const { return counts_; }

 private:
  VoFault scale_step(const SourceFrame& sf, bitvo::FrameStats* st) {
    if (o_.scale_step_s < 0 || seconds(sf.t_ns - *t0_) < o_.scale_step_s) return VoFault::None;
    if (!step_origin_) step_origin_ = std::make_pair(st->map_id, st->T_v_c.p);
    if (st->map_id != step_origin_->first) return VoFault::None;
    const double f = o_.scale_step_factor;
    st->T_v_c.p = step_origin_->second + f * (st->T_v_c.p - step_origin_->second);
    st->covariance.topLeftCorner<3, 3>() *= f * f;
    st->covariance.topRightCorner<3, 3>() *= f;
    st->covariance.bottomLeftCorner<3, 3>() *= f;
    ++counts_.scaled;
    return VoFault::Scaled;
  }

  Vector3d random_direction() {
    std::normal_distribution<double> n(0.0, 1.0);
    for (;;) {
      const Vector3d v(n(rng_), n(rng_), n(rng_));
      if (v.norm() > 1e-6) return v.normalized();
    }
  }

  // The current map's vision units per metre: least squares of |dp_v| = s |dp_gt|
  // over the displacements from the map's first pose.
  void track_scale(const bitvo::FrameStats& st, const std::optional<eval::Pose>& gt) {
    if (st.map_id != map_id_) {
      if (const std::optional<double> s = map_scale()) last_scale_ = s;
      map_id_ = st.map_id;
      origin_.reset();
      num_ = den_ = max_dg_ = 0;
    }
    if (!gt) return;
    if (!origin_) {
      origin_ = std::make_pair(st.T_v_c.p, gt->p_w_b);
      return;
    }
    const double dv = (st.T_v_c.p - origin_->first).norm(), dg = (gt->p_w_b - origin_->second).norm();
    num_ += dv * dg;
    den_ += dg * dg;
    max_dg_ = std::max(max_dg_, dg);
  }
  std::optional<double> map_scale() const {
    if (max_dg_ < 0.05 || !(den_ > 0)) return std::nullopt;
    const double s = num_ / den_;
    return std::isfinite(s) && s > 0 ? std::optional<double>(s) : std::nullopt;
  }
  double scale(double filter_lambda) const {
    if (const std::optional<double> s = map_scale()) return *s;
    if (last_scale_) return *last_scale_;
    return std::isfinite(filter_lambda) && filter_lambda > 0 ? filter_lambda : 1.0;
  }

  VoFaultOptions o_;
  std::mt19937_64 rng_;
  VoFaultCounts counts_;
  std::optional<int64_t> t0_;
  std::optional<std::pair<int, Vector3d>> step_origin_;  // scale_step: the map and the VO position it scales about
  int map_id_ = -1;
  std::optional<std::pair<Vector3d, Vector3d>> origin_;  // the map's first pose: VO position, true position
  double num_ = 0, den_ = 0, max_dg_ = 0;
  std::optional<double> last_scale_;
};

}  // namespace

VioRunResult run_vio(FrameSource& src, const VioRunOptions& o, const std::function<void(const VioFrame&)>& on_frame) {
  o.validate();
  std::optional<ImuInfo> imu = src.imu();
  if (!imu) throw std::invalid_argument(src.name() + ": the sequence has no IMU (BIT-VIO needs one; bitvio vo runs BIT-VO alone)");
  if (o.imu_noise) imu->noise = *o.imu_noise;
  const auto wall0 = std::chrono::steady_clock::now();
  VoRunner vo(src.camera(), o.vo, imu);
  vo.reserve(src.size());
  Vio vio(o, *imu);
  VioRunResult r;
  r.imu_noise = imu->noise;
  r.bitvio.reserve(src.size());
  r.imu_only.reserve(src.size());
  SensorStage sensor(src.camera(), o.vo.front_end, o.vo.noise);
  TimingMedian filter_us;
  eval::JitterAccumulator filter_jitter;
  std::optional<int64_t> t0, t1;
  VoFaultInjector vo_faults(o.vo_faults);
  for_each_sensed(src, sensor, o.vo.stages, [&](const SensedFrame& sensed) {
    const SourceFrame& sf = sensed.source;
    vo.set_gyro_bias(vio.gyro_bias());  // gyro-aided tracking subtracts the filter's estimate
    VoFrame vf = vo.process(sensed);
    const VoFault fault = vo_faults.apply(sf, &vf, vio.lambda());
    VioFrame f = vio.step(sf, vf);
    f.vo_fault = fault;
    if (!t0) t0 = sf.t_ns;
    t1 = sf.t_ns;
    filter_us.add(f.filter_us);
    r.pipeline_s += (vf.frontend_us + vf.stats.time_us + f.filter_us) * 1e-6;
    if (f.valid) {
      r.bitvio.push_back(f.T_w_c);
      r.imu_only.push_back(f.T_w_c_imu_only);
      filter_jitter.add(f.T_w_c_filter);
    }
    if (on_frame) on_frame(f);
  });
  vio.finish();
  r.vo = vo.take_result();
  r.init = vio.init();
  r.filter_start_s = vio.filter_start_s();
  r.still_window_s = vio.still_window_s();
  r.fusion_start_s = vio.fusion_start_s();
  r.lambda_initial = vio.lambda_initial();
  r.lambda_final = vio.lambda();
  r.p_i_c_calibration = vio.p_i_c_calibration();
  r.p_i_c_final = vio.p_i_c();
  r.p_i_c_sigma_final = vio.p_i_c_sigma();
  r.updates = vio.updates();
  r.mean_nis = vio.mean_nis();
  r.relative_nees = vio.relative_nees();
  r.align_status = vio.align_status();
  r.realignments = vio.realignments();
  r.align_disagreements = vio.align_disagreements();
  r.alignments_refuted = vio.alignments_refuted();
  r.warnings = vio.warnings();
  r.vo_faults = vo_faults.counts();
  r.median_filter_us = filter_us.median();
  if (t0) r.sequence_s = seconds(*t1 - *t0);
  // Without the series, each evaluation's are freed as soon as it is done,
  // so the end of a long run holds at most one set of them.
  auto score = [&o](const eval::Trajectory& gt, const eval::Trajectory& est, eval::Alignment a) {
    std::optional<eval::EvalResult> e = try_evaluate(gt, est, a);
    if (e && !o.keep_series) drop_series(&*e);
    return e;
  };
  if (r.vo.ate_sim3) r.jitter_bitvo_m = eval::jitter_m(r.vo.ate_sim3->est_aligned);
  if (r.vo.ate_sim3 && !o.keep_series) drop_series(&*r.vo.ate_sim3);
  const eval::Trajectory& gt = r.vo.groundtruth;
  r.bitvio_se3 = score(gt, r.bitvio, eval::Alignment::SE3);
  r.bitvio_sim3 = score(gt, r.bitvio, eval::Alignment::Sim3);
  r.imu_only_se3 = score(gt, r.imu_only, eval::Alignment::SE3);
  {
    eval::Trajectory on_vo;
    size_t k = 0;
    for (const eval::Pose& p : r.bitvio) {  // both in frame order
      while (k < r.vo.estimate.size() && r.vo.estimate[k].t_ns < p.t_ns) ++k;
      if (k < r.vo.estimate.size() && r.vo.estimate[k].t_ns == p.t_ns) on_vo.push_back(p);
    }
    r.bitvio_se3_on_bitvo_frames = score(gt, on_vo, eval::Alignment::SE3);
  }
  r.jitter_bitvio_m = eval::jitter_m(r.bitvio);
  r.jitter_bitvio_filter_m = filter_jitter.rms_m();
  r.jitter_groundtruth_m = eval::jitter_m(gt);
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return r;
}

}  // namespace pipeline
