// Visual-inertial alignment: initialises BIT-VIO from a window of monocular
// VO poses and the IMU samples covering it, without the sensor starting still
// (loosely coupled; docs/fusion_init.md has the equations).
//
// Conventions (as fusion/ekf.hpp):
// - Frames: w world (gravity gravity_w), i the IMU, c the camera, v BIT-VO's
//   vision frame (arbitrary origin, orientation and scale). T_a_b maps points
//   of b into a: x_a = q_a_b * x_b + p_a_b. Hamilton unit quaternions.
// - Scale: lambda is in vision units per metre (BIT-VO's lengths =
//   lambda * metres); s = 1 / lambda is metres per vision unit. The linear
//   system is that of VINS-Mono written for lambda times the unknowns
//   (docs/fusion_init.md: it keeps VO noise out of the design matrix).
// - "Metric v": the v frame's axes with metric lengths (a vector of v times
//   s). Gravity g_v and the velocities v_k are first estimated there; the
//   world frame is then w = R_w_v (metric v), yaw about gravity free.
// - The camera-IMU extrinsics (q_i_c, p_i_c) are fixed and known; the
//   metric IMU position in v is p_k = s p_v_c(k) - R_v_i(k) p_i_c with
//   R_v_i = R_v_c R_i_c^T.
// - IMU model: gyro = omega_i + b_g + n, acc = R_v_i^T (a_v - g_v) + b_a + n.
// - Time: int64 nanoseconds; durations in seconds.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "fusion/ekf.hpp"

