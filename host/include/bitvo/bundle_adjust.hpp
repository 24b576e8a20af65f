// Local bundle adjustment of BIT-VO (PTAM / SVO style): a few keyframes and the
// points they see, refined together by Levenberg-Marquardt with the points
// Schur-eliminated (the native solver, or Ceres) within an iteration and time
// budget. docs/bitvo_pose.md has the details.
//
// Conventions (bitvo/types.hpp, bitvo/pose_optimizer.hpp):
// - Keyframe poses T_v_c, points p_v in the vision frame; observations are
//   undistorted normalised coordinates; residual r = (fx (X/Z - xn.x), fy (Y/Z - xn.y)),
//   (X, Y, Z) = T_c_v p_v, whitened by pixel_sigma_px, Huber loss on its norm.
// - Parameter blocks: q_v_c (4, Eigen order x y z w) on ceres::EigenQuaternionManifold
//   (both solvers use Ceres' tangent: q = Exp(2 delta) * q_hat, delta in the v frame, i.e.
//   dtheta = 2 R_v_c^T delta in the right convention of types.hpp), p_v_c (3), p_v (3).
// - Gauge: a fixed keyframe (pose held constant) or three fixed points fix
//   the rigid frame; scale is only fixed by two fixed entities (keyframes or
//   points) at distinct positions (BAResult::scale_fixed). A free point needs
//   two observations in front of their cameras; otherwise its observations stay out.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "bitvo/types.hpp"

namespace bitvo {

struct BAKeyframe {
  SE3 T_v_c;
  bool fixed = false;  // held constant (gauge)
};

struct BAPoint {
  Eigen::Vector3d p_v = Eigen::Vector3d::Zero();  // vision frame, map units
  bool fixed = false;
};

struct BAObservation {
  int keyframe = -1, point = -1;                // indices into the keyframe and point vectors
  Eigen::Vector2d xn = Eigen::Vector2d::Zero();  // undistorted normalised coordinates
};

enum class BALinearSolver {
  Native,       // this library's Levenberg-Marquardt taking DenseSchur's steps (same tangent, scaling, damping
                // and trust-region rules), points eliminated, dense Cholesky of the reduced camera system;
                // about 3x faster than Ceres on BIT-VO's local-BA problems (no per-residual-block bookkeeping)
  DenseSchur,   // Ceres DENSE_SCHUR: points eliminated, dense reduced camera system
  SparseSchur,  // Ceres SPARSE_SCHUR: the same with a sparse factorisation (SuiteSparse, Eigen or CXSparse, first available)
};

struct BAOptions {
  double fx = 257.27, fy = 258.0;  // px, focal lengths of the residual's pinhole, > 0
  double pixel_sigma_px = 1.0;     // px, std of the corner position noise per axis (whitening), > 0
  double huber_px = 2.45;          // px, Huber threshold on the residual norm, > 0
  int max_iterations = 10;         // LM iterations (as Ceres counts them), >= 1
  double max_time_s = 0.02;        // s, wall-clock budget (Ceres' max_solver_time_in_seconds), > 0
  double outlier_chi2 = 5.991;     // outlier gate on |r / pixel_sigma_px|^2 after the solve (2-dof 95 %), > 0
  double min_depth = 1e-6;         // map units, Z must exceed it, >= 0
  double function_tolerance = 1e-6;   // relative cost change for convergence (Ceres' rule), > 0
  double parameter_tolerance = 1e-8;  // relative step size for convergence (Ceres' rule), > 0
  BALinearSolver linear_solver = BALinearSolver::Native;
  void validate() const;  // throws std::invalid_argument naming the field
};

enum class BAStatus {
  Ok,                  // converged
  BudgetReached,       // max_iterations or max_time_s hit first; states updated (cost not higher)
  NoGauge,             // no fixed keyframe and fewer than 3 fixed points among those observed
  InvalidObservation,  // an observation index out of range (nothing changed)
  InvalidInput,        // a non-finite pose, point or observation, or a zero quaternion (nothing changed)
  SolverUnavailable,   // SparseSchur asked for but Ceres has no sparse library
  SolverFailed,        // no usable solution (5 invalid steps in a row, a failed evaluation; nothing changed)
};

struct BAResult {
  BAStatus status = BAStatus::InvalidInput;
  double initial_cost = 0, final_cost = 0;  // cost 1/2 sum rho(|r/sigma|^2) over the used observations (as Ceres)
  double initial_rms_px = 0, final_rms_px = 0;  // sqrt(mean |r|^2) over the used observations, px
  int iterations = 0;
  double time_s = 0;              // the solver's total time, s
  int used_observations = 0;      // residual blocks in the problem
  std::vector<uint8_t> outlier;   // per observation: 1 if behind or |r/sigma|^2 > outlier_chi2 after the solve
  int outliers = 0;
  bool scale_fixed = false;       // see the gauge note above
};

// Refines the free keyframes and points in place (untouched on error statuses).
// Single thread, never prints. Throws std::invalid_argument only for invalid options.
BAResult bundle_adjust(std::vector<BAKeyframe>& kfs, std::vector<BAPoint>& pts, const std::vector<BAObservation>& obs,
                       const BAOptions& o);

}  // namespace bitvo
