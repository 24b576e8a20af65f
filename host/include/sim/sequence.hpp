// A simulated sequence streamed in memory (issue 4): frames rendered one at a
// time along a path, with the IMU and the ground truth, for the pipeline to
// consume without touching disk (bitvio vo / run) or for write_euroc to save.
//
// Conventions: frames and units as sim/trajectory.hpp (w world, b body = IMU,
// c camera; T_a_b maps points of b into a). Path time t [s] starts at 0;
// output stamps are t0_ns + round(t * 1e9) (t0_ns = 0 for synthetic paths,
// the data set's first ground-truth stamp in the real-IMU mode).
//
// Image formation, per frame k at t_k = k / fps (the stamp is the middle of
// the exposure, as EuRoC's):
// - motion blur: the mean of `blur_samples` renders at evenly spaced times
//   over [t_k - E/2, t_k + E/2] (E = blur_exposure_s), clipped to the path's
//   time span; E = 0 renders once at t_k;
// - exposure change: intensity * gain(t_k), rounded and clamped to 0..255,
//   gain(t) = (1 + gain_amplitude sin(2 pi t / gain_period_s)) * s(t), where
//   s(t) is piecewise constant over gain_step_interval_s long steps, each
//   exp(N(0, gain_step_sigma^2)) drawn from gain_seed (1 when sigma = 0).
// Same options, same images, bit for bit.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "dataset/camera.hpp"
#include "eval/trajectory.hpp"
#include "sim/imu.hpp"
#include "sim/render.hpp"
#include "sim/spline.hpp"
#include "sim/trajectory.hpp"

namespace sim {

struct SequenceOptions {
  double duration_s = 4.0;        // s, > 0; must not exceed the path's duration()
  double fps = 300.0;             // camera rate [Hz], > 0
  ImuOptions imu;                 // synthetic IMU (ignored in the real-IMU mode)
  dataset::PinholeRadTan camera = default_camera();  // the sensor
  CameraExtrinsics extrinsics;    // camera in the body frame
  TextureOptions textures;        // the room's textures
  // The room; if the camera's path does not stay at least 0.3 m inside it,
  // and fit_room is true, the room is grown to the path's bounding box plus
  // 2 m horizontally, 1 m below and 1.5 m above (recorded flights).
  Room room;
  bool fit_room = true;
  double blur_exposure_s = 0.0;   // s, >= 0 and <= 1 / fps; 0: no motion blur
  int blur_samples = 8;           // renders averaged per blurred frame, >= 1
  double gain_amplitude = 0.0;    // relative, in [0, 1): sinusoidal exposure change
  double gain_period_s = 3.0;     // s, > 0
  double gain_step_sigma = 0.0;   // log-gain std of the random steps, >= 0; 0: none
  double gain_step_interval_s = 0.5;  // s, > 0
  uint64_t gain_seed = 1;
  void validate() const;          // throws std::invalid_argument naming the field
};

struct SimFrame {
  size_t index = 0;
  int64_t t_ns = 0;
  double t = 0;                   // s, path time
  dataset::GreyImage image;       // sensor-sized 8-bit grey
  eval::Pose T_w_b, T_w_c;        // true body and camera poses at t
  double gain = 1.0;              // the exposure gain applied
};

// The true state at one IMU sample, for the ground-truth file.
struct TruthSample {
  int64_t t_ns = 0;
  State state;
  Eigen::Vector3d bias_acc = Eigen::Vector3d::Zero(), bias_gyro = Eigen::Vector3d::Zero();
};

class Sequence {
 public:
  // Synthetic IMU from the path's derivatives (opt.imu).
  Sequence(std::shared_ptr<const Path> path, const SequenceOptions& opt);
  // Real-IMU mode: `imu` holds measured samples whose t is path time (t0_ns +
  // t * 1e9 = their stamp); those within [0, duration] are kept. Images are
  // rendered along `path` (e.g. a spline through the same flight's ground truth).
  Sequence(std::shared_ptr<const Path> path, std::vector<ImuSample> imu, int64_t t0_ns, const SequenceOptions& opt);

  size_t frame_count() const { return frames_; }
  size_t position() const { return next_; }
  // Renders frame `position()` into `f` (no allocation once f is sized) and
  // advances; false at the end.
  bool next(SimFrame& f);
  void seek(size_t index) { next_ = index; }

  const std::vector<ImuSample>& imu() const { return imu_; }
  std::vector<TruthSample> ground_truth() const;  // the true state at every IMU sample
  const Path& path() const { return *path_; }
  const Renderer& renderer() const { return renderer_; }
  const SequenceOptions& options() const { return opt_; }
  bool real_imu() const { return real_imu_; }
  int64_t t0_ns() const { return t0_ns_; }
  int64_t stamp(double t) const;
  double path_length_m() const;   // of the body over [0, duration], sampled at 1 kHz
  double gain(double t) const;    // the exposure gain at t (see the top of the file)

 private:
  Sequence(std::shared_ptr<const Path> path, const SequenceOptions& opt, bool real, int64_t t0_ns);
  std::shared_ptr<const Path> path_;
  SequenceOptions opt_;
  bool real_imu_ = false;
  int64_t t0_ns_ = 0;
  Renderer renderer_;
  std::vector<ImuSample> imu_;
  std::vector<double> step_gain_;
  std::vector<float> acc_;
  size_t frames_ = 0, next_ = 0;
};

// The real-IMU mode on a EuRoC folder (sequence or mav0 folder) with IMU and
// ground truth, such as ../shared/data/euroc/V1_02_medium_imu_gt: the path is
// a SplinePath (orientation from the samples) through the flight's ground
// truth, whose first stamp becomes t0_ns; the IMU is the measured imu0 rows
// (the biases reported for each are the ground truth's nearest estimates,
// zero for 8-column files); opt.imu.rate_hz and noise densities come from
// imu0/sensor.yaml, or, where it is missing, from the median sample interval
// and the EuRoC ADIS16448 figures (gyro 1.6968e-4 rad/s/sqrt(Hz) and
// 1.9393e-5 rad/s^2/sqrt(Hz), accel 2.0e-3 m/s^2/sqrt(Hz) and
// 3.0e-3 m/s^3/sqrt(Hz)); the white-noise densities are then raised to what
// the recording shows (dataset::at_least_measured: a multirotor's vibration
// is 15 to 40 times the datasheet's). duration_s <= 0 takes the whole time covered by
// both the ground truth and the IMU.
// spline.time_scale must be 1 (a measured IMU cannot be slowed down).
// Throws dataset::Error / std::invalid_argument naming the file or field.
Sequence real_imu_sequence(const std::string& euroc_root, SequenceOptions opt, const SplineOptions& spline = {});

// The room for a path: `room` if the camera stays at least 0.3 m inside it
// over [0, duration], else (fit = true) the grown box described above; with
// fit = false an outside path throws std::invalid_argument naming the time.
Room room_for(const Path& path, double duration_s, const CameraExtrinsics& ext, const Room& room, bool fit);

}  // namespace sim
