// The loosely-coupled iterated EKF of BIT-VIO (issue 6), in the style of
// ethzasl_msf: IMU propagation at the IMU rate, BIT-VO camera poses as
// measurements (docs/fusion.md).
//
// Conventions:
// - Frames: w world (z up, gravity g_w = (0, 0, -9.81) m/s^2 by default),
//   i the IMU (= body b), c the camera, v the vision frame of BIT-VO
//   (arbitrary origin, orientation and scale). T_a_b maps points of b into a:
//   x_a = q_a_b * x_b + p_a_b. Hamilton unit quaternions.
// - Scale: lambda is in vision units per metre, i.e. a metric vector d_w
//   appears in the vision frame as lambda * R_w_v^T d_w (BIT-VO's
//   lengths = lambda * metres). p_w_v is metric (m, world frame).
// - Nominal state: p_w_i [m, w], v_w_i [m/s, w], q_w_i, b_g [rad/s], b_a
//   [m/s^2], lambda, q_i_c, p_w_v [m, w], q_w_v, p_i_c [m, i] (the camera in
//   the IMU frame: a calibration held fixed unless EkfOptions::estimate_p_i_c).
// - Error state (28), in this order (ErrorIndex):
//     dp (w) | dv (w) | dtheta (i frame) | db_g | db_a | dlambda |
//     dtheta_ic (c frame) | dp_wv (w) | dtheta_wv (v frame) | dp_ic (i)
//   vectors additive (x = x_hat + dx), rotations on the right
//   (q = q_hat * Exp(dtheta)), matching BIT-VO's pose covariance
//   (bitvo/types.hpp). x (+) e and x (-) y are boxplus / boxminus below.
// - IMU model: gyro = omega_i + b_g + n_g, acc = R_w_i^T (a_w - g_w) + b_a + n_a,
//   biases random walks; n are white with the continuous densities of
//   ImuNoiseParams.
// - Measurement: z = (p_v_c, q_v_c) with
//     p_v_c = lambda R_w_v^T (p_w_i + R_w_i p_i_c - p_w_v),
//     q_v_c = q_w_v^-1 q_w_i q_i_c,
//   and its 6x6 covariance over [dp (v, vision units); dtheta (c frame)],
//   true = measured (+) noise. Residual r = [z_p - h_p; Log(h_q^-1 z_q)].
// - Relative mode (stochastic cloning): fusion/relative.hpp.
// - Time: int64 nanoseconds. The filter's time is that of its last IMU
//   sample (or of its last update, if that was slightly ahead).
// - Delayed measurements (docs/fusion.md): the filter keeps buffer_s of
//   snapshots (state, covariance, clone, rates), the IMU samples and a log of
//   the applied events: absolute poses, clones, relative updates (with their
//   reclone) and clone drops. An event older than the filter's time is applied
//   at its own time: restore the last snapshot at or before it, apply it, then
//   re-propagate the later samples and re-apply the later events in time order
//   (equal times: in arrival order, IMU samples first), which gives exactly
//   the result of in-order processing. Re-applied updates are not gated
//   again. A fresh delayed update that is rejected (Outlier, failure) leaves
//   the state exactly as it was. Nothing clears the buffer but time (and
//   initialize), so memory stays bounded by buffer_s worth of samples,
//   events and snapshots.
// - Relative events (clone_pose, update_relative, drop_clone) must arrive in
//   time order among themselves (a relative pose refers to the clone held at
//   its time, i.e. the previous update's reclone); absolute poses and IMU
//   samples may interleave with them freely. A relative update or clone
//   older than the last relative event (so older than its clone) is TooOld
//   (clone_pose: false), as is anything before the oldest snapshot.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <vector>

