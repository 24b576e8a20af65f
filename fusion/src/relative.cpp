// Relative-pose measurement of a clone and the current state
// (fusion/include/fusion/relative.hpp; conventions there). The filter side
// (cloning, cross-covariance, augmented update) is in ekf.cpp.
#include "fusion/relative.hpp"

#include <Eigen/Cholesky>

#include <cmath>

#include "fusion/so3.hpp"

namespace fusion {

using Eigen::Matrix3d;
using Eigen::Quaterniond;
using Eigen::Vector3d;
using I = ErrorIndex;

PoseClone boxplus(const PoseClone& c, const Vector6d& e) {
  PoseClone y = c;
  y.p_w_i += e.head<3>();
  y.q_w_i = (c.q_w_i * exp_so3(e.tail<3>())).normalized();
  return y;
}

void measure_relative(const PoseClone& c, const NominalState& x, Vector3d* p_rel,
                      Quaterniond* q_rel) {
  const Vector3d& p_i_c = x.p_i_c;
  if (p_rel != nullptr) {
    const Vector3d m = x.p_w_i + x.q_w_i * p_i_c - c.p_w_i - c.q_w_i * p_i_c;
    *p_rel = x.lambda * (x.q_i_c.conjugate() * (c.q_w_i.conjugate() * m));
  }
  if (q_rel != nullptr) *q_rel = (x.q_i_c.conjugate() * c.q_w_i.conjugate() * x.q_w_i * x.q_i_c).normalized();
}

void relative_jacobian(const PoseClone& c, const NominalState& x, Matrix6xEd* H_x,
                       Matrix6d* H_c) {
  const Vector3d& p_i_c = x.p_i_c;
  const Matrix3d R = x.q_w_i.toRotationMatrix();
  const Matrix3d Rc = c.q_w_i.toRotationMatrix();
  const Matrix3d Ric = x.q_i_c.toRotationMatrix();
  const Vector3d m = x.p_w_i + R * p_i_c - c.p_w_i - Rc * p_i_c;
  const Vector3d a = Rc.transpose() * m;  // in IMU frame k
  const Vector3d b = Ric.transpose() * a;  // in camera frame k (metric)
  const double l = x.lambda;
  Quaterniond hq;
  measure_relative(c, x, nullptr, &hq);
  const Matrix3d Rh = hq.toRotationMatrix();
  const Matrix3d A = Ric.transpose() * Rc.transpose();
  if (H_x != nullptr) {
    H_x->setZero();
    H_x->block<3, 3>(0, I::p) = l * A;
    H_x->block<3, 3>(0, I::theta) = -l * A * R * skew(p_i_c);
    H_x->block<3, 1>(0, I::lambda) = b;
    H_x->block<3, 3>(0, I::theta_ic) = l * skew(b);
    H_x->block<3, 3>(0, I::p_ic) = l * A * (R - Rc);  // the lever arm at both ends
    H_x->block<3, 3>(3, I::theta) = Ric.transpose();
    H_x->block<3, 3>(3, I::theta_ic) = Matrix3d::Identity() - Rh.transpose();
  }
  if (H_c != nullptr) {
    H_c->setZero();
    H_c->block<3, 3>(0, 0) = -l * A;
    H_c->block<3, 3>(0, 3) = l * Ric.transpose() * (skew(a) + skew(p_i_c));
    H_c->block<3, 3>(3, 3) = -Rh.transpose() * Ric.transpose();
  }
}

Vector6d relative_residual(const PoseClone& c, const NominalState& x, const Vector3d& z_p,
                           const Quaterniond& z_q, Matrix6xEd* H_x, Matrix6d* H_c) {
  Vector3d hp;
  Quaterniond hq;
  measure_relative(c, x, &hp, &hq);
  Vector6d r;
  r.head<3>() = z_p - hp;
  r.tail<3>() = log_so3(hq.conjugate() * z_q);
  if (H_x != nullptr || H_c != nullptr) {
    Matrix6xEd Hx;
    Matrix6d Hc;
    relative_jacobian(c, x, &Hx, &Hc);
    const Matrix3d Jinv = left_jacobian_inv(r.tail<3>());
    Hx.bottomRows<3>() = (Jinv * Hx.bottomRows<3>()).eval();
    Hc.bottomRows<3>() = (Jinv * Hc.bottomRows<3>()).eval();
    if (H_x != nullptr) *H_x = Hx;
    if (H_c != nullptr) *H_c = Hc;
  }
  return r;
}

void relative_pose(const Eigen::Vector3d& p_a, const Eigen::Quaterniond& q_a, const Matrix6d& S_a,
                   const Eigen::Vector3d& p_b, const Eigen::Quaterniond& q_b, const Matrix6d& S_b,
                   Eigen::Vector3d* p_z, Eigen::Quaterniond* q_z, Matrix6d* S_z) {
  const Eigen::Matrix3d Rt_a = q_a.toRotationMatrix().transpose();
  const Eigen::Quaterniond q = (q_a.conjugate() * q_b).normalized();
  const Eigen::Vector3d p = Rt_a * (p_b - p_a);
  Matrix6d J_a = Matrix6d::Zero(), J_b = Matrix6d::Zero();
  J_a.topLeftCorner<3, 3>() = -Rt_a;
  J_a.topRightCorner<3, 3>() = skew(p);
  J_a.bottomRightCorner<3, 3>() = -q.toRotationMatrix().transpose();
  J_b.topLeftCorner<3, 3>() = Rt_a;
  J_b.bottomRightCorner<3, 3>().setIdentity();
  if (p_z) *p_z = p;
  if (q_z) *q_z = q;
  if (S_z) *S_z = J_a * S_a * J_a.transpose() + J_b * S_b * J_b.transpose();
}

void add_scale_noise(const Eigen::Vector3d& p_z, double sigma, Matrix6d* S_z) {
  S_z->topLeftCorner<3, 3>() += (sigma * sigma) * p_z * p_z.transpose();
}

bool condition_on_rotation(Matrix6d* S) {
  const Eigen::LLT<Eigen::Matrix3d> llt(S->bottomRightCorner<3, 3>());
  if (llt.info() != Eigen::Success) return false;
  const Eigen::Matrix3d S_tr = S->topRightCorner<3, 3>();
  Eigen::Matrix3d S_tt = S->topLeftCorner<3, 3>() - S_tr * llt.solve(S_tr.transpose());
  S_tt = (0.5 * (S_tt + S_tt.transpose())).eval();
  if (!S_tt.allFinite() || Eigen::LLT<Eigen::Matrix3d>(S_tt).info() != Eigen::Success) return false;
  S->topLeftCorner<3, 3>() = S_tt;
  S->topRightCorner<3, 3>().setZero();
  S->bottomLeftCorner<3, 3>().setZero();
  return true;
}

std::optional<RelativePoseNees> relative_pose_nees(const Eigen::Vector3d& p_z, const Eigen::Quaterniond& q_z,
                                                   const Matrix6d& S_z, const Eigen::Vector3d& p_true,
                                                   const Eigen::Quaterniond& q_true) {
  const double n_z = p_z.norm(), n_t = p_true.norm();
  if (!(n_z > 0 && n_t > 0 && std::isfinite(n_z) && std::isfinite(n_t))) return std::nullopt;
  const Eigen::Vector3d u = p_z / n_z;
  Eigen::Matrix<double, 2, 3> B;
  B.row(0) = u.unitOrthogonal().transpose();
  B.row(1) = u.cross(u.unitOrthogonal()).transpose();
  const Eigen::Vector2d e = B * (p_z - (n_z / n_t) * p_true);
  const Eigen::LLT<Eigen::Matrix2d> llt_d(B * S_z.topLeftCorner<3, 3>() * B.transpose());
  const Eigen::LLT<Eigen::Matrix3d> llt_r(S_z.bottomRightCorner<3, 3>());
  if (llt_d.info() != Eigen::Success || llt_r.info() != Eigen::Success) return std::nullopt;
  const Eigen::Vector3d er = log_so3(q_true.conjugate() * q_z);
  RelativePoseNees n;
  n.direction = e.dot(llt_d.solve(e));
  n.rotation = er.dot(llt_r.solve(er));
  if (!std::isfinite(n.direction) || !std::isfinite(n.rotation)) return std::nullopt;
  return n;
}

void add_ambiguity_noise(double depth, double sigma, Matrix6d* S_z) {
  Eigen::Matrix<double, 6, 2> G = Eigen::Matrix<double, 6, 2>::Zero();
  G(1, 0) = depth;  // dtheta_x: the scene's image moves as under dp_y = d dtheta_x
  G(3, 0) = 1;
  G(0, 1) = -depth;  // dtheta_y: as under dp_x = -d dtheta_y
  G(4, 1) = 1;
  *S_z += (sigma * sigma) * G * G.transpose();
}

}  // namespace fusion
