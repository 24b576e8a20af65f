// The wiring of the emulated focal plane to BIT-VO (issue 5): frames from a
// source (a simulated sequence in memory or an EuRoC folder) go through the
// BIT-VO front end on an emulated SCAMP-5 (kernels::FrontEnd), and the
// readout alone reaches bitvo::Odometry. Only tools/ joins the two sides.
//
// Conventions: the estimate is the camera trajectory T_v_c in BIT-VO's vision
// frame; the ground truth, where the source has one, is the camera
// trajectory T_w_c = T_w_b T_b_c at the frame stamps. Both are eval::Pose
// lists (the fields named p_w_b / q_w_b hold the camera's pose). ATE is
// computed after a Sim(3) alignment (monocular: scale is unobservable).
// Timestamps int64_t ns.
//
// Memory over long runs (docs/reliability.md, "Long runs"): what grows with
// the run is only the trajectories kept for the TUM files and the ATE (one
// eval::Pose, 64 bytes, per frame and trajectory); the per-frame times are
// kept as bounded medians (pipeline/timing_median.hpp).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "bitvo/odometry.hpp"
#include "dataset/camera.hpp"
#include "eval/metrics.hpp"
#include "kernels/front_end.hpp"
#include "pipeline/source.hpp"
#include "pipeline/stages.hpp"
#include "pipeline/timing_median.hpp"

namespace pipeline {

// What integrate_gyro accepts: a sample faster than max_rate_rad_s or off the
// one before by more than max_jump_rad_s is a fault (as pipeline::ImuCheckOptions,
// ADIS16448 figures), and so is a stretch of more than max_gap_s without one.
struct GyroLimits {
  double max_rate_rad_s = 17.0;  // rad/s, > 0: |gyro| (the ADIS16448's 1000 deg/s range)
  double max_jump_rad_s = 8.0;   // rad/s, > 0: |gyro - previous| (a spike)
  double max_gap_s = 0.02;       // s, > 0: 8 periods at 400 Hz
  void validate() const;         // throws std::invalid_argument naming the field
};

struct VoRunOptions {
  kernels::FrontEndOptions front_end;
  std::string noise = "off";        // emulator noise preset: "off" or "device"
  bitvo::OdometryOptions odometry;  // its camera is replaced by the source's
  // Gyro-aided tracking (docs/bitvo.md): the source's gyro, integrated between
  // frame stamps and turned into the camera frame (q_i_c), is a rotation
  // prior of each pose (bitvo::RotationIncrement). Needs a source with an IMU.
  // The increment's variance per axis is n^2 dt + (b dt)^2: n the gyro noise
  // density (the source's), b the allowance below for a bias not subtracted.
  bool gyro_aided = false;
  double gyro_bias_sigma = 0.003;   // rad/s, >= 0: the gyro bias left after set_gyro_bias (none: all of it)
  GyroLimits gyro_limits;           // a frame with a fault gets no prior (counted)
  // The source and the front end each on a thread of their own, ahead of
  // BIT-VO (and the filter); the same results either way (pipeline/stages.hpp).
  StageLoopOptions stages;
  void validate() const;            // throws std::invalid_argument naming the field
};

struct VoFrame {
  bitvo::FrameStats stats;
  double source_us = 0;             // host time of the source (rendering or reading the image)
  double frontend_us = 0;           // host time of the emulated front end
  double device_time_us = 0;        // emulated device time of the frame
  std::optional<eval::Pose> gt_T_w_c;
};

struct VoRunResult {
  size_t frames = 0, tracked = 0, lost = 0, bad_frames = 0, bad_stamps = 0;
  int maps = 0;                     // initialisations (1 + re-initialisations)
  bool initialised = false;
  double first_pose_s = -1;         // seconds from the first frame to the first pose
  double path_length_m = 0;         // of the ground-truth camera over the frames
  eval::Trajectory estimate;        // valid poses only
  eval::Trajectory groundtruth;     // at every frame that has one
  std::optional<eval::EvalResult> ate_sim3;  // with ground truth and >= 3 associated poses
  double median_host_us = 0;        // median BIT-VO time per frame (front end excluded)
  double median_frontend_us = 0;
  double source_s = 0;              // host time of the source over the run (rendering, reading)
  bool pipelined = false;           // the source and the front end ran on threads of their own (VoRunOptions::stages)
  size_t gyro_frames = 0;           // tracked frames whose pose had the gyro prior (gyro_aided)
  size_t gyro_faults = 0;           // frames after the first without an increment: a non-finite or
                                    // out-of-range sample, no sample yet, or a stamp not after the last
  double wall_s = 0;
};

// The host side of run_vo, for pipelines that interleave other work with it
// (run_vio): BIT-VO on one sensed frame (pipeline/stages.hpp), with running
// totals.
class VoRunner {
 public:
  // Validates o; throws std::invalid_argument if o.gyro_aided and no imu.
  VoRunner(const dataset::PinholeRadTan& camera, const VoRunOptions& o, const std::optional<ImuInfo>& imu = {});
  VoFrame process(const SensedFrame& f);
  // The gyro bias (rad/s, IMU frame) subtracted from then on (gyro_aided),
  // e.g. a filter's estimate; zero until set.
  void set_gyro_bias(const Eigen::Vector3d& b_g) { gyro_bias_ = b_g; }
  // Room for this many frames in the trajectories (no reallocation, no
  // copy; untouched pages stay out of the resident set).
  void reserve(size_t frames);
  // Totals, medians and the Sim(3) ATE of everything processed (wall_s is
  // left to the caller). The trajectories are moved out, not copied: call
  // it once, at the end.
  VoRunResult take_result();