namespace fusion {

constexpr int kErrorDim = 28;
constexpr int kImuErrorDim = 15;
using VectorEd = Eigen::Matrix<double, kErrorDim, 1>;
using MatrixEd = Eigen::Matrix<double, kErrorDim, kErrorDim>;
using Matrix15d = Eigen::Matrix<double, kImuErrorDim, kImuErrorDim>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6xEd = Eigen::Matrix<double, 6, kErrorDim>;
using MatrixEx6d = Eigen::Matrix<double, kErrorDim, 6>;

// Offsets of the error-state blocks.
struct ErrorIndex {
  static constexpr int p = 0, v = 3, theta = 6, b_g = 9, b_a = 12;
  static constexpr int lambda = 15, theta_ic = 16, p_wv = 19, theta_wv = 22, p_ic = 25;
};

// Continuous-time IMU noise densities (white noise n: PSD density^2; the
// discrete per-sample std is density / sqrt(dt)). Defaults: the seed
// paper's accelerometer figures and the EuRoC ADIS16448 gyroscope
// calibration (as sim/imu.hpp).
struct ImuNoiseParams {
  double acc_noise_density = 0.001865;     // m/s^2/sqrt(Hz), > 0
  double acc_random_walk = 0.002;          // m/s^3/sqrt(Hz), >= 0 (accelerometer bias)
  double gyro_noise_density = 1.6968e-4;   // rad/s/sqrt(Hz), > 0
  double gyro_random_walk = 1.9393e-5;     // rad/s^2/sqrt(Hz), >= 0 (gyroscope bias)
  void validate() const;  // throws std::invalid_argument naming the field
};

struct EkfOptions {
  ImuNoiseParams imu;
  Eigen::Vector3d gravity_w = Eigen::Vector3d(0.0, 0.0, -9.81);  // m/s^2, world frame, finite
  // The camera-in-IMU translation (NominalState::p_i_c) is a calibration.
  // false: held fixed (its covariance block is zero, whatever initialize is
  // given); true: estimated, from the prior initialize is given (observable
  // through rotation: the lever arm moves the camera), with this random walk.
  bool estimate_p_i_c = false;
  double p_i_c_random_walk = 0.0;      // m/sqrt(s), >= 0
  // Random walks of the vision states (model slow VO drift and let the
  // filter track them): variance grows by rw^2 dt per axis.
  double scale_random_walk = 1e-3;     // 1/sqrt(s), RELATIVE: var(lambda) grows by (rw lambda)^2 dt; >= 0
  double q_i_c_random_walk = 1e-5;     // rad/sqrt(s), >= 0
  double p_w_v_random_walk = 1e-4;     // m/sqrt(s), >= 0
  double q_w_v_random_walk = 1e-4;     // rad/sqrt(s), >= 0
  // The gauge (global position and yaw, shared by the IMU world and v) is
  // unobservable and the EKF is inconsistent along it unless it is held
  // (docs/fusion.md). true: no random walk on p_w_v nor on the yaw of q_w_v
  // (about -g_w), so a gauge anchored at initialisation (anchor_gauge()) stays so.
  bool anchor_gauge = true;
  // Iterated update (Gauss-Newton IEKF).
  int max_iterations = 5;              // linearisations per update, >= 1 (1: plain EKF)
  double convergence_threshold = 1e-6; // norm of the correction step (mixed units) that stops iterating, > 0
  // Mahalanobis gate on the first linearisation: r^T S^-1 r > gate_chi2 is
  // an outlier. Default: chi-square 6 dof, 99.9 % (22.458). <= 0 disables.
  double gate_chi2 = 22.458;
  // After this many consecutive gated poses the next one is applied without
  // the gate (a diverged, overconfident filter would otherwise reject every
  // pose for ever; seen with max_iterations = 1). 0: never bypass.
  int max_consecutive_outliers = 10;
  double max_imu_gap_s = 0.05;         // s, > 0: longer IMU steps are still integrated but reported (Gap)
  double max_extrapolation_s = 0.005;  // s, >= 0: how far past the last IMU sample a pose may lie (last sample held)
  double buffer_s = 0.5;               // s, >= 0: history kept for delayed poses (0: none)
  void validate() const;  // throws std::invalid_argument naming the field
};

struct NominalState {
  int64_t t_ns = 0;
  Eigen::Vector3d p_w_i = Eigen::Vector3d::Zero();             // m, world
  Eigen::Vector3d v_w_i = Eigen::Vector3d::Zero();             // m/s, world
  Eigen::Quaterniond q_w_i = Eigen::Quaterniond::Identity();
  Eigen::Vector3d b_g = Eigen::Vector3d::Zero();               // rad/s
  Eigen::Vector3d b_a = Eigen::Vector3d::Zero();               // m/s^2
  double lambda = 1.0;                                         // vision units per metre, > 0
  Eigen::Quaterniond q_i_c = Eigen::Quaterniond::Identity();
  Eigen::Vector3d p_w_v = Eigen::Vector3d::Zero();             // m, world
  Eigen::Quaterniond q_w_v = Eigen::Quaterniond::Identity();
  Eigen::Vector3d p_i_c = Eigen::Vector3d(0.006, 0.04, 0.07);  // m, camera in IMU (i frame)
};

// x (+) e and the inverse x (-) y (= e with x = y (+) e), per the error state above.
NominalState boxplus(const NominalState& x, const VectorEd& e);
VectorEd boxminus(const NominalState& x, const NominalState& y);

// P with the gauge anchored: the p_w_v block and the yaw direction of
// dtheta_wv (u = R_w_v^T (-g_w / |g_w|), the world vertical in v) replaced by
// sigma^2 (cross-covariances removed), the rest of dtheta_wv (roll, pitch of
// v, observable through gravity) kept. sigma [m, rad] > 0 (e.g. 1e-6).
MatrixEd anchor_gauge(const NominalState& x, const MatrixEd& P, const Eigen::Vector3d& gravity_w, double sigma);

// The filter's own IMU sample (independent of the simulator).
struct ImuSample {
  int64_t t_ns = 0;
  Eigen::Vector3d acc = Eigen::Vector3d::Zero();   // m/s^2, IMU frame (specific force)
  Eigen::Vector3d gyro = Eigen::Vector3d::Zero();  // rad/s, IMU frame
};

// One IMU step of the mean with constant bias-corrected rates over dt (the
// exact solution: R Exp(w dt), closed-form velocity and position integrals),
// and the error-state transition F (15x15, closed form; the bias-to-p/v
// blocks to first order in w dt) and discrete noise Qd (15x15, trapezoidal
// in F). Only the IMU part of x changes. F or Qd may be null.
NominalState imu_step(const NominalState& x, const Eigen::Vector3d& acc, const Eigen::Vector3d& gyro, double dt,
                      const Eigen::Vector3d& gravity_w, const ImuNoiseParams& noise, Matrix15d* F, Matrix15d* Qd);

// The measurement function and its Jacobian d h(x (+) e) (-) h(x) / de at
// e = 0 (6x28, rows [p; theta], theta on the right of q_v_c).
void measure_pose(const NominalState& x, Eigen::Vector3d* p_v_c, Eigen::Quaterniond* q_v_c);
Matrix6xEd measurement_jacobian(const NominalState& x);
// Residual r(x) = [z_p - h_p(x); Log(h_q(x)^-1 z_q)] and its Jacobian -dr/de
// (the rotation rows are Jl^-1(r_theta) times those of measurement_jacobian).
Vector6d pose_residual(const NominalState& x, const Eigen::Vector3d& z_p, const Eigen::Quaterniond& z_q,
                       Matrix6xEd* H);

enum class InitStatus { Ok, NonFiniteState, InvalidScale, InvalidCovariance };
enum class PredictStatus {
  Ok,
  Gap,             // integrated, but the step exceeded max_imu_gap_s
  NotInitialized,  // ignored
  NonFinite,       // ignored: NaN/inf in the sample
  OutOfOrder,      // ignored: not later than the last sample
  NumericalFailure // ignored: the step produced a non-finite state (state kept)
};
enum class UpdateStatus {
  Applied,
  Outlier,             // gated by the Mahalanobis test, state unchanged
  NotInitialized,
  InvalidMeasurement,  // non-finite position or quaternion, or zero quaternion
  InvalidCovariance,   // R non-finite, not symmetric or not positive definite
  TooOld,              // before the oldest buffered state
  TooNew,              // more than max_extrapolation_s past the last IMU sample
  NumericalFailure,    // S singular or a non-finite / non-SPD result: state unchanged
  NoClone              // update_relative without a clone (clone_pose first)
};
const char* to_string(UpdateStatus s);
const char* to_string(PredictStatus s);

// A stochastic clone of the IMU pose (fusion/relative.hpp): error [dp (w); dtheta (i, right)].
struct PoseClone {
  int64_t t_ns = 0;
  Eigen::Vector3d p_w_i = Eigen::Vector3d::Zero();  // m, world
  Eigen::Quaterniond q_w_i = Eigen::Quaterniond::Identity();
};

// Diagnostics of the last update_pose / update_relative call (replays of buffered poses excluded).
struct UpdateInfo {
  UpdateStatus status = UpdateStatus::NotInitialized;
  int iterations = 0;            // linearisations used
  double mahalanobis_sq = 0;     // r^T S^-1 r at the first linearisation
  double last_step_norm = 0;     // norm of the last IEKF correction step
  int replayed_imu = 0;          // IMU samples re-propagated (delayed pose)
  int replayed_poses = 0;        // later poses (absolute or relative) re-applied (delayed pose)
  bool gate_bypassed = false;    // applied ungated after max_consecutive_outliers rejections
};

class Ekf {
 public:
  explicit Ekf(const EkfOptions& opt = {});  // validates opt (throws std::invalid_argument)

