// Trajectories in and out: TUM (read and write), EuRoC ground-truth CSV and
// KITTI pose files (read).
//
// Conventions: a Pose is T_w_b, the body frame in the world frame, at t_ns
// (int64_t nanoseconds); q_w_b is a Hamilton unit quaternion; p_w_b in
// metres. TUM rows are "t tx ty tz qx qy qz qw" with t in seconds; EuRoC
// rows "t_ns, px, py, pz, qw, qx, qy, qz, ..."; KITTI rows the 12 numbers of
// the 3 x 4 matrix [R | t], row-major, one pose per line, stamped
// index / kitti_rate_hz.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <iosfwd>
#include <stdexcept>
#include <string>
#include <vector>

namespace eval {

struct Pose {
  int64_t t_ns = 0;
  Eigen::Vector3d p_w_b = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q_w_b = Eigen::Quaterniond::Identity();
};
using Trajectory = std::vector<Pose>;

enum class Format { Auto, Tum, EurocCsv, Kitti };
const char* format_name(Format f);
// "auto", "tum", "euroc", "kitti"; throws Error naming the value otherwise.
Format parse_format(const std::string& name);

// Bad input: the message names the file and, where there is one, the line.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ReadOptions {
  Format format = Format::Auto;  // Auto: from the first data line
  bool lenient = false;          // skip bad rows (counted and reported) instead of failing
  bool keep_duplicate_stamps = false;  // keep rows whose stamp equals the previous one, as evo does
                                       // (its test data has some); otherwise they are bad rows
  double kitti_rate_hz = 10.0;   // KITTI files carry no stamps: pose i is at i / rate [Hz]
  void validate() const;
};

struct ReadResult {
  Trajectory poses;
  Format format = Format::Auto;            // the format read
  std::vector<std::string> skipped;        // with lenient: one message per skipped row
};

// Reads a trajectory; timestamps must increase (strictly unless
// keep_duplicate_stamps) and fit int64 nanoseconds, values be finite,
// quaternions non-zero (they are normalised), KITTI's 3 x 3 part a rotation
// (|R^T R - I| <= 1e-2 entrywise, det > 0). Throws Error.
ReadResult read_trajectory(const std::string& path, const ReadOptions& o = {});
// The same on text already open: `name` stands for the file in messages.
ReadResult read_trajectory(std::istream& in, const std::string& name, const ReadOptions& o = {});
// Writes TUM rows (seconds with 9 decimals). Throws Error if it cannot write.
void write_tum(const std::string& path, const Trajectory& t);

}  // namespace eval
