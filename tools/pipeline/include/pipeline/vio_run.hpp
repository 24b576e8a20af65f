// The full BIT-VIO pipeline (issue 6): each frame goes through the emulated
// front end and BIT-VO (pipeline/vo_run.hpp), the IMU samples before it
// through the iterated EKF (fusion/ekf.hpp), and BIT-VO's pose, with its
// covariance, updates the filter. An IMU-only twin of the filter, started
// from the same state and never updated, is the dead-reckoning reference.
//
// Conventions (as fusion/ekf.hpp and pipeline/source.hpp): w the filter's
// world (z up, gravity -z; its origin and yaw are those of the first IMU
// pose: unobservable, so trajectories are compared after an SE(3)
// alignment), i the IMU, c the camera, v BIT-VO's vision frame (arbitrary
// scale). Every output trajectory is a CAMERA trajectory T_w_c = T_w_i T_i_c
// at the frame stamps (eval::Pose fields p_w_b / q_w_b hold the camera's
// pose), like BIT-VO's T_v_c and the ground truth. Timestamps int64_t ns.
// BIT-VIO's published pose is the filter's with each update's correction
// spread over output_smoothing_s (VioFrame::T_w_c_filter is the filter's own).
//
// Initialisation (docs/fusion_init.md):
// - still start: if the IMU is still over the first `still_window_s`, the
//   filter starts at rest with attitude from gravity and the gyro bias from
//   the mean rate over all the still samples (up to the motion onset or
//   `still_max_window_s`); it dead-reckons until BIT-VO's first map has covered
//   `scale_window_s` and `min_scale_motion_m`, then lambda is fitted to the
//   VO's camera displacements against the filter's (least squares) and
//   fusion starts;
// - moving start: visual-inertial alignment (fusion/vi_align.hpp) over the
//   first VO poses gives lambda, gravity, velocity and the gyro bias.
// A new BIT-VO map (re-initialisation: a new arbitrary scale) stops fusion
// and refits lambda against the running filter in the same way, unless the
// filter has dead-reckoned longer than max_dead_reckoning_s: then it is
// re-initialised by the alignment. So does a run of off-scale poses within
// one map (scale_refit_outliers), without the alignment and with a fallback;
// if that run comes within align_refute_poses fused poses of an alignment,
// the alignment is refuted and the filter aligned afresh instead.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "eval/metrics.hpp"
#include "fusion/ekf.hpp"
#include "fusion/vi_align.hpp"
#include "pipeline/faults.hpp"
#include "pipeline/source.hpp"
#include "pipeline/vo_run.hpp"