  // Sets the state (quaternions normalised) and covariance (symmetrised);
  // clears the history. The state is invalid until this returns Ok. With
  // p_i_c fixed (EkfOptions::estimate_p_i_c false) its rows and columns of P
  // are set to zero and the rest must be SPD; estimated, all of P must be.
  InitStatus initialize(const NominalState& x, const MatrixEd& P);
  bool initialized() const { return initialized_; }

  // Integrates from the filter's time to s.t_ns, with the mean of the
  // previous and this sample's rates (the first sample after initialize is
  // held backwards). A sample at exactly the initial time only primes it.
  PredictStatus propagate(const ImuSample& s);

  // Fuses the camera pose T_v_c measured at t_ns with covariance R (see the
  // top of the file). A pose older than the filter's time is applied at its
  // own time from the buffer, and later IMU samples and events re-applied
  // (also across clones and relative updates).
  UpdateStatus update_pose(int64_t t_ns, const Eigen::Vector3d& p_v_c, const Eigen::Quaterniond& q_v_c,
                           const Matrix6d& R);

  // Relative mode (fusion/relative.hpp). clone_pose(t_ns) clones p_w_i,
  // q_w_i at t_ns with their covariance and cross-covariance, replacing any
  // clone; a t_ns in the past is applied from the buffer (restore the
  // snapshot at t_ns, clone, re-propagate and re-apply the later samples
  // and events), one up to max_extrapolation_s ahead by holding the last
  // rates (as update_pose). false (nothing done) if not initialized, too new,
  // before the buffer or older than the last relative event (top of file).
  // The clone stays fixed while its cross-covariance follows F, and absolute
  // poses update it too. clone_pose() clones at the filter's time; false if
  // the state runs ahead of the last IMU sample.
  bool clone_pose(int64_t t_ns);
  bool clone_pose();
  // Drops the clone at the filter's time (logged, so a replay from before
  // it drops it again); nothing if there is none.
  void drop_clone();
  bool has_clone() const { return clone_.active; }
  const PoseClone& clone() const { return clone_.c; }
  const Matrix6d& clone_covariance() const { return clone_.P_cc; }
  const MatrixEx6d& clone_cross_covariance() const { return clone_.P_xc; }  // E[e_x e_c^T]
  // Fuses z = T_v_c(clone)^-1 T_v_c(t_ns) (p_rel in vision units) with
  // covariance R, iterated and gated as update_pose, against the clone held
  // at t_ns. Older than the filter's time: applied at t_ns from the buffer
  // (the snapshot there carries the clone), recloned there if asked, later
  // samples and events re-applied; up to max_extrapolation_s ahead: the
  // last rates held. Applied: the clone is replaced by the pose at t_ns
  // (reclone) or dropped. TooOld: older than the last relative event (e.g.
  // its clone) or than the buffer; TooNew: beyond max_extrapolation_s;
  // NoClone: no clone held. Rejected: the state is untouched.
  UpdateStatus update_relative(int64_t t_ns, const Eigen::Vector3d& p_rel, const Eigen::Quaterniond& q_rel,
                               const Matrix6d& R, bool reclone = true);
  // The same at the filter's current time (call it right after the IMU
  // sample nearest the camera frame); TooNew if the state runs ahead of the
  // last IMU sample.
  UpdateStatus update_relative(const Eigen::Vector3d& p_rel, const Eigen::Quaterniond& q_rel, const Matrix6d& R,
                               bool reclone = true);

