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
#include "pipeline/timing_median.hpp"

namespace pipeline {

struct VoRunOptions {
  kernels::FrontEndOptions front_end;
  std::string noise = "off";        // emulator noise preset: "off" or "device"
  bitvo::OdometryOptions odometry;  // its camera is replaced by the source's
  void validate() const;            // throws std::invalid_argument naming the field
};

struct VoFrame {
  bitvo::FrameStats stats;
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
  double wall_s = 0;
};

// The per-frame step of run_vo, for pipelines that interleave other work
// with it (run_vio): the front end and BIT-VO on one frame, with running totals.
class VoRunner {
 public:
  VoRunner(const dataset::PinholeRadTan& camera, const VoRunOptions& o);  // validates o
  VoFrame process(const SourceFrame& f);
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
  kernels::FrontEnd fe_;
  fpsp::Device dev_;
  fpsp::Image8 img_;
  VoRunResult r_;
  TimingMedian host_us_, fe_us_;
  int64_t t_first_ = 0;
  std::optional<Eigen::Vector3d> last_gt_;
};

// The Sim(3) ATE of `est` against `gt` (stamps associated within 0.1 ms), or
// none with fewer than 3 pairs or a degenerate alignment.
std::optional<eval::EvalResult> try_evaluate(const eval::Trajectory& gt, const eval::Trajectory& est, eval::Alignment a);

// Drops e's per-pose series (t_s, ate_trans_series, est_aligned,
// gt_associated; their memory is freed), keeping the statistics.
void drop_series(eval::EvalResult* e);

// Runs the whole source; on_frame (if set) sees each frame as it is done.
VoRunResult run_vo(FrameSource& src, const VoRunOptions& o, const std::function<void(const VoFrame&)>& on_frame = {});

}  // namespace pipeline