namespace pipeline {

enum class VioMode {
  Relative,  // seed paper's Algorithm 1: T_v_c(k)^-1 T_v_c(k+m) by stochastic cloning (default)
  Absolute   // T_v_c itself, with the vision frame's pose in the state (gauge anchored at fusion start)
};
const char* to_string(VioMode m);
VioMode parse_vio_mode(const std::string& s);  // "relative" | "absolute"; throws std::invalid_argument

// Screening of IMU samples before the filter sees them. A spike is a sample
// outside the sensor's range or jumping from the previous accepted one by
// more than the jump limits; it is replaced by the previous accepted sample
// (with its own stamp), unless `max_spike_run` spikes came in a row: then the
// new level is real (an impact) and accepted.
struct ImuCheckOptions {
  double max_acc_m_s2 = 160.0;         // m/s^2, |acc| range (ADIS16448: 18 g), > 0
  double max_gyro_rad_s = 17.0;        // rad/s, |gyro| range (ADIS16448: 1000 deg/s), > 0
  double max_acc_jump_m_s2 = 40.0;     // m/s^2, |acc - previous| per sample, > 0
  double max_gyro_jump_rad_s = 8.0;    // rad/s, |gyro - previous| per sample, > 0
  int max_spike_run = 3;               // >= 1
  void validate() const;               // throws std::invalid_argument naming the field
};

// The filter's options for BIT-VO's poses: EkfOptions' defaults except the
// scale's random walk, 0.1 / sqrt(s) relative: BIT-VO's scale wanders by
// tens of percent within a second on the suite (docs/results.md), and a
// stiffer scale turns that wander into velocity errors.
fusion::EkfOptions bitvo_ekf_options();

// The visual-inertial alignment's options for BIT-VO (moving start):
// ViAlignOptions' defaults except BIT-VO's measured position noise (about
// 5 mm per frame on the suite: its jitter).
fusion::ViAlignOptions bitvo_align_options();

struct VioRunOptions {
  VoRunOptions vo;
  fusion::EkfOptions ekf = bitvo_ekf_options();  // imu noise, p_i_c and gravity_w are replaced by the source's
  // The IMU noise the filter, the alignment and gyro-aided BIT-VO assume, in
  // place of the source's (ImuInfo::noise: a simulator's own; for a
  // recording, a sensor.yaml's or the ADIS16448 datasheet's, raised to the
  // vibration its samples show, dataset::at_least_measured). Empty: the source's.
  std::optional<fusion::ImuNoiseParams> imu_noise;
  VioMode mode = VioMode::Relative;
  // s, > 0: time between the two poses of a relative measurement. BIT-VO's
  // relative poses are better determined as parallax grows while their
  // rotation drifts. With slipping points (before 2026-12-25) 0.2 s fused
  // best of 0.1, 0.2, 0.3 and 0.5 s; since then 0.15 s is 7 % better than
  // 0.2 s over six texture and IMU seeds, better on each, and level on the
  // real-IMU V1_02 (docs/results.md, "The relative interval").
  double relative_interval_s = 0.15;
  double absolute_interval_s = 0.0;    // s, >= 0: Absolute mode, least time between pose updates (0: every frame)
  // s, >= 0: BIT-VO's processing delay. A pose of the frame at t reaches the
  // filter at the first frame at or after t + vo_latency_s, when the IMU has
  // carried the filter past t; the filter applies it at t from its buffer
  // (Ekf::update_relative(t_ns, ...)) and re-propagates. Relative mode only
  // (Absolute mode anchors the vision frame at the arrival); below
  // ekf.buffer_s (the history must still hold t) and scale_window_s (a
  // map's first clone must follow the drop of the last one). The poses still
  // on their way when the sequence ends are fused after its last frame.
  double vo_latency_s = 0.0;
  // s, >= 0: the published pose (VioFrame::T_w_c, bitvio.tum) takes each
  // update's correction over this time constant (exponentially), so it has
  // no jumps; 0: the filter's own pose. The filter itself is untouched. 0.1 s
  // cut the suite's jitter about 40x at the same ATE (docs/results.md).
  double output_smoothing_s = 0.1;
  // BIT-VO's covariance is its pixel-noise model (pose_optimizer.hpp); the
  // variance factor applied before fusion. Relative poses' NEES against the
  // truth is about 3x their dof at 1; 4 gave the lowest ATE on the suite and
  // under its faults (factors 3 to 8 measured: docs/results.md). Unaided
  // poses; a gyro-aided one takes gyro_vo_covariance_scale.
  double vo_covariance_scale = 4.0;    // > 0
  // The factor for a gyro-aided pose (FrameStats::gyro_prior; its
  // translation conditioned on the gyro's rotation, condition_gyro_poses).
  // Since BIT-VO's points stopped slipping to neighbouring corners
  // (2026-12-25) its relative poses' NEES is near their dof at 2 (it was at
  // 4, and 8 fused best then); 2, 4 and 8 now fuse alike over three texture
  // seeds (docs/results.md, "Gyro-aided BIT-VO").
  double gyro_vo_covariance_scale = 2.0;  // > 0
  // Relative mode: BIT-VO's covariance holds its map fixed, so it misses
  // the map's scale error, which wanders from one interval to the next.
  // Each relative translation p_z gets a scale error of this relative sigma
  // along itself (fusion::add_scale_noise). 0: none.
  double relative_scale_sigma = 0.05;   // relative, >= 0
  // Each relative pose gets BIT-VO's rotation-translation ambiguity at its
  // scene depth (fusion::add_ambiguity_noise): a rotation error of this sigma
  // about the camera's x and y, with the sideways translation it trades
  // against. 0: none.
  double ambiguity_sigma_rad = 0.0;     // rad, >= 0
  // A gyro-aided BIT-VO pose (FrameStats::gyro_prior) has its covariance's
  // translation conditioned on its rotation before fusion
  // (fusion::condition_on_rotation): the gyro fixed that rotation, so the
  // points' rotation-translation ambiguity is not in its error. Measured on
  // the suite's relative poses against the truth (docs/results.md): NEES of
  // the translation's direction 1.5 for 2 dof conditioned, 0.07 not (at
  // variance factor 4). false: the points' covariance as it is. Unaided
  // poses are never conditioned.
  bool condition_gyro_poses = true;
  double still_window_s = 0.3;         // s, > 0: IMU at the start tested for stillness
  // A still start then keeps averaging while the IMU stays still: its gyro
  // bias and tilt errors fall as 1 / sqrt(window). It ends at a motion onset
  // (fusion::motion_onset over the last still_onset_s, at still_onset_sigmas
  // standard errors), less still_guard_s before it (motion is under way
  // before it shows), or at still_max_window_s. The filter starts on the
  // shortest window and restarts from the whole one at its last sample (the
  // published poses begin at the first start). still_max_window_s =
  // still_window_s: a fixed window.
  double still_max_window_s = 2.0;     // s, >= still_window_s
  double still_onset_s = 0.05;         // s, > 0
  double still_onset_sigmas = 5.0;     // > 0
  double still_guard_s = 0.1;          // s, >= 0
  double scale_window_s = 0.8;         // s, > 0: VO poses of a map (with the filter running) that fix lambda
  double min_scale_motion_m = 0.1;     // m, > 0: camera path the filter must see over that window
  // A map whose first poses come more than this long after the filter was
  // last constrained (its start or its last fused pose) is not scale-fitted
  // against the filter (its velocity has drifted with the accelerometer
  // bias): the filter is re-initialised by visual-inertial alignment instead.
  double max_dead_reckoning_s = 3.0;   // s, > 0
  double scale_min_rel_sigma = 0.03;   // >= 0: floor of lambda's relative 1-sigma when it is fitted
  double scale_max_rel_sigma = 0.3;    // > 0: a fit less certain than this waits for more poses
  // BIT-VO's scale can collapse within one map (a turn that renews the view:
  // docs/bitvo.md); its poses are then all gated, for lambda's random walk
  // cannot follow. A gated relative pose whose translation, over lambda, is
  // more than scale_refit_ratio times longer or shorter than the filter's
  // own (over at least scale_refit_min_motion_m) says the scale is off.
  // After scale_refit_outliers such poses in a row, relative mode pauses
  // fusion and fits lambda again, as for a new map, from the poses that
  // follow. 0: never (the EKF's gate bypass, ekf.max_consecutive_outliers,
  // then comes first). A refit that has not succeeded after
  // scale_refit_timeout_s of the map's poses gives up: fusion resumes with
  // the lambda the filter had, its 1-sigma widened to at least
  // scale_refit_fallback_rel_sigma of it. No realignment is tried while a
  // refit waits. (Without these two rules a refit could strand the filter
  // or realign it badly: docs/reliability.md.) The fault-free suite has no
  // such run of poses, so the default changes nothing there; 3 is the
  // value measured.
  int scale_refit_outliers = 3;          // >= 0
  double scale_refit_ratio = 1.5;        // > 1
  double scale_refit_min_motion_m = 0.02;  // m, > 0: the filter's camera path between the two poses
  double scale_refit_timeout_s = 1.0;    // s, > 0: VO time from the pause
  double scale_refit_fallback_rel_sigma = 0.1;  // >= 0: relative 1-sigma of lambda on resuming
  // Prior 1-sigmas (IMU frame). A still start couples the tilt to the
  // accelerometer bias (vio_run.cpp: still_covariance).
  double still_velocity_sigma = 0.005; // m/s, at rest
  double still_tilt_sigma = 5e-4;      // rad, floor of the tilt left after the bias coupling (accelerometer noise, tremor)
  double still_yaw_sigma = 0.01;       // rad, about gravity (the gauge: unobservable)
  double still_gyro_bias_sigma = 3e-4; // rad/s, floor of the gyro bias from the mean rate (its noise over the window)
  double gyro_bias_sigma = 0.003;      // rad/s, moving start
  double acc_bias_sigma = 0.05;        // m/s^2, both starts (across gravity a still start cannot separate it from the tilt)
  // m/s^2, floor of the bias along gravity from a still start's mean
  // reading against |gravity_w|: gravity's magnitude is 9.78 at the equator
  // and 9.83 at the poles, so against the default 9.81 an unknown site leaves
  // up to 0.03 m/s^2 (set ekf.gravity_w to the site's and this lower).
  double still_acc_bias_sigma = 0.03;
  double extrinsic_rotation_sigma = 0.002;  // rad, q_i_c (calibrated)
  // m, p_i_c's prior when ekf.estimate_p_i_c (else it is held at the source's calibration)
  double extrinsic_translation_sigma = 0.02;
  fusion::ViAlignOptions align = bitvo_align_options();  // moving start; extrinsics, IMU noise and gravity are the source's
  // An alignment is taken only once this many successive, disjoint windows
  // of the map have each passed it and agree on lambda within
  // align_agreement_sigmas sigmas of their difference (the last one starts
  // the filter). BIT-VO's slow errors can bend a whole window coherently,
  // which one window's residual does not reveal: on `curve` a window passes
  // with lambda 1.7 times the true one. 2 prevents that start but delays
  // every moving start, and on 40 s of `curve` it ended worse than 1 did in
  // 4 runs of 8 (docs/reliability.md), so 1 stays the default. >= 1; 1: the
  // first window that passes.
  int align_windows = 1;
  double align_agreement_sigmas = 2.0;  // > 0
  // A scale refit that would be triggered (scale_refit_outliers) before the
  // filter has fused this many poses since a visual-inertial alignment (the
  // moving start or a realignment) refutes the alignment instead: the filter
  // is aligned afresh, for a refit would fit lambda against the velocity and
  // tilt of the refuted state (on 20 s of `curve` such starts ended 18 to
  // 28 m off; realigned, 1.0 to 1.3 m: docs/reliability.md). >= 0; 0: never.
  int align_refute_poses = 5;
  ImuCheckOptions imu_check;
  // Injected faults on BIT-VO's poses before the filter sees them (pipeline/faults.hpp;
  // off by default). BIT-VO's own trajectory (VioRunResult::vo) is as it computed it.
  VoFaultOptions vo_faults;
  // Whether the EvalResults of VioRunResult keep their per-pose series
  // (est_aligned, gt_associated, t_s, ate_trans_series: for plots). false:
  // statistics only, which saves about 150 bytes per frame and evaluation
  // at the end of a long run (the figures are the same).
  bool keep_series = true;
  void validate() const;               // throws std::invalid_argument naming the field
};

// Counted warnings: what was rejected or repaired (nothing is dropped silently).
struct VioWarnings {
  size_t imu_nonfinite = 0;      // samples with NaN / inf: dropped
  size_t imu_out_of_order = 0;   // not after the previous sample (duplicates included): dropped
  size_t imu_gaps = 0;           // steps longer than EkfOptions::max_imu_gap_s: integrated, counted
  size_t imu_spikes = 0;         // replaced by the previous sample (ImuCheckOptions)
  size_t vo_covariance_repaired = 0;  // asymmetric or not positive definite: symmetrised / eigenvalues clamped
  size_t vo_covariance_rejected = 0;  // non-finite (or not conditionable, condition_gyro_poses): the pose is not fused
  size_t vo_outliers = 0;        // gated by the filter's Mahalanobis test
  size_t vo_gate_bypassed = 0;   // applied ungated after a run of outliers
  size_t vo_rejected = 0;        // other filter refusals (UpdateStatus other than Applied / Outlier)
  size_t map_changes = 0;        // BIT-VO re-initialisations: fusion paused and lambda refitted
  size_t scale_refits = 0;       // runs of scale_refit_outliers gated off-scale poses in one map: fusion paused and lambda refitted
  size_t scale_refit_fallbacks = 0;  // refits that timed out: fusion resumed with the previous lambda, widened
  size_t filter_failures = 0;    // IMU steps the filter refused (NumericalFailure)
  size_t frames_out_of_order = 0;  // frames stamped not after the previous one: not filtered, no output pose
  size_t total() const;
};

enum class VioInit { None, Still, Aligned };
const char* to_string(VioInit i);

struct VioFrame {
  VoFrame vo;                      // as the filter got it (after VioRunOptions::vo_faults)
  VoFault vo_fault = VoFault::None;  // what vo_faults did to this frame's pose
  bool valid = false;              // the filter is running (T_w_c, T_w_c_imu_only set)
  bool fusing = false;             // lambda is known for the current map
  eval::Pose T_w_c;                // BIT-VIO's camera pose, as published (VioRunOptions::output_smoothing_s)
  eval::Pose T_w_c_filter;         // the filter's own camera pose at this frame (after its updates)
  eval::Pose T_w_c_imu_only;       // the IMU-only twin's
  bool updated = false;            // a pose was fused at this frame
  std::optional<fusion::UpdateStatus> update;  // of the attempt at this frame, if any
  int64_t update_pose_t_ns = 0;    // the stamp of the pose that attempt fused (earlier with vo_latency_s)
  double nis = 0;                  // normalised innovation squared r^T S^-1 r of the attempt (6 dof)
  double lambda = 0;               // vision units per metre
  double filter_us = 0;            // host time of the filter on this frame (IMU steps and update)
};

// Relative mode against the ground truth (fusion::relative_pose_nees): the
// mean NEES of the relative poses handed to the filter, fused or gated,
// whose true camera moved by at least 1 cm. 2 (direction) and 3 (rotation)
// if the covariance the filter is given (variance factor, scale noise,
// conditioning) matches their errors. No ground truth: poses 0.
struct RelativeNees {
  size_t poses = 0;
  double direction = 0;  // mean, 2 dof
  double rotation = 0;   // mean, 3 dof
};

struct VioRunResult {
  VoRunResult vo;
  eval::Trajectory bitvio, imu_only;   // camera poses T_w_c at every frame from the filter's start
  VioInit init = VioInit::None;
  double filter_start_s = -1;          // s from the first frame: the filter starts
  double still_window_s = 0;           // s, the IMU averaged by a still start (0: none)
  double fusion_start_s = -1;          // s from the first frame: the first fused pose
  double lambda_initial = 0, lambda_final = 0;  // vision units per metre
  // m, camera in IMU (i frame): the source's calibration, the filter's final
  // estimate and its 1-sigma per axis (0 and equal to it when held fixed).
  Eigen::Vector3d p_i_c_calibration = Eigen::Vector3d::Zero(), p_i_c_final = Eigen::Vector3d::Zero(),
                  p_i_c_sigma_final = Eigen::Vector3d::Zero();
  std::optional<fusion::ViAlignStatus> align_status;  // of the last visual-inertial alignment tried
  size_t realignments = 0;             // re-initialisations by alignment (long dead reckoning, a refuted alignment)
  size_t align_disagreements = 0;      // alignment windows that passed but disagreed with the one before (align_windows)
  size_t alignments_refuted = 0;       // alignments given up for a new one (align_refute_poses)
  size_t updates = 0;                  // poses fused
  fusion::ImuNoiseParams imu_noise;    // what the filter assumed: the source's, or VioRunOptions::imu_noise
  // Mean NIS of the fused poses: 6 if BIT-VO's (scaled) covariance matched
  // its errors as the filter sees them (a consistency check that needs no
  // ground truth).
  double mean_nis = 0;
  RelativeNees relative_nees;
  VioWarnings warnings;
  VoFaultCounts vo_faults;             // injected by VioRunOptions::vo_faults
  // Against the ground truth (camera trajectory): BIT-VIO and IMU-only with
  // SE(3) (the filter is metric) and BIT-VIO with Sim(3) too; BIT-VO's is
  // vo.ate_sim3.
  std::optional<eval::EvalResult> bitvio_se3, bitvio_sim3, imu_only_se3;
  // BIT-VIO (SE(3)) over only the frames where BIT-VO has a pose: the
  // like-for-like comparison with vo.ate_sim3 when BIT-VO covers less of
  // the sequence than the filter.
  std::optional<eval::EvalResult> bitvio_se3_on_bitvo_frames;
  double jitter_bitvo_m = 0;           // of the Sim(3)-aligned BIT-VO trajectory
  double jitter_bitvio_m = 0;          // of the published trajectory (bitvio)
  double jitter_bitvio_filter_m = 0;   // of the filter's own poses (VioFrame::T_w_c_filter)
  double jitter_groundtruth_m = 0;     // the true motion's own second difference (the floor)
  double median_filter_us = 0;         // per frame
  double pipeline_s = 0;               // host time in front end + BIT-VO + filter (source excluded)
  double sequence_s = 0;               // last frame stamp - first
  double wall_s = 0;                   // everything, rendering / reading the source included
};

// BIT-VO's covariance made fit for the filter: times `scale`; symmetrised
// if asymmetric (beyond 1e-9 relative) and its eigenvalues clamped to 1e-9
// of the largest if not positive definite (counted in w->vo_covariance_repaired);
// none if non-finite or without a positive eigenvalue (w->vo_covariance_rejected).
// Both judged in units of each block's largest variance (translation in map
// units, rotation in rad), so that the map's unit does not matter.
std::optional<fusion::Matrix6d> repair_pose_covariance(const fusion::Matrix6d& S, double scale, VioWarnings* w);

// Runs the whole source (it must have an IMU: std::invalid_argument
// otherwise); on_frame (if set) sees each frame as it is done.
VioRunResult run_vio(FrameSource& src, const VioRunOptions& o, const std::function<void(const VioFrame&)>& on_frame = {});

}  // namespace pipeline
