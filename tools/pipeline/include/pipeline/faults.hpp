// Fault injection for the BIT-VIO pipeline (issue 7, docs/reliability.md):
// faults a user can switch on to see how `bitvio run` copes.
//
// - Source faults (SourceFaultOptions) act on what a FrameSource delivers,
//   through the decorator FaultySource, so they work on simulated and EuRoC
//   sources alike: dropped frames (at random and in bursts), frames delivered
//   after their successor, frame and IMU stamp jitter, IMU gaps, IMU spikes,
//   swapped IMU samples, corrupted images.
// - VO faults (VoFaultOptions, in VioRunOptions::vo_faults) act on the link
//   from BIT-VO to the filter inside run_vio: a blackout (BIT-VO keeps
//   running, its poses are withheld from the filter) and outlier poses
//   (perturbed, covariance unchanged).
// The ground truth is never altered (a jittered frame's truth is the pose at
// the instant the image was taken, relabelled with the delivered stamp, so
// the ATE compares each delivered frame with the truth of that image).
//
// Conventions: times of windows in seconds from the first frame's stamp (the
// source's own, before jitter); stamps int64_t ns; a share is the
// probability of each item (frame, sample, pose) independently; every
// fault is off by default and injection is deterministic for a given seed
// and input. Each fault draws from its own random stream (seed and fault),
// so switching one fault on does not change where another one falls.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <random>
#include <string>

#include "pipeline/source.hpp"

namespace pipeline {

// A span of time, optionally repeated: [start_s + k period_s,
// start_s + k period_s + duration_s) for k = 0, 1, ... (k = 0 only if
// period_s is 0).
struct FaultWindow {
  double start_s = 0;     // s from the first frame, >= 0
  double duration_s = 0;  // s, >= 0; 0: off
  double period_s = 0;    // s, 0: once, else > duration_s
  bool active() const { return duration_s > 0; }
  bool contains(double t_s) const;
  // Throws std::invalid_argument naming `owner`.`name` and the field.
  void validate(const std::string& owner, const std::string& name) const;
};

enum class ImageCorruption {
  Block,       // a rectangle (1/4 to 1/2 of each side) set to black or to white
  SaltPepper,  // corrupt_pixel_share of the pixels set to black or white
  Black        // the whole frame black (a dead exposure)
};
const char* to_string(ImageCorruption k);
ImageCorruption parse_image_corruption(const std::string& s);  // "block" | "noise" | "black"; throws std::invalid_argument

struct SourceFaultOptions {
  uint64_t seed = 1;                  // of every random choice below
  double drop_share = 0;              // [0, 1): frames dropped (their IMU samples still arrive, with the next frame)
  // Bursts: burst_frames consecutive frames lost from the first frame at or
  // after burst_start_s, repeated every burst_period_s (0: once).
  int burst_frames = 0;               // >= 0; 0: off
  double burst_start_s = 0;           // s, >= 0
  double burst_period_s = 0;          // s, >= 0; 0: once
  double frame_reorder_share = 0;     // [0, 1]: frames delivered after their successor (never two in a row)
  double frame_jitter_s = 0;          // s, >= 0: Gaussian sigma added to each frame's stamp
  FaultWindow imu_gap;                // IMU samples with (source) stamps inside are removed
  double imu_spike_share = 0;         // [0, 1]: samples given a spike (never two in a row)
  double imu_spike_acc_m_s2 = 100;    // m/s^2, >= 0: added to the accelerometer along a random direction
  double imu_spike_gyro_rad_s = 10;   // rad/s, >= 0: added to the gyro along a random direction
  double imu_jitter_s = 0;            // s, >= 0: Gaussian sigma added to each IMU stamp
  double imu_reorder_share = 0;       // [0, 1]: samples swapped with their predecessor (pairs never overlap)
  double corrupt_share = 0;           // [0, 1]: delivered frames whose image is corrupted
  ImageCorruption corrupt_kind = ImageCorruption::Block;
  double corrupt_pixel_share = 0.05;  // (0, 1]: SaltPepper's share of pixels
  bool any() const;                   // some fault is on
  void validate() const;              // throws std::invalid_argument naming the field
};

// What FaultySource did (exact counts).
struct SourceFaultCounts {
  size_t frames_in = 0;           // frames read from the wrapped source
  size_t frames_dropped = 0;      // at random (drop_share)
  size_t frames_burst_lost = 0;   // in bursts
  size_t frames_reordered = 0;    // delivered after their successor
  size_t frames_jittered = 0;     // stamps moved
  size_t images_corrupted = 0;
  size_t imu_in = 0;              // samples read from the wrapped source
  size_t imu_removed = 0;         // in a gap
  size_t imu_spiked = 0;
  size_t imu_jittered = 0;
  size_t imu_reordered = 0;       // swapped pairs
  size_t total() const;           // faults injected (frames_in and imu_in excluded)
};

// A FrameSource that delivers another source's frames with the faults of
// SourceFaultOptions. It reads up to three frames ahead of what it delivers:
// the IMU samples are a stream of their own, handed out with the first
// delivered frame whose stamp is not before them (so a dropped frame's
// samples come with the next one), and imu_next peeks at the stream.
class FaultySource final : public FrameSource {
 public:
  FaultySource(FrameSource& inner, const SourceFaultOptions& o);  // validates o
  bool next(SourceFrame& f) override;
  size_t size() const override { return inner_.size(); }  // frames in (some may be dropped)
  dataset::PinholeRadTan camera() const override { return inner_.camera(); }
  std::string name() const override { return inner_.name(); }
  std::optional<ImuInfo> imu() const override { return inner_.imu(); }
  const SourceFaultCounts& counts() const { return c_; }
  const SourceFaultOptions& options() const { return o_; }