  // Sizes of the delayed-measurement buffers (each bounded by buffer_s).
  struct BufferSizes {
    size_t snapshots = 0, imu = 0, events = 0;
  };
  BufferSizes buffer_sizes() const { return BufferSizes{history_.size(), imu_.size(), events_.size()}; }

  const NominalState& state() const { return x_; }
  const MatrixEd& covariance() const { return P_; }
  const UpdateInfo& last_update() const { return info_; }
  const EkfOptions& options() const { return opt_; }

 private:
  enum class EventKind { Absolute, Relative, Clone, Drop };
  // A logged event (p, q, R: the measurement of Absolute / Relative).
  struct Event {
    EventKind kind;
    int64_t t_ns;
    Eigen::Vector3d p;
    Eigen::Quaterniond q;
    Matrix6d R;
    bool reclone;  // Relative: clone at t_ns once applied
  };
  struct CloneState {
    bool active = false;
    PoseClone c;
    MatrixEx6d P_xc = MatrixEx6d::Zero();
    Matrix6d P_cc = Matrix6d::Identity();
  };
  struct Snapshot {
    NominalState x;
    MatrixEd P;
    CloneState clone;
    ImuSample prev;  // the rates at x.t_ns (start of the next step)
    bool has_prev;
  };
  // Integration from the current time to t with rates (prev + s) / 2 at the step.
  bool step(const ImuSample& s, double* dt_out);
  // Holds / interpolates the rates up to t (next: the following sample, if known).
  bool advance_to(int64_t t_ns, const ImuSample* next);
  // Applies one event at the current time (gate: Mahalanobis test on).
  UpdateStatus apply(const Event& m, UpdateInfo* info, bool gate);
  // The iterated update over the state and, if active, the clone. residual
  // returns r and fills -dr/de_x, -dr/de_c.
  template <class Residual>
  UpdateStatus iterate(const Residual& residual, const Matrix6d& R, UpdateInfo* info, bool gate);
  void take_clone();  // clones the current pose (the snapshot of now follows)
  void set_clone_snapshot();  // the clone changed: refresh the snapshot of now
  // The time handling of every event (fresh outcome in info, whose
  // gate_bypassed says whether to gate).
  UpdateStatus fuse(const Event& m, UpdateInfo* info);
  // update_relative after its input checks: the time, clone and gate rules.
  UpdateStatus relative_event(int64_t t_ns, const Eigen::Vector3d& p_rel, const Eigen::Quaterniond& q_rel,
                              const Matrix6d& R, bool reclone);
  // Restores the last snapshot at or before t_ns and re-processes the later
  // IMU samples and events (plus `fresh`, whose outcome goes to `fresh_info`;
  // if it is not applied everything is put back as it was).
  // False if no snapshot is old enough (state untouched).
  bool replay_from(int64_t t_ns, const Event* fresh, UpdateInfo* fresh_info);
  void push_snapshot();
  void prune();