 private:
  VoRunOptions opt_;
  bitvo::Odometry vo_;
  VoRunResult r_;
  TimingMedian host_us_, fe_us_;
  int64_t t_first_ = 0;
  std::optional<Eigen::Vector3d> last_gt_;
  // The camera rotation since the last frame (integrate_gyro); none on the
  // first frame or a fault (counted).
  std::optional<bitvo::RotationIncrement> gyro_increment(const SourceFrame& sf);
  std::optional<ImuInfo> imu_;
  Eigen::Vector3d gyro_bias_ = Eigen::Vector3d::Zero();
  std::optional<fusion::ImuSample> last_imu_;  // the latest sample at or before the last frame
  std::optional<int64_t> last_frame_ns_;
};

// The IMU's rotation q_i0_i1 from t0_ns to t1_ns (>= t0_ns) by its gyro, less
// `bias` (rad/s): the rate is linear between samples (the rotation of each
// piece is Exp of its mean rate), and held after the last one when there is no
// `next`. `held` is the latest sample at or before t0_ns, `samples` those in
// (t0_ns, t1_ns] in stamp order (others are skipped), `next` the first after
// t1_ns. None without `held`, if a sample used breaks `limits` (a bad `next`
// is only left out, and its rate held instead), or if [t0_ns, t1_ns] has a
// stretch longer than limits.max_gap_s between the samples that cover it.
std::optional<Eigen::Quaterniond> integrate_gyro(const std::optional<fusion::ImuSample>& held,
                                                 const std::vector<fusion::ImuSample>& samples,
                                                 const std::optional<fusion::ImuSample>& next, int64_t t0_ns,
                                                 int64_t t1_ns, const Eigen::Vector3d& bias, const GyroLimits& limits);

// The Sim(3) ATE of `est` against `gt` (stamps associated within 0.1 ms), or
// none with fewer than 3 pairs or a degenerate alignment.
std::optional<eval::EvalResult> try_evaluate(const eval::Trajectory& gt, const eval::Trajectory& est, eval::Alignment a);

// Drops e's per-pose series (t_s, ate_trans_series, est_aligned,
// gt_associated; their memory is freed), keeping the statistics.
void drop_series(eval::EvalResult* e);

// Runs the whole source; on_frame (if set) sees each frame as it is done.
VoRunResult run_vo(FrameSource& src, const VoRunOptions& o, const std::function<void(const VoFrame&)>& on_frame = {});

}  // namespace pipeline