 private:
  struct Held {
    SourceFrame f;
    bool reorder = false;    // to be delivered after its successor
    bool corrupt = false;    // its image is corrupted on delivery
    bool reordered = false;  // already swapped once: not again
  };
  bool pull();  // reads one frame of the wrapped source into ahead_; false at its end
  void add_imu(const fusion::ImuSample& s);
  bool lose(int64_t t_ns);  // drop or burst decision for a frame stamped t_ns (source time)
  void corrupt(dataset::GreyImage& im);

  FrameSource& inner_;
  SourceFaultOptions o_;
  SourceFaultCounts c_;
  std::mt19937_64 rng_drop_, rng_reorder_, rng_frame_jitter_, rng_spike_, rng_imu_jitter_, rng_imu_reorder_, rng_corrupt_,
      rng_corrupt_pixels_;  // which frames / what is done to them
  std::deque<Held> ahead_;
  std::deque<fusion::ImuSample> imu_;   // faulted, not yet handed out
  std::optional<fusion::ImuSample> peek_;  // the wrapped source's imu_next of the last frame read
  std::optional<int64_t> t0_ns_;        // the first frame's source stamp
  bool spiked_last_ = false, swapped_last_ = false, inner_done_ = false;
  std::optional<int64_t> next_burst_ns_;  // source stamp from which the next burst starts (none: no more)
  int burst_left_ = 0;                  // frames still to lose in the current burst
  int burst_index_ = 0;                 // bursts started
  SourceFrame scratch_;
};

// Faults on the link from BIT-VO to the filter (applied by run_vio).
struct VoFaultOptions {
  uint64_t seed = 1;
  FaultWindow blackout;               // BIT-VO's poses withheld from the filter (BIT-VO keeps tracking)
  double outlier_share = 0;           // [0, 1]: BIT-VO poses replaced by perturbed ones
  // The perturbation: a translation of outlier_m metres along a random
  // direction and a rotation of outlier_deg about a random axis; the
  // covariance is left as BIT-VO gave it. Metres become vision units by the
  // current map's scale against the ground truth (least squares over its
  // displacements once the truth has moved 5 cm); before that, or without a
  // ground truth, by the previous map's, else by the filter's current lambda.
  double outlier_m = 0.5;             // m, >= 0
  double outlier_deg = 20;            // deg, in [0, 180]
  // A scale collapse (or jump) within one map, as monocular VO shows in a
  // turn: from scale_step_s seconds on, BIT-VO's positions are scaled by
  // scale_step_factor about its position at the first pose from then (the
  // translation covariance by its square), up to the end of that map.
  double scale_step_s = -1;           // s from the first frame; < 0: off
  double scale_step_factor = 1;       // > 0
  // A miscalibration: added to the source's camera-in-IMU translation (m, i
  // frame) before the filter and its alignment see it; the ground truth keeps
  // the true one. What EkfOptions::estimate_p_i_c has to recover.
  Eigen::Vector3d p_i_c_error = Eigen::Vector3d::Zero();  // m, finite
  bool any() const;
  void validate() const;              // throws std::invalid_argument naming the field
};

// What the link did to one frame's pose (an outlier after a scale step was
// scaled first; it reads Outlier).
enum class VoFault { None, Blackout, Outlier, Scaled };
const char* to_string(VoFault f);

struct VoFaultCounts {
  size_t blacked_out = 0;   // poses withheld
  size_t outliers = 0;      // poses perturbed
  size_t scaled = 0;        // poses scaled by the scale step
  size_t total() const { return blacked_out + outliers + scaled; }
};

}  // namespace pipeline
