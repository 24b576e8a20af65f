// Pose tracking of BIT-VO: the camera pose T_v_c that minimises the Huber-robust
// reprojection error of matched map points (Ceres, analytic Jacobians), and its
// 6x6 covariance. docs/bitvo_pose.md has the derivations.
//
// Conventions (bitvo/types.hpp):
// - Map points p_v in the vision frame v; observations are undistorted
//   normalised coordinates xn; with (X, Y, Z) = T_c_v * p_v = R_v_c^T (p_v - p_v_c),
//   the residual in pixels is r = (fx (X/Z - xn.x), fy (Y/Z - xn.y)). The solver
//   works on the whitened residual r / pixel_sigma_px.
// - A point is "in front" when Z > min_depth (map units); others give no residual.
// - Pose perturbation of T_v_c: p = p_hat + dp (v frame), q = q_hat * Exp(dtheta)
//   (dtheta in the c frame); Jacobians and the covariance are ordered [dp; dtheta].
// - Quaternion parameter blocks are Eigen's storage order (x, y, z, w).
// - The optimiser parameterises T_v_c itself, the rotation through a Ceres
//   manifold (right_quaternion_*) whose tangent is exactly dtheta above, so the
//   covariance needs no conversion. Ceres' own (Eigen)QuaternionManifold has
//   another tangent (q = Exp(2 delta) * q_hat, delta in the v frame):
//   dtheta = 2 R_v_c^T delta (used by bundle_adjust.hpp and the tests).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "bitvo/types.hpp"