  EkfOptions opt_;
  bool initialized_ = false;
  NominalState x_;
  MatrixEd P_ = MatrixEd::Identity();
  ImuSample prev_;
  bool has_prev_ = false;
  bool has_imu_ = false;
  int64_t last_imu_ns_ = 0;        // newest sample accepted
  int consecutive_outliers_ = 0;   // fresh poses gated in a row
  int consecutive_rel_outliers_ = 0;  // relative updates gated in a row
  CloneState clone_;
  UpdateInfo info_;
  std::deque<Snapshot> history_;   // after every step / update, in time order
  std::deque<ImuSample> imu_;      // samples received, in time order
  std::deque<Event> events_;       // applied events, in time order
  int64_t last_relative_ns_ = 0;   // time of the newest relative event (if has_relative_)
  bool has_relative_ = false;
  bool hold_prune_ = false;        // pruning waits (replay, trial update) so a rejection can be undone
};

// Attitude from gravity while still: the mean accelerometer a_m measures
// -R_w_i^T g_w, so roll and pitch are the minimal rotation taking a_m / |a_m|
// to -g_w / |g_w|; yaw is unobservable and left at that minimal rotation's
// (premultiply by a rotation about world z to set it). The gyroscope bias is
// the mean gyro. Of the accelerometer bias only the component along the
// reading is observable: the known |g_w| makes it |a_m| - |g_w|; across it
// the bias and the tilt are one unknown (b_a holds none of it).
enum class AlignStatus { Ok, NoSamples, NonFinite, NotStill };
struct GravityAlignment {
  AlignStatus status = AlignStatus::NoSamples;
  Eigen::Quaterniond q_w_i = Eigen::Quaterniond::Identity();
  Eigen::Vector3d b_g = Eigen::Vector3d::Zero();  // rad/s
  Eigen::Vector3d b_a = Eigen::Vector3d::Zero();  // m/s^2, IMU frame: (|a_m| - |g_w|) a_m / |a_m|
  double acc_norm = 0;                            // m/s^2, |mean acc|
};
// NotStill: | |mean acc| - |g_w| | > acc_tolerance [m/s^2] or the gyro
// spread (RMS about its mean) > gyro_tolerance [rad/s].
GravityAlignment attitude_from_gravity(const std::vector<ImuSample>& samples, const Eigen::Vector3d& gravity_w,
                                       double acc_tolerance = 0.3, double gyro_tolerance = 0.05);

// Motion onset at the end of a record that starts still, for a still start
// that averages as long as the IMU stays still. The last `span_s` of the
// samples are compared with all the samples before them: if, on any axis,
// the mean accelerometer or gyro reading of the span departs from theirs by
// more than `sigmas` standard errors, the index of the span's first sample
// is returned. The per-sample spread is the earlier samples' own (vibration
// counts), floored at the noise densities of `noise`. nullopt: no onset, or
// fewer than 2 samples on either side. Call it as each sample arrives.
std::optional<size_t> motion_onset(const std::vector<ImuSample>& samples, const ImuNoiseParams& noise, double span_s,
                                   double sigmas);

}  // namespace fusion
