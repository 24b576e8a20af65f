// Sequence sources of the pipeline (issues 5 and 6): a simulated sequence
// rendered in memory or an EuRoC folder, delivered frame by frame with the
// IMU samples that precede each frame.
//
// Conventions: frames as sim/trajectory.hpp (w world, i = b the IMU / body,
// c the camera; T_a_b maps points of b into a); Hamilton quaternions;
// timestamps int64_t ns. Ground truth, where the source has one, is the
// camera trajectory T_w_c = T_w_b T_b_c at the frame stamps (eval::Pose,
// whose fields named p_w_b / q_w_b then hold the camera's pose).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dataset/camera.hpp"
#include "dataset/euroc.hpp"
#include "eval/trajectory.hpp"
#include "fusion/ekf.hpp"
#include "sim/sequence.hpp"

namespace pipeline {

struct SourceFrame {
  int64_t t_ns = 0;
  dataset::GreyImage image;       // sensor-sized 8-bit grey
  std::optional<eval::Pose> gt_T_w_c;
  // IMU samples with stamps in (previous frame, this frame] (the first frame:
  // every sample up to it), in the order the source holds them (unchecked).
  std::vector<fusion::ImuSample> imu;
  // The first sample after this frame, not consumed (it comes again in the
  // next frame's `imu`): lets the filter interpolate the rates at t_ns.
  std::optional<fusion::ImuSample> imu_next;
};

// What the filter must know of the source's IMU.
struct ImuInfo {
  Eigen::Quaterniond q_i_c = Eigen::Quaterniond::Identity();  // camera in IMU (calibration)
  Eigen::Vector3d p_i_c = Eigen::Vector3d::Zero();            // m, camera in IMU
  fusion::ImuNoiseParams noise;                               // continuous densities
  Eigen::Vector3d gravity_w = Eigen::Vector3d(0.0, 0.0, -9.81);  // m/s^2, world
  double rate_hz = 0;                                         // nominal
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual bool next(SourceFrame& f) = 0;   // false at the end
  virtual size_t size() const = 0;         // frames in all
  virtual dataset::PinholeRadTan camera() const = 0;  // of the sensor-sized images
  virtual std::string name() const = 0;
  virtual std::optional<ImuInfo> imu() const = 0;     // none: the source has no IMU
};

// A simulated sequence rendered in memory (synthetic or real IMU).
class SimSource final : public FrameSource {
 public:
  SimSource(sim::Sequence& seq, std::string name) : seq_(seq), name_(std::move(name)) {}
  bool next(SourceFrame& f) override;
  size_t size() const override { return seq_.frame_count(); }
  dataset::PinholeRadTan camera() const override { return seq_.options().camera; }
  std::string name() const override { return name_; }
  std::optional<ImuInfo> imu() const override;

 private:
  sim::Sequence& seq_;
  std::string name_;
  sim::SimFrame frame_;
  size_t imu_pos_ = 0;
};

// An EuRoC folder: cam0 images fitted to the 256x256 sensor (Stretch, as
// fpsp::load_image), intrinsics adjusted, ground truth (if any) interpolated
// at the frame stamps (linear / slerp between the neighbouring rows, none
// outside the ground truth's span or across gaps above 50 ms). The IMU is
// imu0 (noise densities from imu0/sensor.yaml, else the EuRoC ADIS16448
// figures, raised to the recording's measured vibration, as
// sim::real_imu_sequence).
class EurocSource final : public FrameSource {
 public:
  explicit EurocSource(const std::string& root, const dataset::ReadOptions& read = {});
  bool next(SourceFrame& f) override;
  size_t size() const override { return stream_->size(); }
  dataset::PinholeRadTan camera() const override { return camera_; }
  std::string name() const override { return name_; }
  std::optional<ImuInfo> imu() const override;

 private:
  dataset::EurocSequence seq_;
  std::unique_ptr<dataset::ImageStream> stream_;
  dataset::PinholeRadTan camera_;
  sim::CameraExtrinsics T_b_c_;  // cam0's T_BS
  std::string name_;
  size_t gt_pos_ = 0, imu_pos_ = 0;
};

}  // namespace pipeline