namespace fusion {

// One VO camera pose T_v_c (vision units, the camera in v).
struct VisualPose {
  int64_t t_ns = 0;
  Eigen::Vector3d p_v_c = Eigen::Vector3d::Zero();              // vision units, v frame
  Eigen::Quaterniond q_v_c = Eigen::Quaterniond::Identity();    // camera to v (normalised internally)
};

struct ViAlignOptions {
  Eigen::Quaterniond q_i_c = Eigen::Quaterniond::Identity();    // camera to IMU rotation (fixed), non-zero
  Eigen::Vector3d p_i_c = Eigen::Vector3d(0.006, 0.04, 0.07);   // m, camera in IMU (as EkfOptions), finite
  Eigen::Vector3d gravity_w = Eigen::Vector3d(0.0, 0.0, -9.81); // m/s^2, world frame, finite, non-zero
  // Poses are subsampled to keyframes at about this spacing (>= 0; 0: every
  // pose). The last pose is always a keyframe (the state is reported there).
  double keyframe_interval_s = 0.1;  // s
  double min_duration_s = 0.8;       // s, >= 0: first to last keyframe needed (else TooShort)
  int min_keyframes = 6;             // >= 4 (the linear system needs 6(n-1) > 3n+4 rows)
  bool estimate_gyro_bias = true;    // false: b_g below is used as is
  // Gyroscope bias: the starting point of its estimate, or the value used
  // when estimate_gyro_bias is false. rad/s, IMU frame, finite.
  Eigen::Vector3d b_g = Eigen::Vector3d::Zero();
  // Accelerometer bias, assumed known (m/s^2, IMU frame, finite): in a
  // window of about a second it is nearly indistinguishable from a tilt of
  // gravity (it only separates from it through rotation), and estimating it
  // makes the scale much less certain. The filter refines it afterwards.
  Eigen::Vector3d b_a = Eigen::Vector3d::Zero();
  // NotObservable if the least-squares relative 1-sigma of the scale (its
  // covariance scaled by the residual variance) exceeds this. > 0.
  double max_scale_rel_sigma = 0.1;
  int gravity_refinements = 4;       // >= 0: iterations of the |g_v| = |gravity_w| refinement (0: rescale only)
  int gyro_bias_iterations = 2;      // >= 1: re-preintegrations of the gyro bias estimate
  // Noise model of the weighted (generalised) least squares: the per-pair
  // rows share poses, so their VO errors are correlated, and the fitted
  // rotations and gyro bias carry an error common to all rows. Only the
  // ratios matter for the estimate (the reported sigmas are rescaled by the
  // residual anyway). The VO rotation noise is not an option: it is
  // measured from the residual of the rotation fit (rotation_rms).
  ImuNoiseParams imu;                // IMU densities (as EkfOptions::imu), validated
  // VO position noise per pose, expressed in METRES (vision units / lambda:
  // the weighting is fixed before lambda is known). >= 0, finite.
  double vo_sigma_p_m = 1e-3;
  // IMU samples must bracket every keyframe, with no step longer than this
  // inside the window (else NoImu). s, > 0.
  double max_imu_gap_s = 0.05;
  void validate() const;  // throws std::invalid_argument naming the field
};

enum class ViAlignStatus {
  Ok,
  TooFewPoses,    // fewer than min_keyframes keyframes
  TooShort,       // keyframes span less than min_duration_s
  NoImu,          // IMU samples missing at the ends of or inside the window
  NonFinite,      // NaN / inf (or a zero quaternion) in a pose or an IMU sample
  NotObservable,  // degenerate motion: rank-deficient system or scale relative sigma > max_scale_rel_sigma
  BadScale        // the solved scale is not positive
};
const char* to_string(ViAlignStatus s);

struct ViAlignment {
  ViAlignStatus status = ViAlignStatus::TooFewPoses;
  double lambda = 0;                     // vision units per metre (0 unless the system was solved)
  double lambda_rel_sigma = 0;           // relative 1-sigma of lambda from the LS covariance scaled by the residual variance (+inf if lambda came out 0)
  Eigen::Vector3d g_v = Eigen::Vector3d::Zero();  // m/s^2, gravity in metric v (|g_v| = |gravity_w|)
  double g_free_norm = 0;                // m/s^2, |g_v| of the unconstrained solve (a diagnostic: far from |gravity_w| hints at bad extrinsics, timing or b_a)
  double tilt_sigma = 0;                 // rad, 1-sigma of the gravity direction (largest axis of its tangent plane)
  Eigen::Vector3d b_g = Eigen::Vector3d::Zero();  // rad/s, IMU frame
  // Minimal rotation taking g_v to gravity_w (FromTwoVectors): the world's
  // yaw about gravity is unobservable and left at that of the minimal
  // rotation, so w is v tilted to level (premultiply by a rotation about
  // gravity_w to choose another heading).
  Eigen::Quaterniond q_w_v = Eigen::Quaterniond::Identity();
  std::vector<int64_t> t_ns;             // the keyframes used, ns
  std::vector<Eigen::Vector3d> v_w_i;    // m/s, world frame: IMU velocity at each keyframe (R_w_v v_k)
  double v_sigma = 0;                    // m/s, 1-sigma of the last velocity (RMS over axes)
  // The filter state at the LAST keyframe: t_ns, p_w_v = 0, q_w_v above,
  // lambda, q_i_c, p_w_i = R_w_v (s p_v_c - R_v_i p_i_c) and
  // q_w_i = q_w_v q_v_c q_i_c^-1 from the last VO pose, v_w_i, b_g, b_a.
  NominalState state;
  double residual_rms = 0;               // m, RMS (unweighted) residual of the final linear system (velocity rows times dt)
  double rotation_rms = 0;               // rad, RMS of the VO rotations about the gyro fit (large: wrong q_i_c, time offset or VO)
  int iterations = 0;                    // gravity refinements done
};

// Aligns VO poses (any order; duplicates of a stamp dropped) with the IMU
// samples (any order) covering them. Throws std::invalid_argument only for
// invalid options; bad data gives a status (never NaN). Only status Ok
// fills state and v_w_i; NotObservable / BadScale still report lambda,
// lambda_rel_sigma, g_v, b_g as diagnostics where they were computed.
ViAlignment align_visual_inertial(const std::vector<VisualPose>& poses, const std::vector<ImuSample>& imu,
                                  const ViAlignOptions& o);

// Preintegrated IMU between two stamps, in the frame i_a of the first:
//   dR = R_v_i(a)^T R_v_i(b),
//   beta  = R_v_i(a)^T (v_b - v_a - g dt),
//   alpha = R_v_i(a)^T (p_b - p_a - v_a dt - g dt^2 / 2)
// for any frame in which g is gravity. The rates are interpolated linearly
// at ta and tb and integrated per sample step with the step's mean
// bias-corrected rates held constant (exact integration of that piecewise
// constant model, as fusion::imu_step).
struct ImuPreintegration {
  double dt = 0;                                               // s, tb - ta
  Eigen::Quaterniond dR = Eigen::Quaterniond::Identity();      // R_i(a)_i(b)
  Eigen::Vector3d alpha = Eigen::Vector3d::Zero();             // m, frame i_a
  Eigen::Vector3d beta = Eigen::Vector3d::Zero();              // m/s, frame i_a
  // Bias Jacobians: dR(b_g + d) ~= dR(b_g) Exp(J_R_bg d) (rad per rad/s),
  // alpha(b_g + d) ~= alpha + J_alpha_bg d (m per rad/s), beta likewise (m/s
  // per rad/s); first order in the rotation within each sample step.
  Eigen::Matrix3d J_R_bg = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d J_alpha_bg = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d J_beta_bg = Eigen::Matrix3d::Zero();
  bool ok = false;  // false: samples do not bracket [ta, tb], tb <= ta, or a gap > max_gap_s
};
// samples in time order (strictly increasing stamps).
ImuPreintegration preintegrate_imu(const std::vector<ImuSample>& samples, int64_t ta_ns, int64_t tb_ns,
                                   const Eigen::Vector3d& b_g, const Eigen::Vector3d& b_a, double max_gap_s);

}  // namespace fusion
