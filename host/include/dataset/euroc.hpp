// Reading EuRoC ASL folders (docs/datasets.md).
//
// Conventions:
// - Timestamps: int64_t t_ns, nanoseconds as written in the files (EuRoC:
//   Unix time). Every file's timestamps must be strictly increasing.
// - Frames: w world (EuRoC's R, the motion-capture frame of the ground truth),
//   b body (EuRoC's body frame = the IMU, imu0 has T_BS = identity), c camera
//   (x right, y down, z forward). T_a_b maps points from b to a:
//   p_a = T_a_b * p_b. A sensor.yaml's T_BS is T_b_s (sensor in body).
// - Quaternions: Eigen::Quaterniond, Hamilton, q_w_b rotates vectors from b
//   to w. EuRoC files store w first (qw qx qy qz); Eigen's constructor takes
//   (w, x, y, z) and its storage (coeffs()) is x y z w.
// - Units: metres, seconds, radians, m/s, rad/s, m/s^2.
// - IMU samples are in the IMU frame S (= b for EuRoC): w_RS_S and a_RS_S,
//   the specific force (gravity included, about +9.81 m/s^2 up when still).
//
// Errors: every problem throws dataset::Error whose message starts with
// "<file>:<line>: " (or "<file>: " when it concerns the whole file). With
// ReadOptions::lenient, bad data rows are skipped instead, and each one is
// recorded ("<file>:<line>: <reason>") in the result's `skipped`; problems of
// whole files (missing, unreadable, bad header, bad YAML) always throw.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "dataset/camera.hpp"