namespace bitvo {

struct PoseOptions {
  double fx = 257.27, fy = 258.0;  // px, focal lengths of the ideal pinhole of the residuals, > 0
  double pixel_sigma_px = 1.0;     // px, std of the corner position noise per axis (whitens residuals), > 0
  double huber_px = 2.45;          // px, Huber threshold on the residual norm, > 0 (sqrt(5.991) sigma:
                                   // 95 % of inlier residuals are in the quadratic zone)
  int max_iterations = 10;         // Ceres iterations per pass, >= 1
  int refine_passes = 1;           // extra solves on the inliers after chi2 rejection, >= 0
  double outlier_chi2 = 13.82;     // inlier gate on |r / pixel_sigma_px|^2 (2-dof 99.9 %), > 0. Not 5.991:
                                   // re-solving without the 5 % largest inlier residuals makes the
                                   // covariance overconfident (mean NEES 6.7 instead of 6, docs/bitvo_pose.md)
  int min_inliers = 10;            // fewer usable points or final inliers: TooFewPoints, >= 3
  double min_depth = 1e-6;         // map units, Z must exceed it (points behind the camera), >= 0
  double function_tolerance = 1e-6;    // Ceres relative cost change for convergence, > 0
  double parameter_tolerance = 1e-10;  // Ceres relative step size for convergence, > 0
  void validate() const;               // throws std::invalid_argument naming the field
};

enum class PoseStatus {
  Ok,
  TooFewPoints,  // fewer than min_inliers usable points (in front, finite) or final inliers
  NotConverged,  // iteration limit; T_v_c and covariance are still the best estimate
  Degenerate,    // J^T J of the inliers not positive definite (covariance left zero)
  InvalidInput,  // p_v / xn sizes differ, or a non-finite or zero-norm prior
  SolverFailed,  // Ceres returned no usable solution (T_v_c = prior, covariance zero); not expected
};

struct PoseResult {
  PoseStatus status = PoseStatus::InvalidInput;
  SE3 T_v_c;                               // the estimate (the prior when nothing was solved)
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();  // [dp; dtheta]: (map units)^2, rad^2
  int inliers = 0;
  std::vector<uint8_t> inlier;  // per point: 1 if in front and |r/sigma|^2 <= outlier_chi2 at T_v_c
  double rms_px = 0;            // sqrt(mean |r|^2) over the inliers at T_v_c, px (about sqrt(2) sigma)
  int iterations = 0;           // Ceres iterations, all passes
  int passes = 0;               // solves run (1 + refine passes that had something to do)
  double initial_cost = 0;      // Ceres cost 1/2 sum rho(|r/sigma|^2) of the first pass at the prior
  double final_cost = 0;        // the same after the last pass (over that pass' points)
};

// A measured rotation of the camera (gyro-aided tracking): q_v_c = q * Exp(e)
// with e ~ N(0, sigma_rad^2 I) in the c frame. Its residual is
// 2 vec(q^-1 * q_v_c) / sigma_rad (the sign of the scalar part made positive),
// Log(q^-1 * q_v_c) / sigma_rad to first order.
struct RotationPrior {
  Eigen::Quaterniond q_v_c = Eigen::Quaterniond::Identity();
  double sigma_rad = 0;  // rad, > 0 and finite
};

// Tracking: T_v_c from matched map points, starting at the prior (motion model).
// With `rotation` the cost gains its residual; the covariance stays that of
// the points alone (the measured rotation's information belongs to whoever
// measured it, e.g. a filter that integrates the same gyro).
// Single thread, never prints.
// Throws std::invalid_argument for invalid options or a rotation prior whose
// sigma is not finite and positive or whose quaternion is not finite.
PoseResult optimize_pose(const std::vector<Eigen::Vector3d>& p_v, const std::vector<Eigen::Vector2d>& xn,
                         const SE3& T_v_c_prior, const PoseOptions& o, const RotationPrior* rotation = nullptr);

// The residual r (px, not whitened) of one observation and its Jacobians:
// J_pose = dr/d[dp; dtheta] (2x6, convention above), J_point = dr/dp_v (2x3).
// Returns false, outputs untouched, if Z <= min_depth or anything is non-finite.
bool reprojection_residual(const SE3& T_v_c, const Eigen::Vector3d& p_v, const Eigen::Vector2d& xn, double fx,
                           double fy, double min_depth, Eigen::Vector2d* r,
                           Eigen::Matrix<double, 2, 6>* J_pose = nullptr,
                           Eigen::Matrix<double, 2, 3>* J_point = nullptr);

// The same with Rt = R_v_c^T given, for loops over many points of one pose
// (the covariance, bundle_adjust's own solver); Rt and p_v_c are the caller's
// to check.
bool reprojection_residual_rt(const Eigen::Matrix3d& Rt, const Eigen::Vector3d& p_v_c, const Eigen::Vector3d& p_v,
                              const Eigen::Vector2d& xn, double fx, double fy, double min_depth, Eigen::Vector2d* r,
                              Eigen::Matrix<double, 2, 6>* J_pose = nullptr,
                              Eigen::Matrix<double, 2, 3>* J_point = nullptr);

// The covariance (J^T J)^-1 of [dp; dtheta] at T_v_c from the observations
// flagged in `use` (all when empty), residuals whitened by sigma_px. Returns
// false (cov zero) if fewer than 3 are usable or J^T J is not positive definite.
bool pose_covariance(const std::vector<Eigen::Vector3d>& p_v, const std::vector<Eigen::Vector2d>& xn,
                     const std::vector<uint8_t>& use, const SE3& T_v_c, double fx, double fy, double sigma_px,
                     double min_depth, Eigen::Matrix<double, 6, 6>* cov);

// ---- Building blocks of the Ceres problems (bundle_adjust.cpp, the tests).
// Plain functions: the Ceres wrappers live in the .cpp files, so this header
// does not pull in Ceres and glog (whose CHECK macro would replace Catch's).

// Unit quaternion (x, y, z, w) with the right, camera-frame perturbation of
// types.hpp, as a Ceres manifold (ambient 4, tangent 3): Plus(q, d) = q * Exp(d),
// Minus(y, x) = Log(x^-1 * y); Jacobians row-major, PlusJacobian 4x3 at d = 0,
// MinusJacobian 3x4 at y = x (its left inverse).
void right_quaternion_plus(const double* x, const double* delta, double* x_plus_delta);
void right_quaternion_plus_jacobian(const double* x, double* jacobian);
void right_quaternion_minus(const double* y, const double* x, double* y_minus_x);
void right_quaternion_minus_jacobian(const double* x, double* jacobian);

// Core of the costs: the whitened residual at q (x y z w), p_v_c, p_v and its
// Jacobians with respect to the ambient coordinates (any may be null;
// row-major 2x4, 2x3, 2x3). For q they are those of the polynomial
// X = d - 2w (v x d) + 2 v x (v x d), d = p_v - p_v_c, which equals R(q)^T d on
// unit quaternions, so any quaternion manifold's PlusJacobian turns them into
// the right tangent Jacobian. False if Z <= min_depth.
bool whitened_reprojection(const double* q, const double* p_v_c, const double* p_v, const Eigen::Vector2d& xn,
                           double fx_w, double fy_w, double min_depth, double* r, double* J_q, double* J_p,
                           double* J_point);

// Tracking's residuals, all points in one Ceres cost (one virtual call per
// evaluation instead of one per point: Ceres' per-block overhead dominated
// the time). Per point i, with r_i its whitened residual, s = |r_i|^2 and Huber
//   rho(s) = s (s <= a^2), 2 a sqrt(s) - a^2 (s > a^2), a = huber_w,
// three rows reproduce what ceres::HuberLoss does on a residual block (Ceres'
// corrector; rho'' <= 0, so it is plain sqrt(rho') scaling):
//   rows 0-1: sqrt(rho'(s)) r_i, Jacobian sqrt(rho'(s)) J_i;
//   row 2: sqrt(rho(s) - rho'(s) s) (zero in the quadratic zone), Jacobian 0,
// so the cost 1/2 |r~|^2 = 1/2 sum rho(s_i) and the gradient sum rho' J_i^T r_i
// are exact and the Gauss-Newton model is Ceres' (IRLS weights rho'). Outside
// the quadratic zone the Jacobian is therefore that model's, not the derivative
// of the scaled rows. residuals: 3n; J_q: 3n x 4 and J_p: 3n x 3 row-major
// (either may be null), ambient as in whitened_reprojection. Points with
// active[i] == 0 give zero rows (active empty: all active). False if an
// active point has Z <= min_depth (Ceres then rejects the step) or sizes differ.
bool pose_batch_residuals(const double* q, const double* p_v_c, const std::vector<Eigen::Vector3d>& p_v,
                          const std::vector<Eigen::Vector2d>& xn, const std::vector<uint8_t>& active, double fx_w,
                          double fy_w, double huber_w, double min_depth, double* residuals, double* J_q, double* J_p);

}  // namespace bitvo
