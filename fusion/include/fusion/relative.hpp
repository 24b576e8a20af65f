// Relative measurement mode by stochastic cloning (Roumeliotis & Burdick
// 2002; seed paper's Algorithm 1, loosely coupled): the IMU pose at instant
// k is cloned with its cross-covariance, the current state propagates (the
// clone stays fixed, the cross-covariance follows F), and at k+m BIT-VO's
// relative camera motion z = T_v_c(k)^-1 T_v_c(k+m) is fused.
//
// Conventions (as fusion/ekf.hpp):
// - Clone: the IMU pose (p_w_i [m, w], q_w_i) at the clone time. Its error
//   (6) is [dp (w); dtheta (i frame, right)], c = c_hat (+) e_c.
// - Relative measurement, with x the current state and c the clone:
//     p_rel = lambda R_i_c^T R_c^T (p_w_i + R_w_i p_i_c - p_c - R_c p_i_c)
//             (translation of camera k+m in camera k, vision units),
//     q_rel = q_i_c^-1 q_c^-1 q_w_i q_i_c.
//   lambda and q_i_c are the CURRENT estimates (taken constant over the
//   interval); p_w_v and q_w_v cancel, so a relative measurement carries no
//   information on the vision frame's pose.
// - Its 6x6 covariance is over [dp (vision units, camera-k frame); dtheta
//   (right of q_rel)]; residual r = [z_p - h_p; Log(h_q^-1 z_q)].
// - The filter side (Ekf::clone_pose, Ekf::update_relative, fusion/ekf.hpp)
//   takes timestamps: a late relative pose is applied at its own time from
//   the buffer (the snapshot there carries the clone) and the later IMU
//   samples and events re-applied; relative poses arrive in their time order.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <optional>

#include "fusion/ekf.hpp"

namespace fusion {

// c (+) e (e = [dp; dtheta]).
PoseClone boxplus(const PoseClone& c, const Vector6d& e);

void measure_relative(const PoseClone& c, const NominalState& x, Eigen::Vector3d* p_rel, Eigen::Quaterniond* q_rel);
// d h (-) h / d(e_x, e_c) at zero: rows [p; theta (right of q_rel)].
void relative_jacobian(const PoseClone& c, const NominalState& x, Matrix6xEd* H_x,
                       Matrix6d* H_c);
// Residual and its Jacobians -dr/de_x, -dr/de_c (rotation rows premultiplied
// by Jl^-1(r_theta), as pose_residual). H_x or H_c may be null.
Vector6d relative_residual(const PoseClone& c, const NominalState& x,
                           const Eigen::Vector3d& z_p, const Eigen::Quaterniond& z_q, Matrix6xEd* H_x,
                           Matrix6d* H_c);

// The relative pose z = T_a^-1 T_b of two camera poses (p in vision units,
// errors [dp (v); dtheta (right)] as BIT-VO's covariance) and its
// covariance, treating the two poses' errors as independent (each pose's
// own measurement noise; an error both share, such as the map's, cancels in
// z and is left out): Sigma_z = J_a Sigma_a J_a^T + J_b Sigma_b J_b^T with
//   J_a = [-R_a^T, skew(p_z); 0, -R_z^T],  J_b = [R_a^T, 0; 0, I].
void relative_pose(const Eigen::Vector3d& p_a, const Eigen::Quaterniond& q_a, const Matrix6d& S_a,
                   const Eigen::Vector3d& p_b, const Eigen::Quaterniond& q_b, const Matrix6d& S_b,
                   Eigen::Vector3d* p_z, Eigen::Quaterniond* q_z, Matrix6d* S_z);

// Adds to a relative pose's covariance S_z (as relative_pose gives it) a
// scale error of relative sigma along its translation p_z: z_p = (1 + s) p
// with s ~ N(0, sigma^2) adds sigma^2 p_z p_z^T to the translation block.
// A monocular map's scale is a shared error that relative_pose cancels;
// this is the part of it that changes between the two poses.
void add_scale_noise(const Eigen::Vector3d& p_z, double sigma, Matrix6d* S_z);

// A pose whose rotation another sensor has fixed: gyro-aided tracking gives
// BIT-VO the gyro's rotation as a prior, while its covariance is the
// points' alone (bitvo/pose_optimizer.hpp). Its translation is then the
// points' estimate given that rotation, so its error is the points' error
// conditioned on the rotation: the translation block becomes the Schur
// complement S_tt - S_tr S_rr^-1 S_rt (the inverse of the information
// matrix's translation block), far below the marginal across the
// rotation-translation ambiguity. The rotation block keeps the points'
// marginal and the cross terms become zero, so the rotation rows carry only
// the points' weak evidence and the filter, which integrates the same gyro,
// does not count the gyro twice. S: [dp; dtheta], symmetric positive
// definite. Returns false, S untouched, if S_rr or the result is not.
bool condition_on_rotation(Matrix6d* S);

// The consistency of a relative pose with the truth (an evaluation: it
// needs the true relative camera motion, p_true in metres in the first
// camera's frame and q_true). Each is chi-square with its dof if S_z is
// right:
// - direction (2 dof): e = p_z - (|p_z| / |p_true|) p_true, the error of the
//   measured direction needing no scale, projected on the plane normal to
//   p_z, under S_z's translation block projected likewise;
// - rotation (3 dof): Log(q_true^-1 q_z) under S_z's rotation block.
struct RelativePoseNees {
  double direction = 0;
  double rotation = 0;
};
// nullopt if p_z or p_true is zero or not finite, or a block is not
// positive definite.
std::optional<RelativePoseNees> relative_pose_nees(const Eigen::Vector3d& p_z, const Eigen::Quaterniond& q_z,
                                                   const Matrix6d& S_z, const Eigen::Vector3d& p_true,
                                                   const Eigen::Quaterniond& q_true);

// A monocular camera whose scene lies at depth d along its optical axis z
// tells a small rotation dtheta about x or y from the sideways translation
// d (z x dtheta) only by the perspective across its field of view: both move
// the scene's image alike. Tracking against a map whose depths are not
// exact (its pose covariance holds the map fixed) makes such coupled errors
// (the rotation-translation ambiguity of narrow-field structure from motion).
// With dtheta_x, dtheta_y ~ N(0, sigma^2) [rad], adds sigma^2 G G^T to S_z
// ([dp; dtheta], p_z in the first camera's frame, vision units, d likewise),
// G's columns [0, d, 0, 1, 0, 0] and [-d, 0, 0, 0, 1, 0]. Roll and the
// translation along z are left alone.
void add_ambiguity_noise(double depth, double sigma, Matrix6d* S_z);

}  // namespace fusion