namespace dataset {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ReadOptions {
  bool lenient = false;            // skip (and record) bad data rows instead of throwing
  bool check_images_exist = true;  // stat every image listed in cam0/data.csv when reading it
};

struct ImuSample {
  int64_t t_ns = 0;
  Eigen::Vector3d gyro_rad_s = Eigen::Vector3d::Zero();   // angular rate of S, in S, rad/s
  Eigen::Vector3d accel_m_s2 = Eigen::Vector3d::Zero();   // specific force in S, m/s^2
};

struct GroundTruthState {
  int64_t t_ns = 0;
  Eigen::Vector3d p_w_b = Eigen::Vector3d::Zero();               // body position in w, m
  Eigen::Quaterniond q_w_b = Eigen::Quaterniond::Identity();     // body to world, normalised on reading
  Eigen::Vector3d v_w_b = Eigen::Vector3d::Zero();               // body velocity in w, m/s
  Eigen::Vector3d bias_gyro = Eigen::Vector3d::Zero();           // rad/s, in b
  Eigen::Vector3d bias_accel = Eigen::Vector3d::Zero();          // m/s^2, in b
  bool has_velocity_and_biases = true;  // false for 8-column files (pose only): v and biases are zero
};

// cam0/sensor.yaml.
struct CameraCalibration {
  PinholeRadTan camera;         // resolution (1..65536 a side), intrinsics, distortion_coefficients
  Eigen::Matrix4d T_b_c = Eigen::Matrix4d::Identity();  // T_BS: camera to body
  double rate_hz = 0;
  std::string camera_model;      // "pinhole" (the only one accepted)
  std::string distortion_model;  // "radial-tangential" (the only one accepted)
};

// imu0/sensor.yaml (continuous-time densities, as Kalibr/EuRoC).
struct ImuNoise {
  double gyro_noise_density = 0;   // rad/s/sqrt(Hz)
  double gyro_random_walk = 0;     // rad/s^2/sqrt(Hz)
  double accel_noise_density = 0;  // m/s^2/sqrt(Hz)
  double accel_random_walk = 0;    // m/s^3/sqrt(Hz)
  double rate_hz = 0;
  Eigen::Matrix4d T_b_i = Eigen::Matrix4d::Identity();  // T_BS: IMU to body
};

// One row of cam0/data.csv.
struct ImageEntry {
  int64_t t_ns = 0;
  std::filesystem::path path;  // cam0/data/<filename>
  std::filesystem::path list_file;  // the data.csv it comes from, for messages
  int line = 0;                     // line in data.csv, for messages
};

struct Frame {
  size_t index = 0;  // position in the image list
  int64_t t_ns = 0;
  std::filesystem::path path;
  GreyImage image;   // 8-bit grey; fitted to the sensor if the stream has a fit
};

// Rows read from one CSV, with the rows skipped in lenient mode.
template <class T>
struct CsvResult {
  std::vector<T> rows;
  std::vector<std::string> skipped;  // "<file>:<line>: <reason>", one per skipped row
};

// Single files. Paths are the files themselves.
CsvResult<ImuSample> read_imu_csv(const std::filesystem::path& file, const ReadOptions& opt = {});
// state_groundtruth_estimate0/data.csv or gt0/data.csv: 17 columns
// t, p xyz, q wxyz, v xyz, b_w xyz, b_a xyz, or 8 columns t, p xyz, q wxyz
// (pose only, as some tools write); one or the other throughout a file. Quaternions whose norm is not
// within 1e-3 of 1 are errors; the others are normalised.
CsvResult<GroundTruthState> read_ground_truth_csv(const std::filesystem::path& file, const ReadOptions& opt = {});
// Image paths are resolved against <dir of file>/data/.
CsvResult<ImageEntry> read_image_list_csv(const std::filesystem::path& file, const ReadOptions& opt = {});
CameraCalibration read_camera_yaml(const std::filesystem::path& file);
ImuNoise read_imu_yaml(const std::filesystem::path& file);

// The same readers on text already open (in memory, a pipe): `name` stands
// for the file in every message, exactly as the path does above, and image
// paths resolve against <dir of name>/data/. The errors are the same, except
// the ones about opening a file, which only the path forms can have.
CsvResult<ImuSample> read_imu_csv(std::istream& in, const std::filesystem::path& name, const ReadOptions& opt = {});
CsvResult<GroundTruthState> read_ground_truth_csv(std::istream& in, const std::filesystem::path& name,
                                                  const ReadOptions& opt = {});
CsvResult<ImageEntry> read_image_list_csv(std::istream& in, const std::filesystem::path& name,
                                          const ReadOptions& opt = {});
CameraCalibration read_camera_yaml(std::istream& in, const std::filesystem::path& name);
ImuNoise read_imu_yaml(std::istream& in, const std::filesystem::path& name);
// For a sequence without imu0/sensor.yaml: the EuRoC ADIS16448 figures (gyro
// 1.6968e-4 rad/s/sqrt(Hz), 1.9393e-5 rad/s^2/sqrt(Hz); accel 2.0e-3
// m/s^2/sqrt(Hz), 3.0e-3 m/s^3/sqrt(Hz)), the rate from the median sample
// interval of `imu` (0 with fewer than 2 samples), T_b_i identity.
ImuNoise default_imu_noise(const std::vector<ImuSample>& imu);

// The white-noise densities a recording shows, for a platform whose
// vibration (a multirotor's) is far above a datasheet's figure. Per axis,
// the spread of successive differences: white noise of variance s^2 gives
// differences of variance 2 s^2, and the motion's own change between samples
// only adds to it, so the estimate errs high. The spread is 1.4826 times the
// median absolute deviation, so spikes and short impacts do not count; the
// axes are combined as the root mean square (the filter's density is the same
// on each axis); density = s / sqrt(rate), at the median sample interval.
// Empty (both 0) with fewer than 3 samples or no positive interval.
struct MeasuredImuNoise {
  double gyro_noise_density = 0;   // rad/s/sqrt(Hz)
  double accel_noise_density = 0;  // m/s^2/sqrt(Hz)
};
MeasuredImuNoise measure_imu_noise(const std::vector<ImuSample>& imu);

// The noise a filter should assume for a real recording: `stated` (a
// sensor.yaml's, or default_imu_noise's) with each white-noise density raised
// to what measure_imu_noise finds in `imu` where that is higher. The random
// walks, rate and T_b_i stay as stated.
ImuNoise at_least_measured(ImuNoise stated, const std::vector<ImuSample>& imu);

// Reads an image file as 8-bit grey (colour converted, 16-bit scaled by
// 1/257, as fpsp::load_image). Throws dataset::Error naming the file.
GreyImage load_grey(const std::filesystem::path& file);

// A whole sequence: what is present is read (V1_02's excerpt has no cam0,
// and no imu0/sensor.yaml); the require_* accessors throw an Error naming the
// missing file. A folder with none of cam0/data.csv, imu0/data.csv and a
// ground-truth data.csv is an error.
struct EurocSequence {
  std::filesystem::path mav0;                 // the mav0 folder
  std::optional<CameraCalibration> camera;    // cam0/sensor.yaml
  std::vector<ImageEntry> images;             // cam0/data.csv (paths only; pixels are streamed)
  std::optional<ImuNoise> imu_noise;          // imu0/sensor.yaml
  std::vector<ImuSample> imu;                 // imu0/data.csv
  std::vector<GroundTruthState> ground_truth;  // see ground_truth_file
  std::filesystem::path ground_truth_file;    // state_groundtruth_estimate0/data.csv, else gt0/data.csv, else empty
  std::vector<std::string> skipped;           // lenient mode: every skipped row of every file

  const CameraCalibration& require_camera() const;
  const ImuNoise& require_imu_noise() const;
  const std::vector<ImageEntry>& require_images() const;
  const std::vector<ImuSample>& require_imu() const;
  const std::vector<GroundTruthState>& require_ground_truth() const;
  // The IMU noise a filter should assume for this recording: imu_noise, else
  // default_imu_noise(imu), raised by at_least_measured (declared below).
  ImuNoise filter_imu_noise() const;
};

// `root` is the sequence folder (containing mav0/) or the mav0 folder itself.
EurocSequence read_euroc(const std::filesystem::path& root, const ReadOptions& opt = {});

// Streams the images of a list one at a time (only the current frame is in
// memory). With a fit, each image is fitted to the sensor (fit_image) and
// must have the fit's source size.
class ImageStream {
 public:
  explicit ImageStream(std::vector<ImageEntry> entries, std::optional<SensorFit> fit = std::nullopt);
  // The next frame, or nullopt at the end. A missing or undecodable image
  // throws Error "<image>: <reason> (listed at <data.csv>:<line>)".
  std::optional<Frame> next();
  size_t size() const { return entries_.size(); }
  size_t position() const { return pos_; }
  void seek(size_t index) { pos_ = index; }

 private:
  std::vector<ImageEntry> entries_;
  std::optional<SensorFit> fit_;
  size_t pos_ = 0;
};

}  // namespace dataset
