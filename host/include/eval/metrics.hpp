// Trajectory evaluation as evo computes it (docs/evaluation.md):
// association by nearest timestamp, Umeyama alignment on positions, absolute
// trajectory error (translation and rotation) and relative pose error.
//
// Conventions as in trajectory.hpp: poses are T_w_b; the estimate is moved
// onto the ground truth: p' = s R p + t, q' = R q.
#pragma once

#include <cstdint>
#include <vector>

#include "eval/trajectory.hpp"

namespace eval {

enum class Alignment { None, SE3, Sim3 };
const char* alignment_name(Alignment a);
Alignment parse_alignment(const std::string& name);  // "none", "se3", "sim3"

struct EvalOptions {
  double t_max_diff_s = 0.01;     // association tolerance [s]
  double t_offset_s = 0.0;        // added to the estimate's stamps [s]
  Alignment align = Alignment::SE3;
  int rpe_delta = 1;              // RPE between poses this many associated pairs apart (>= 1)
  void validate() const;          // throws Error naming the field
};

// Pairs of indices (ground truth, estimate). As evo: the shorter trajectory's
// stamps each take the nearest stamp of the longer one (the first of equals)
// if it is within t_max_diff.
struct Association {
  std::vector<size_t> gt, est;
};
Association associate(const Trajectory& gt, const Trajectory& est, double t_max_diff_s, double t_offset_s = 0);

struct Similarity {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double s = 1.0;
};
// The s, R, t minimising sum |y_i - (s R x_i + t)|^2 (Umeyama 1991); scale
// fixed to 1 unless with_scale. Needs at least 3 points not all collinear
// for a unique rotation; throws Error with fewer than 2.
Similarity umeyama(const std::vector<Eigen::Vector3d>& x, const std::vector<Eigen::Vector3d>& y, bool with_scale);

struct ErrorStats {
  double rmse = 0, mean = 0, median = 0, std = 0, min = 0, max = 0, sse = 0;
  size_t n = 0;
};
ErrorStats stats_of(std::vector<double> e);  // std with 1/n, as numpy

struct EvalResult {
  size_t pairs = 0;
  Similarity alignment;
  ErrorStats ate_trans_m;      // |p_gt - p_est'| [m]
  ErrorStats ate_rot_deg;      // angle of R_gt^T R_est' [deg]
  ErrorStats rpe_trans_m;      // translation of (gt_i^-1 gt_j)^-1 (est_i^-1 est_j), j = i + delta [m]
  ErrorStats rpe_rot_deg;      // its rotation angle [deg]
  std::vector<double> t_s;     // stamp of each pair [s] (ground truth's)
  std::vector<double> ate_trans_series;  // per pair, for plots
  Trajectory est_aligned;      // the associated estimate, aligned
  Trajectory gt_associated;    // the associated ground truth
};
EvalResult evaluate(const Trajectory& gt, const Trajectory& est, const EvalOptions& o = {});

// Jitter: the RMS of the second difference p[k+1] - 2 p[k] + p[k-1] of
// consecutive positions [m], over the triples whose two stamp intervals agree
// within 1 % (a missing frame breaks the run); 0 without such a triple.
// Invariant to rigid motion of the whole trajectory; scaled by a Sim(3).
double jitter_m(const Trajectory& t);

// The same, one pose at a time (a trajectory that is never stored).
class JitterAccumulator {
 public:
  void add(const Pose& p);
  double rms_m() const;

 private:
  Pose a_, b_;  // the two poses before the next
  size_t seen_ = 0, n_ = 0;
  double sum_ = 0;
};

}  // namespace eval
