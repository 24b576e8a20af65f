// `bitvio run`: the emulated front end, BIT-VO and BIT-VIO on one or more
// sequences (EuRoC folders or simulator configurations; none: the built-in
// A..H suite rendered in memory), with trajectories, a JSON report, plots and
// a Table I-shaped summary (docs/results.md).
#pragma once

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "pipeline/vio_run.hpp"
#include "sim_args.hpp"

namespace bitvio_cli {

inline const pipeline::VioRunOptions& pipeline_defaults() {
  static const pipeline::VioRunOptions o;
  return o;
}

// Fault injection (pipeline/faults.hpp, docs/reliability.md): all off by default.
struct FaultArgs {
  double drop_frames = 0;         // share of frames dropped
  std::string frame_burst;        // T:N[:PERIOD]: N frames lost from T s, every PERIOD s
  double frame_reorder = 0;       // share of frames delivered after their successor
  double frame_jitter_us = 0;     // us, sigma on frame stamps
  std::string imu_gap;            // T:DUR[:PERIOD]: IMU samples removed for DUR s from T s
  double imu_spikes = 0;          // share of IMU samples spiked
  std::string imu_spike_size;     // ACC:GYRO, m/s^2 and rad/s
  double imu_jitter_us = 0;       // us, sigma on IMU stamps
  double imu_reorder = 0;         // share of IMU samples swapped with their predecessor
  std::string vo_blackout;        // T:DUR[:PERIOD]: BIT-VO's poses withheld
  double vo_outliers = 0;         // share of BIT-VO poses perturbed
  std::string vo_outlier_size;    // M:DEG
  std::string vo_scale_step;      // T:FACTOR: BIT-VO's positions scaled by FACTOR from T s (within that map)
  std::string p_i_c_error;        // X:Y:Z, m: added to the camera-in-IMU translation the filter is given
  std::string corrupt_images;     // SHARE[:KIND], KIND block | noise | black
  uint64_t seed = 1;
};

struct RunArgs {
  std::vector<std::string> datasets;  // empty: the suite A..H
  std::string out;                    // empty: print only
  std::string mode = "relative", noise = "off";
  double relative_interval = pipeline_defaults().relative_interval_s;       // s
  double vo_latency = pipeline_defaults().vo_latency_s;                     // s
  double vo_covariance_scale = pipeline_defaults().vo_covariance_scale;     // variance factor
  double gyro_vo_covariance_scale = pipeline_defaults().gyro_vo_covariance_scale;  // variance factor, gyro-aided poses
  double relative_scale_sigma = pipeline_defaults().relative_scale_sigma;   // relative
  double ambiguity_sigma = pipeline_defaults().ambiguity_sigma_rad;         // rad
  double scale_random_walk = pipeline_defaults().ekf.scale_random_walk;     // 1/sqrt(s), relative
  double scale_window = pipeline_defaults().scale_window_s;                 // s
  int scale_refit = pipeline_defaults().scale_refit_outliers;               // gated poses in a row, 0: never
  double scale_refit_timeout = pipeline_defaults().scale_refit_timeout_s;   // s
  double scale_refit_ratio = pipeline_defaults().scale_refit_ratio;         // > 1
  double output_smoothing = pipeline_defaults().output_smoothing_s;         // s
  double still_max_window = pipeline_defaults().still_max_window_s;         // s
  int align_windows = pipeline_defaults().align_windows;                    // disjoint agreeing alignment windows, >= 1
  int align_refute = pipeline_defaults().align_refute_poses;                // poses fused after an alignment, >= 0
  bool estimate_p_i_c = pipeline_defaults().ekf.estimate_p_i_c;             // camera-in-IMU translation in the state
  double extrinsic_sigma = pipeline_defaults().extrinsic_translation_sigma; // m, its prior when estimated
  bool no_progress = false, json = false, no_plots = false;
  bool gyro_aided = pipeline_defaults().vo.gyro_aided;                     // gyro rotation prior in BIT-VO's tracking
  bool one_thread = !pipeline_defaults().vo.stages.pipelined;              // --one-thread
  bool unconditioned_gyro_poses = !pipeline_defaults().condition_gyro_poses;  // gyro-aided poses: the points' covariance as it is
  std::vector<std::string> bitvo;     // --bitvo KEY=VALUE: BIT-VO's options by name
  std::string imu_noise;              // --imu-noise ACC_N:GYRO_N:ACC_RW:GYRO_RW; empty: the source's
  SimArgs sim;
  FaultArgs faults;
};

// The fault options the arguments describe; throws std::invalid_argument
// naming the command-line option.
void make_faults(const FaultArgs& a, pipeline::SourceFaultOptions* source, pipeline::VoFaultOptions* vo);

// Adds the `run` subcommand's options to `c`.
void add_run_options(CLI::App* c, RunArgs& a);
int cmd_run(const RunArgs& a);

}  // namespace bitvio_cli
