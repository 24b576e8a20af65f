// The iterated EKF (fusion/include/fusion/ekf.hpp; conventions there and in
// docs/fusion.md). Covariance propagation exploits the block structure: only
// the 15x15 IMU block moves, the vision states are random walks.
#include "fusion/ekf.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "fusion/relative.hpp"
#include "fusion/so3.hpp"

namespace fusion {

namespace {

using Eigen::Matrix3d;
using Eigen::Quaterniond;
using Eigen::Vector3d;
using I = ErrorIndex;

void require(bool ok, const char* field) {
  if (!ok) throw std::invalid_argument(std::string("fusion: invalid option ") + field);
}

bool finite_q(const Quaterniond& q) { return q.coeffs().allFinite(); }

bool finite_state(const NominalState& x) {
  return x.p_w_i.allFinite() && x.v_w_i.allFinite() && finite_q(x.q_w_i) && x.b_g.allFinite() &&
         x.b_a.allFinite() && std::isfinite(x.lambda) && finite_q(x.q_i_c) && x.p_w_v.allFinite() &&
         finite_q(x.q_w_v) && x.p_i_c.allFinite();
}

// Finite, with a positive diagonal (a cheap sanity check; SPD is kept by the
// Joseph form); the fixed p_i_c's block stays zero.
bool sane_covariance(const MatrixEd& P, bool p_i_c_estimated) {
  if (!P.allFinite()) return false;
  const int n = p_i_c_estimated ? kErrorDim : I::p_ic;
  for (int i = 0; i < n; ++i)
    if (!(P(i, i) > 0.0)) return false;
  return true;
}

// Symmetric positive definite, judged on the correlation matrix
// D^-1/2 A D^-1/2 (D = diag A): the test must not depend on the units, which
// differ between the axes (metres, radians, vision units whose scale lambda
// drifts over orders of magnitude on a long run).
bool spd(const Eigen::MatrixXd& A) {
  if (!A.allFinite() || !(A.diagonal().minCoeff() > 0.0)) return false;
  const Eigen::VectorXd d = A.diagonal().cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd C = d.asDiagonal() * A * d.asDiagonal();
  if ((C - C.transpose()).cwiseAbs().maxCoeff() > 1e-9) return false;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(0.5 * (C + C.transpose()), Eigen::EigenvaluesOnly);
  if (es.info() != Eigen::Success) return false;
  return es.eigenvalues().minCoeff() > 1e-14 * es.eigenvalues().maxCoeff();
}

// A pose measurement's own validity (finite, non-zero quaternion, SPD
// covariance); Applied means "valid".
UpdateStatus check_measurement(const Vector3d& p, const Quaterniond& q, const Matrix6d& R) {
  if (!p.allFinite() || !finite_q(q) || q.norm() < 1e-6) return UpdateStatus::InvalidMeasurement;
  if (!R.allFinite() || !spd(R)) return UpdateStatus::InvalidCovariance;
  return UpdateStatus::Applied;
}

double ns_to_s(int64_t ns) { return 1e-9 * static_cast<double>(ns); }

// The world vertical in v: the direction of dtheta_wv that a global yaw moves.
Vector3d gauge_yaw_axis(const NominalState& x, const Vector3d& gravity_w) {
  const double g = gravity_w.norm();
  const Vector3d up = g > 0 ? Vector3d(-gravity_w / g) : Vector3d::UnitZ();
  return x.q_w_v.conjugate() * up;
}

}  // namespace

void ImuNoiseParams::validate() const {
  require(std::isfinite(acc_noise_density) && acc_noise_density > 0, "imu.acc_noise_density");
  require(std::isfinite(acc_random_walk) && acc_random_walk >= 0, "imu.acc_random_walk");
  require(std::isfinite(gyro_noise_density) && gyro_noise_density > 0, "imu.gyro_noise_density");
  require(std::isfinite(gyro_random_walk) && gyro_random_walk >= 0, "imu.gyro_random_walk");
}

void EkfOptions::validate() const {
  imu.validate();
  require(gravity_w.allFinite(), "gravity_w");
  require(std::isfinite(p_i_c_random_walk) && p_i_c_random_walk >= 0, "p_i_c_random_walk");
  require(std::isfinite(scale_random_walk) && scale_random_walk >= 0, "scale_random_walk");
  require(std::isfinite(q_i_c_random_walk) && q_i_c_random_walk >= 0, "q_i_c_random_walk");
  require(std::isfinite(p_w_v_random_walk) && p_w_v_random_walk >= 0, "p_w_v_random_walk");
  require(std::isfinite(q_w_v_random_walk) && q_w_v_random_walk >= 0, "q_w_v_random_walk");
  require(max_iterations >= 1, "max_iterations");
  require(std::isfinite(convergence_threshold) && convergence_threshold > 0, "convergence_threshold");
  require(!std::isnan(gate_chi2), "gate_chi2");
  require(max_consecutive_outliers >= 0, "max_consecutive_outliers");
  require(std::isfinite(max_imu_gap_s) && max_imu_gap_s > 0, "max_imu_gap_s");
  require(std::isfinite(max_extrapolation_s) && max_extrapolation_s >= 0, "max_extrapolation_s");
  require(std::isfinite(buffer_s) && buffer_s >= 0, "buffer_s");
}

const char* to_string(UpdateStatus s) {
  switch (s) {
    case UpdateStatus::Applied: return "applied";
    case UpdateStatus::Outlier: return "outlier";
    case UpdateStatus::NotInitialized: return "not initialized";
    case UpdateStatus::InvalidMeasurement: return "invalid measurement";
    case UpdateStatus::InvalidCovariance: return "invalid covariance";
    case UpdateStatus::TooOld: return "too old";
    case UpdateStatus::TooNew: return "too new";
    case UpdateStatus::NumericalFailure: return "numerical failure";
    case UpdateStatus::NoClone: return "no clone";
  }
  return "?";
}

const char* to_string(PredictStatus s) {
  switch (s) {
    case PredictStatus::Ok: return "ok";
    case PredictStatus::Gap: return "gap";
    case PredictStatus::NotInitialized: return "not initialized";
    case PredictStatus::NonFinite: return "non-finite";
    case PredictStatus::OutOfOrder: return "out of order";
    case PredictStatus::NumericalFailure: return "numerical failure";
  }
  return "?";
}

NominalState boxplus(const NominalState& x, const VectorEd& e) {
  NominalState y = x;
  y.p_w_i += e.segment<3>(I::p);
  y.v_w_i += e.segment<3>(I::v);
  y.q_w_i = (x.q_w_i * exp_so3(e.segment<3>(I::theta))).normalized();
  y.b_g += e.segment<3>(I::b_g);
  y.b_a += e.segment<3>(I::b_a);
  y.lambda += e(I::lambda);
  y.q_i_c = (x.q_i_c * exp_so3(e.segment<3>(I::theta_ic))).normalized();
  y.p_w_v += e.segment<3>(I::p_wv);
  y.q_w_v = (x.q_w_v * exp_so3(e.segment<3>(I::theta_wv))).normalized();
  y.p_i_c += e.segment<3>(I::p_ic);
  return y;
}

VectorEd boxminus(const NominalState& x, const NominalState& y) {
  VectorEd e;
  e.segment<3>(I::p) = x.p_w_i - y.p_w_i;
  e.segment<3>(I::v) = x.v_w_i - y.v_w_i;
  e.segment<3>(I::theta) = log_so3(y.q_w_i.conjugate() * x.q_w_i);
  e.segment<3>(I::b_g) = x.b_g - y.b_g;
  e.segment<3>(I::b_a) = x.b_a - y.b_a;
  e(I::lambda) = x.lambda - y.lambda;
  e.segment<3>(I::theta_ic) = log_so3(y.q_i_c.conjugate() * x.q_i_c);
  e.segment<3>(I::p_wv) = x.p_w_v - y.p_w_v;
  e.segment<3>(I::theta_wv) = log_so3(y.q_w_v.conjugate() * x.q_w_v);
  e.segment<3>(I::p_ic) = x.p_i_c - y.p_i_c;
  return e;
}

NominalState imu_step(const NominalState& x, const Vector3d& acc, const Vector3d& gyro, double dt,
                      const Vector3d& gravity_w, const ImuNoiseParams& noise, Matrix15d* F, Matrix15d* Qd) {
  const Vector3d a = acc - x.b_a;
  const Vector3d w = gyro - x.b_g;
  const Vector3d phi = w * dt;
  const Matrix3d R = x.q_w_i.toRotationMatrix();
  const Matrix3d G1 = left_jacobian(phi);    // integral_0^1 Exp(s phi) ds
  const Matrix3d G2 = second_integral(phi);  // integral_0^1 (1 - s) Exp(s phi) ds
  const Quaterniond dq = exp_so3(phi);
  const double dt2 = dt * dt;

  NominalState y = x;
  y.t_ns = x.t_ns;  // the caller sets the new time
  y.p_w_i = x.p_w_i + x.v_w_i * dt + 0.5 * gravity_w * dt2 + R * (G2 * a) * dt2;
  y.v_w_i = x.v_w_i + gravity_w * dt + R * (G1 * a) * dt;
  y.q_w_i = (x.q_w_i * dq).normalized();

  if (F != nullptr || Qd != nullptr) {
    Matrix15d Fm = Matrix15d::Identity();
    const Matrix3d Sa = skew(a);
    Fm.block<3, 3>(I::p, I::v) = Matrix3d::Identity() * dt;
    Fm.block<3, 3>(I::p, I::theta) = -R * skew(G2 * a) * dt2;
    Fm.block<3, 3>(I::p, I::b_g) = R * Sa * (dt2 * dt / 6.0);
    Fm.block<3, 3>(I::p, I::b_a) = -R * G2 * dt2;
    Fm.block<3, 3>(I::v, I::theta) = -R * skew(G1 * a) * dt;
    Fm.block<3, 3>(I::v, I::b_g) = R * Sa * (0.5 * dt2);
    Fm.block<3, 3>(I::v, I::b_a) = -R * G1 * dt;
    Fm.block<3, 3>(I::theta, I::theta) = dq.toRotationMatrix().transpose();
    Fm.block<3, 3>(I::theta, I::b_g) = -right_jacobian(phi) * dt;
    if (F != nullptr) *F = Fm;
    if (Qd != nullptr) {
      // Continuous noise enters dv (-R n_a: isotropic, so R drops out), dtheta
      // (-n_g) and the biases; trapezoidal rule over the step.
      Matrix15d Qc = Matrix15d::Zero();
      const double sa = noise.acc_noise_density, sg = noise.gyro_noise_density;
      const double sbg = noise.gyro_random_walk, sba = noise.acc_random_walk;
      Qc.block<3, 3>(I::v, I::v).diagonal().setConstant(sa * sa);
      Qc.block<3, 3>(I::theta, I::theta).diagonal().setConstant(sg * sg);
      Qc.block<3, 3>(I::b_g, I::b_g).diagonal().setConstant(sbg * sbg);
      Qc.block<3, 3>(I::b_a, I::b_a).diagonal().setConstant(sba * sba);
      Matrix15d Q = 0.5 * dt * (Fm * Qc * Fm.transpose() + Qc);
      *Qd = 0.5 * (Q + Q.transpose());
    }
  }
  return y;
}

void measure_pose(const NominalState& x, Vector3d* p_v_c, Quaterniond* q_v_c) {
  if (p_v_c != nullptr)
    *p_v_c = x.lambda * (x.q_w_v.conjugate() * (x.p_w_i + x.q_w_i * x.p_i_c - x.p_w_v));
  if (q_v_c != nullptr) *q_v_c = (x.q_w_v.conjugate() * x.q_w_i * x.q_i_c).normalized();
}

Matrix6xEd measurement_jacobian(const NominalState& x) {
  const Vector3d& p_i_c = x.p_i_c;
  const Matrix3d R_wv_T = x.q_w_v.toRotationMatrix().transpose();
  const Matrix3d R_wi = x.q_w_i.toRotationMatrix();
  const Vector3d m = x.p_w_i + R_wi * p_i_c - x.p_w_v;  // camera from the vision origin, world axes, m
  const Vector3d a = R_wv_T * m;
  const Matrix3d R_vc = (x.q_w_v.conjugate() * x.q_w_i * x.q_i_c).normalized().toRotationMatrix();
  const double l = x.lambda;
  Matrix6xEd H = Matrix6xEd::Zero();
  H.block<3, 3>(0, I::p) = l * R_wv_T;
  H.block<3, 3>(0, I::theta) = -l * R_wv_T * R_wi * skew(p_i_c);
  H.block<3, 1>(0, I::lambda) = a;
  H.block<3, 3>(0, I::p_wv) = -l * R_wv_T;
  H.block<3, 3>(0, I::theta_wv) = l * skew(a);
  H.block<3, 3>(0, I::p_ic) = l * R_wv_T * R_wi;
  // q_v_c = q_w_v^-1 q_w_i q_i_c with right perturbations of each factor.
  H.block<3, 3>(3, I::theta) = x.q_i_c.toRotationMatrix().transpose();
  H.block<3, 3>(3, I::theta_ic) = Matrix3d::Identity();
  H.block<3, 3>(3, I::theta_wv) = -R_vc.transpose();
  return H;
}

Vector6d pose_residual(const NominalState& x, const Vector3d& z_p, const Quaterniond& z_q, Matrix6xEd* H) {
  Vector3d hp;
  Quaterniond hq;
  measure_pose(x, &hp, &hq);
  Vector6d r;
  r.head<3>() = z_p - hp;
  r.tail<3>() = log_so3(hq.conjugate() * z_q);
  if (H != nullptr) {
    *H = measurement_jacobian(x);
    // Log(Exp(-J e) Exp(r)) ~= r - Jl^-1(r) J e.
    H->bottomRows<3>() = left_jacobian_inv(r.tail<3>()) * H->bottomRows<3>();
  }
  return r;
}

MatrixEd anchor_gauge(const NominalState& x, const MatrixEd& P, const Vector3d& gravity_w, double sigma) {
  const Vector3d u = gauge_yaw_axis(x, gravity_w);
  MatrixEd A = MatrixEd::Identity(), B = MatrixEd::Zero();
  A.block<3, 3>(I::p_wv, I::p_wv).setZero();
  A.block<3, 3>(I::theta_wv, I::theta_wv) = Matrix3d::Identity() - u * u.transpose();
  B.block<3, 3>(I::p_wv, I::p_wv) = Matrix3d::Identity();
  B.block<3, 3>(I::theta_wv, I::theta_wv) = u * u.transpose();
  MatrixEd out = A * P * A.transpose() + sigma * sigma * B;
  return 0.5 * (out + out.transpose());
}

Ekf::Ekf(const EkfOptions& opt) : opt_(opt) { opt_.validate(); }

InitStatus Ekf::initialize(const NominalState& x, const MatrixEd& P) {
  if (!finite_state(x) || x.q_w_i.norm() < 1e-6 || x.q_i_c.norm() < 1e-6 || x.q_w_v.norm() < 1e-6)
    return InitStatus::NonFiniteState;
  if (!(x.lambda > 0.0)) return InitStatus::InvalidScale;
  const bool pd = opt_.estimate_p_i_c ? spd(P) : spd(P.topLeftCorner<I::p_ic, I::p_ic>());
  if (!pd) return InitStatus::InvalidCovariance;
  x_ = x;
  x_.q_w_i.normalize();
  x_.q_i_c.normalize();
  x_.q_w_v.normalize();
  P_ = 0.5 * (P + P.transpose());
  if (!opt_.estimate_p_i_c) {
    P_.middleRows<3>(I::p_ic).setZero();
    P_.middleCols<3>(I::p_ic).setZero();
  }
  has_prev_ = false;
  has_imu_ = false;
  consecutive_outliers_ = 0;
  consecutive_rel_outliers_ = 0;
  clone_ = CloneState{};
  history_.clear();
  imu_.clear();
  events_.clear();
  has_relative_ = false;
  last_relative_ns_ = 0;
  hold_prune_ = false;
  info_ = UpdateInfo{};
  initialized_ = true;
  push_snapshot();
  return InitStatus::Ok;
}

void Ekf::push_snapshot() {
  history_.push_back(Snapshot{x_, P_, clone_, prev_, has_prev_});
  // While an event is tried (replay, extrapolation) the buffer's prefix
  // must stay put so a rejection can be undone; the caller prunes after.
  if (!hold_prune_) prune();
}

void Ekf::prune() {
  const int64_t horizon = x_.t_ns - static_cast<int64_t>(std::llround(opt_.buffer_s * 1e9));
  while (history_.size() > 1 && history_[1].x.t_ns <= horizon) history_.pop_front();
  const int64_t oldest = history_.front().x.t_ns;
  while (!imu_.empty() && imu_.front().t_ns <= oldest) imu_.pop_front();
  // Events at the oldest snapshot's time are in it (it is the last at its time).
  while (!events_.empty() && events_.front().t_ns <= oldest) events_.pop_front();
}

bool Ekf::step(const ImuSample& s, double* dt_out) {
  const double dt = ns_to_s(s.t_ns - x_.t_ns);
  if (dt_out != nullptr) *dt_out = dt;
  const Vector3d acc = has_prev_ ? Vector3d(0.5 * (prev_.acc + s.acc)) : s.acc;
  const Vector3d gyro = has_prev_ ? Vector3d(0.5 * (prev_.gyro + s.gyro)) : s.gyro;
  Matrix15d F, Qd;
  NominalState y = imu_step(x_, acc, gyro, dt, opt_.gravity_w, opt_.imu, &F, &Qd);
  y.t_ns = s.t_ns;
  MatrixEd P = P_;
  P.topLeftCorner<15, 15>() = F * P_.topLeftCorner<15, 15>() * F.transpose() + Qd;
  constexpr int kVision = kErrorDim - kImuErrorDim;
  P.topRightCorner<15, kVision>() = F * P_.topRightCorner<15, kVision>();
  P.bottomLeftCorner<kVision, 15>() = P.topRightCorner<15, kVision>().transpose();
  const double l = x_.lambda;
  P(I::lambda, I::lambda) += opt_.scale_random_walk * opt_.scale_random_walk * l * l * dt;
  Matrix3d Q_wv = Matrix3d::Identity() * (opt_.q_w_v_random_walk * opt_.q_w_v_random_walk * dt);
  if (opt_.anchor_gauge) {
    const Vector3d u = gauge_yaw_axis(x_, opt_.gravity_w);
    Q_wv = (Matrix3d::Identity() - u * u.transpose()) * Q_wv * (Matrix3d::Identity() - u * u.transpose());
  } else {
    P.block<3, 3>(I::p_wv, I::p_wv).diagonal().array() += opt_.p_w_v_random_walk * opt_.p_w_v_random_walk * dt;
  }
  P.block<3, 3>(I::theta_wv, I::theta_wv) += Q_wv;
  P.block<3, 3>(I::theta_ic, I::theta_ic).diagonal().array() += opt_.q_i_c_random_walk * opt_.q_i_c_random_walk * dt;
  if (opt_.estimate_p_i_c)
    P.block<3, 3>(I::p_ic, I::p_ic).diagonal().array() += opt_.p_i_c_random_walk * opt_.p_i_c_random_walk * dt;
  P.topLeftCorner<15, 15>() = 0.5 * (P.topLeftCorner<15, 15>() + P.topLeftCorner<15, 15>().transpose()).eval();
  // The clone is static: only the cross-covariance follows F (vision rows: identity).
  MatrixEx6d P_xc = clone_.P_xc;
  if (clone_.active) P_xc.topRows<15>() = (F * clone_.P_xc.topRows<15>()).eval();
  if (!finite_state(y) || !sane_covariance(P, opt_.estimate_p_i_c) || !P_xc.allFinite()) return false;
  x_ = y;
  P_ = P;
  clone_.P_xc = P_xc;
  prev_ = s;
  has_prev_ = true;
  push_snapshot();
  return true;
}

bool Ekf::advance_to(int64_t t_ns, const ImuSample* next) {
  if (t_ns == x_.t_ns) return true;
  ImuSample s;
  s.t_ns = t_ns;
  if (has_prev_ && next != nullptr && next->t_ns > prev_.t_ns) {
    const double u = static_cast<double>(t_ns - prev_.t_ns) / static_cast<double>(next->t_ns - prev_.t_ns);
    s.acc = (1.0 - u) * prev_.acc + u * next->acc;
    s.gyro = (1.0 - u) * prev_.gyro + u * next->gyro;
  } else if (has_prev_) {
    s.acc = prev_.acc;
    s.gyro = prev_.gyro;
  } else if (next != nullptr) {
    s.acc = next->acc;
    s.gyro = next->gyro;
  } else {
    return false;  // no rates known at all
  }
  return step(s, nullptr);
}

PredictStatus Ekf::propagate(const ImuSample& s) {
  if (!initialized_) return PredictStatus::NotInitialized;
  if (!s.acc.allFinite() || !s.gyro.allFinite()) return PredictStatus::NonFinite;
  if (has_imu_ && s.t_ns <= last_imu_ns_) return PredictStatus::OutOfOrder;
  if (s.t_ns < x_.t_ns) {
    // The state runs ahead of the IMU (a pose was extrapolated): redo from before this sample.
    if (history_.front().x.t_ns > s.t_ns) return PredictStatus::OutOfOrder;
    imu_.push_back(s);
    has_imu_ = true;
    last_imu_ns_ = s.t_ns;
    UpdateInfo unused;
    if (!replay_from(s.t_ns, nullptr, &unused)) return PredictStatus::NumericalFailure;
    return PredictStatus::Ok;
  }
  if (s.t_ns == x_.t_ns) {
    // Primes the rates at the current time (first sample, or a real sample
    // where a pose had been extrapolated to).
    prev_ = s;
    has_prev_ = true;
    history_.back().prev = s;
    history_.back().has_prev = true;
    imu_.push_back(s);
    has_imu_ = true;
    last_imu_ns_ = s.t_ns;
    return PredictStatus::Ok;
  }
  double dt = 0;
  if (!step(s, &dt)) return PredictStatus::NumericalFailure;
  imu_.push_back(s);
  has_imu_ = true;
  last_imu_ns_ = s.t_ns;
  prune();
  return dt > opt_.max_imu_gap_s ? PredictStatus::Gap : PredictStatus::Ok;
}

template <class Residual>
UpdateStatus Ekf::iterate(const Residual& residual, const Matrix6d& Rm, UpdateInfo* info, bool gate) {
  const bool aug = clone_.active;
  const int n = aug ? kErrorDim + 6 : kErrorDim;
  Eigen::MatrixXd P0(n, n);
  P0.topLeftCorner<kErrorDim, kErrorDim>() = P_;
  if (aug) {
    P0.topRightCorner<kErrorDim, 6>() = clone_.P_xc;
    P0.bottomLeftCorner<6, kErrorDim>() = clone_.P_xc.transpose();
    P0.bottomRightCorner<6, 6>() = clone_.P_cc;
  }
  const NominalState x0 = x_;
  const PoseClone c0 = clone_.c;
  NominalState xi = x0;
  PoseClone ci = c0;
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(6, n), K(n, 6);
  Eigen::VectorXd d(n), e(n);
  Matrix6xEd Hx;
  Matrix6d Hc;
  info->iterations = 0;
  for (int it = 0; it < opt_.max_iterations; ++it) {
    const Vector6d r = residual(xi, ci, &Hx, &Hc);
    H.leftCols<kErrorDim>() = Hx;
    d.head<kErrorDim>() = boxminus(xi, x0);
    if (aug) {
      H.rightCols<6>() = Hc;
      d.segment<3>(kErrorDim) = ci.p_w_i - c0.p_w_i;
      d.segment<3>(kErrorDim + 3) = log_so3(c0.q_w_i.conjugate() * ci.q_w_i);
    }
    const Eigen::MatrixXd PHt = P0 * H.transpose();
    Matrix6d S = H * PHt + Rm;
    S = 0.5 * (S + S.transpose()).eval();
    const Eigen::LLT<Matrix6d> llt(S);
    if (llt.info() != Eigen::Success || !r.allFinite()) return UpdateStatus::NumericalFailure;
    if (it == 0) {
      info->mahalanobis_sq = r.dot(llt.solve(r));
      if (!std::isfinite(info->mahalanobis_sq)) return UpdateStatus::NumericalFailure;
      if (gate && opt_.gate_chi2 > 0 && info->mahalanobis_sq > opt_.gate_chi2) return UpdateStatus::Outlier;
    }
    K = llt.solve(PHt.transpose()).transpose();
    // Gauss-Newton step of the MAP cost around (xi, ci) (d = their deviation from the prior).
    e = -d + K * (r + H * d);
    xi = boxplus(xi, VectorEd(e.head<kErrorDim>()));
    if (aug) ci = boxplus(ci, Vector6d(e.tail<6>()));
    info->iterations = it + 1;
    info->last_step_norm = e.norm();
    if (!(info->last_step_norm >= opt_.convergence_threshold)) break;  // also stops on NaN
  }
  const Eigen::MatrixXd IKH = Eigen::MatrixXd::Identity(n, n) - K * H;
  Eigen::MatrixXd P = IKH * P0 * IKH.transpose() + K * Rm * K.transpose();
  P = 0.5 * (P + P.transpose()).eval();
  const MatrixEd Px = P.topLeftCorner<kErrorDim, kErrorDim>();
  if (!finite_state(xi) || !(xi.lambda > 0.0) || !sane_covariance(Px, opt_.estimate_p_i_c) || !P.allFinite())
    return UpdateStatus::NumericalFailure;
  if (aug) {
    if (!ci.p_w_i.allFinite() || !finite_q(ci.q_w_i)) return UpdateStatus::NumericalFailure;
    for (int i = 0; i < 6; ++i)
      if (!(P(kErrorDim + i, kErrorDim + i) > 0.0)) return UpdateStatus::NumericalFailure;
    clone_.c = ci;
    clone_.P_xc = P.topRightCorner<kErrorDim, 6>();
    clone_.P_cc = P.bottomRightCorner<6, 6>();
  }
  xi.t_ns = x0.t_ns;
  x_ = xi;
  P_ = Px;
  push_snapshot();
  return UpdateStatus::Applied;
}

UpdateStatus Ekf::apply(const Event& m, UpdateInfo* info, bool gate) {
  switch (m.kind) {
    case EventKind::Absolute: {
      auto residual = [&](const NominalState& x, const PoseClone&, Matrix6xEd* Hx, Matrix6d* Hc) {
        Hc->setZero();  // an absolute pose does not see the clone
        return pose_residual(x, m.p, m.q, Hx);
      };
      return iterate(residual, m.R, info, gate);
    }
    case EventKind::Relative: {
      if (!clone_.active) return UpdateStatus::NoClone;
      auto residual = [&](const NominalState& x, const PoseClone& c, Matrix6xEd* Hx, Matrix6d* Hc) {
        return relative_residual(c, x, m.p, m.q, Hx, Hc);
      };
      const UpdateStatus st = iterate(residual, m.R, info, gate);
      if (st != UpdateStatus::Applied) return st;
      if (m.reclone) {
        take_clone();
      } else {
        clone_.active = false;
        set_clone_snapshot();
      }
      return st;
    }
    case EventKind::Clone:
      take_clone();
      return UpdateStatus::Applied;
    case EventKind::Drop:
      clone_.active = false;
      set_clone_snapshot();
      return UpdateStatus::Applied;
  }
  return UpdateStatus::NumericalFailure;
}

void Ekf::take_clone() {
  clone_.active = true;
  clone_.c = PoseClone{x_.t_ns, x_.p_w_i, x_.q_w_i};
  // The clone error equals the current [dp; dtheta]: copy those rows / columns.
  for (int j = 0; j < 2; ++j) {
    const int src = j == 0 ? ErrorIndex::p : ErrorIndex::theta;
    clone_.P_xc.middleCols<3>(3 * j) = P_.middleCols<3>(src);
    for (int k = 0; k < 2; ++k) {
      const int src2 = k == 0 ? ErrorIndex::p : ErrorIndex::theta;
      clone_.P_cc.block<3, 3>(3 * j, 3 * k) = P_.block<3, 3>(src, src2);
    }
  }
  set_clone_snapshot();
}

void Ekf::set_clone_snapshot() {
  // The last snapshot is the current state (a replay restores the last one
  // at a time, so one per time suffices).
  if (!history_.empty() && history_.back().x.t_ns == x_.t_ns) {
    history_.back().clone = clone_;
  } else {
    push_snapshot();
  }
}

bool Ekf::clone_pose(int64_t t_ns) {
  if (!initialized_) return false;
  if (has_relative_ && t_ns < last_relative_ns_) return false;
  UpdateInfo scratch;
  const Event m{EventKind::Clone, t_ns, Vector3d::Zero(), Quaterniond::Identity(), Matrix6d::Zero(), false};
  if (fuse(m, &scratch) != UpdateStatus::Applied) return false;
  has_relative_ = true;
  last_relative_ns_ = t_ns;
  return true;
}

bool Ekf::clone_pose() {
  if (!initialized_ || (has_imu_ && x_.t_ns > last_imu_ns_)) return false;
  return clone_pose(x_.t_ns);
}

void Ekf::drop_clone() {
  if (!initialized_ || !clone_.active) return;
  UpdateInfo scratch;
  const Event m{EventKind::Drop, x_.t_ns, Vector3d::Zero(), Quaterniond::Identity(), Matrix6d::Zero(), false};
  if (fuse(m, &scratch) != UpdateStatus::Applied) return;
  has_relative_ = true;
  last_relative_ns_ = std::max(last_relative_ns_, m.t_ns);
}

UpdateStatus Ekf::update_relative(const Vector3d& p_rel, const Quaterniond& q_rel, const Matrix6d& R, bool reclone) {
  info_ = UpdateInfo{};
  auto done = [this](UpdateStatus s) {
    info_.status = s;
    return s;
  };
  // The checks in their original order (callers count the statuses).
  if (!initialized_) return done(UpdateStatus::NotInitialized);
  if (!clone_.active) return done(UpdateStatus::NoClone);
  if (const UpdateStatus bad = check_measurement(p_rel, q_rel, R); bad != UpdateStatus::Applied) return done(bad);
  if (has_imu_ && x_.t_ns > last_imu_ns_) return done(UpdateStatus::TooNew);
  return relative_event(x_.t_ns, p_rel, q_rel, R, reclone);
}

UpdateStatus Ekf::update_relative(int64_t t_ns, const Vector3d& p_rel, const Quaterniond& q_rel, const Matrix6d& R,
                                  bool reclone) {
  info_ = UpdateInfo{};
  if (!initialized_) return info_.status = UpdateStatus::NotInitialized;
  if (const UpdateStatus bad = check_measurement(p_rel, q_rel, R); bad != UpdateStatus::Applied)
    return info_.status = bad;
  return relative_event(t_ns, p_rel, q_rel, R, reclone);
}

UpdateStatus Ekf::relative_event(int64_t t_ns, const Vector3d& p_rel, const Quaterniond& q_rel, const Matrix6d& R,
                                 bool reclone) {
  auto done = [this](UpdateStatus s) {
    info_.status = s;
    return s;
  };
  // Older than its clone (or a later relative event): it would be applied against the wrong clone.
  if (has_relative_ && t_ns < last_relative_ns_) return done(UpdateStatus::TooOld);
  if (history_.front().x.t_ns > t_ns) return done(UpdateStatus::TooOld);
  if (t_ns > x_.t_ns && ns_to_s(t_ns - x_.t_ns) > opt_.max_extrapolation_s) return done(UpdateStatus::TooNew);
  // No relative event lies after t_ns, so the clone held at t_ns is the current one.
  if (!clone_.active) return done(UpdateStatus::NoClone);
  const Event m{EventKind::Relative, t_ns, p_rel, q_rel.normalized(), 0.5 * (R + R.transpose()), reclone};
  info_.gate_bypassed =
      opt_.max_consecutive_outliers > 0 && consecutive_rel_outliers_ >= opt_.max_consecutive_outliers;
  const UpdateStatus st = fuse(m, &info_);
  if (st == UpdateStatus::Outlier) ++consecutive_rel_outliers_;
  if (st != UpdateStatus::Applied) return done(st);
  consecutive_rel_outliers_ = 0;
  has_relative_ = true;
  last_relative_ns_ = t_ns;
  return done(st);
}

bool Ekf::replay_from(int64_t t_ns, const Event* fresh, UpdateInfo* fresh_info) {
  size_t j = history_.size();
  while (j > 0 && history_[j - 1].x.t_ns > t_ns) --j;
  if (j == 0) return false;
  const Snapshot snap = history_[j - 1];
  // What a rejected fresh event must put back: the current state, the
  // snapshots after snap and the later events.
  struct Kept {
    NominalState x;
    MatrixEd P;
    CloneState clone;
    ImuSample prev;
    bool has_prev;
  };
  const Kept kept{x_, P_, clone_, prev_, has_prev_};
  std::vector<Snapshot> tail;
  if (fresh != nullptr) tail.assign(history_.begin() + static_cast<std::ptrdiff_t>(j), history_.end());
  history_.erase(history_.begin() + static_cast<std::ptrdiff_t>(j), history_.end());
  x_ = snap.x;
  P_ = snap.P;
  clone_ = snap.clone;
  prev_ = snap.prev;
  has_prev_ = snap.has_prev;

  std::vector<Event> events;
  while (!events_.empty() && events_.back().t_ns > snap.x.t_ns) {
    events.push_back(events_.back());
    events_.pop_back();
  }
  std::reverse(events.begin(), events.end());
  const std::vector<Event> later = fresh != nullptr ? events : std::vector<Event>{};
  size_t fresh_index = events.size() + 1;
  if (fresh != nullptr) {
    // After the events of equal time, which were applied first originally.
    auto pos = std::upper_bound(events.begin(), events.end(), fresh->t_ns,
                                [](int64_t t, const Event& p) { return t < p.t_ns; });
    fresh_index = static_cast<size_t>(pos - events.begin());
    events.insert(pos, *fresh);
  }
  std::vector<ImuSample> samples;
  for (const ImuSample& s : imu_)
    if (s.t_ns > snap.x.t_ns) samples.push_back(s);

  const bool held = hold_prune_;
  hold_prune_ = true;
  size_t k = 0, m = 0;
  int replayed_imu = 0, replayed_poses = 0;
  while (m < events.size() || k < samples.size()) {
    if (m < events.size() && (k == samples.size() || events[m].t_ns < samples[k].t_ns)) {
      UpdateInfo scratch;
      UpdateInfo* info = (m == fresh_index) ? fresh_info : &scratch;
      UpdateStatus st = UpdateStatus::NumericalFailure;
      // Re-applied updates passed (or bypassed) the gate before: not gated again.
      const bool gate = (m == fresh_index) && !fresh_info->gate_bypassed;
      if (advance_to(events[m].t_ns, k < samples.size() ? &samples[k] : nullptr)) st = apply(events[m], info, gate);
      info->status = st;
      if (st == UpdateStatus::Applied) events_.push_back(events[m]);
      const bool measurement = events[m].kind == EventKind::Absolute || events[m].kind == EventKind::Relative;
      if (m != fresh_index && measurement) ++replayed_poses;
      ++m;
    } else {
      step(samples[k], nullptr);
      ++replayed_imu;
      ++k;
    }
  }
  hold_prune_ = held;
  if (fresh != nullptr && fresh_info->status != UpdateStatus::Applied) {
    // Rejected: exactly as before (a replay without it could still differ by
    // the step split at its time).
    history_.resize(j);
    history_.insert(history_.end(), tail.begin(), tail.end());
    while (!events_.empty() && events_.back().t_ns > snap.x.t_ns) events_.pop_back();
    events_.insert(events_.end(), later.begin(), later.end());
    x_ = kept.x;
    P_ = kept.P;
    clone_ = kept.clone;
    prev_ = kept.prev;
    has_prev_ = kept.has_prev;
  }
  if (!hold_prune_) prune();
  fresh_info->replayed_imu = replayed_imu;
  fresh_info->replayed_poses = replayed_poses;
  return true;
}

UpdateStatus Ekf::update_pose(int64_t t_ns, const Vector3d& p_v_c, const Quaterniond& q_v_c, const Matrix6d& R) {
  info_ = UpdateInfo{};
  auto done = [this](UpdateStatus s) {
    info_.status = s;
    return s;
  };
  if (!initialized_) return done(UpdateStatus::NotInitialized);
  if (const UpdateStatus bad = check_measurement(p_v_c, q_v_c, R); bad != UpdateStatus::Applied) return done(bad);
  const Event m{EventKind::Absolute, t_ns, p_v_c, q_v_c.normalized(), 0.5 * (R + R.transpose()), false};
  info_.gate_bypassed = opt_.max_consecutive_outliers > 0 && consecutive_outliers_ >= opt_.max_consecutive_outliers;
  const UpdateStatus st = fuse(m, &info_);
  if (st == UpdateStatus::Outlier) ++consecutive_outliers_;
  else if (st == UpdateStatus::Applied) consecutive_outliers_ = 0;
  return done(st);
}

UpdateStatus Ekf::fuse(const Event& m, UpdateInfo* info) {
  const int64_t t_ns = m.t_ns;
  if (t_ns >= x_.t_ns) {
    if (ns_to_s(t_ns - x_.t_ns) > opt_.max_extrapolation_s) return UpdateStatus::TooNew;
    // Kept to undo the extrapolation if the event is not applied.
    const NominalState x_keep = x_;
    const MatrixEd P_keep = P_;
    const CloneState clone_keep = clone_;
    const ImuSample prev_keep = prev_;
    const bool has_prev_keep = has_prev_;
    const size_t hist_keep = history_.size();
    UpdateStatus st = UpdateStatus::TooNew;
    const bool held = hold_prune_;
    hold_prune_ = true;
    if (advance_to(t_ns, nullptr)) st = apply(m, info, !info->gate_bypassed);
    hold_prune_ = held;
    if (st != UpdateStatus::Applied) {
      x_ = x_keep;
      P_ = P_keep;
      clone_ = clone_keep;
      prev_ = prev_keep;
      has_prev_ = has_prev_keep;
      if (history_.size() > hist_keep) history_.resize(hist_keep);
      return st;
    }
    events_.push_back(m);
    if (!hold_prune_) prune();
    return st;
  }
  if (history_.front().x.t_ns > t_ns) return UpdateStatus::TooOld;
  if (!replay_from(t_ns, &m, info)) return UpdateStatus::TooOld;
  return info->status;
}

GravityAlignment attitude_from_gravity(const std::vector<ImuSample>& samples, const Vector3d& gravity_w,
                                       double acc_tolerance, double gyro_tolerance) {
  GravityAlignment out;
  if (samples.empty()) return out;
  Vector3d acc = Vector3d::Zero(), gyro = Vector3d::Zero();
  for (const ImuSample& s : samples) {
    if (!s.acc.allFinite() || !s.gyro.allFinite()) {
      out.status = AlignStatus::NonFinite;
      return out;
    }
    acc += s.acc;
    gyro += s.gyro;
  }
  const double n = static_cast<double>(samples.size());
  acc /= n;
  gyro /= n;
  double spread = 0;
  for (const ImuSample& s : samples) spread += (s.gyro - gyro).squaredNorm();
  spread = std::sqrt(spread / n);
  out.acc_norm = acc.norm();
  out.b_g = gyro;
  const double g = gravity_w.norm();
  if (!(g > 0) || !(out.acc_norm > 0)) {
    out.status = AlignStatus::NotStill;
    return out;
  }
  // At rest acc = -R_w_i^T g_w: R_w_i takes acc / |acc| to -g_w / |g_w|.
  out.q_w_i = Quaterniond::FromTwoVectors(acc / out.acc_norm, -gravity_w / g).normalized();
  out.b_a = (out.acc_norm - g) / out.acc_norm * acc;
  out.status = (std::abs(out.acc_norm - g) > acc_tolerance || spread > gyro_tolerance) ? AlignStatus::NotStill
                                                                                        : AlignStatus::Ok;
  return out;
}

std::optional<size_t> motion_onset(const std::vector<ImuSample>& samples, const ImuNoiseParams& noise, double span_s,
                                   double sigmas) {
  if (samples.size() < 4) return std::nullopt;
  const int64_t t_last = samples.back().t_ns;
  const auto span_ns = static_cast<int64_t>(span_s * 1e9);
  size_t r = samples.size();
  while (r > 0 && t_last - samples[r - 1].t_ns < span_ns) --r;
  const size_t n_old = r, n_new = samples.size() - r;
  if (n_old < 2 || n_new < 2) return std::nullopt;
  // Means and spreads of [acc, gyro] before the span, and the span's means.
  auto reading = [](const ImuSample& s) { return (Vector6d() << s.acc, s.gyro).finished(); };
  Vector6d mean_old = Vector6d::Zero(), mean_new = Vector6d::Zero(), var_old = Vector6d::Zero();
  for (size_t k = 0; k < r; ++k) mean_old += reading(samples[k]);
  mean_old /= static_cast<double>(n_old);
  for (size_t k = 0; k < r; ++k) var_old += (reading(samples[k]) - mean_old).cwiseAbs2();
  var_old /= static_cast<double>(n_old - 1);
  for (size_t k = r; k < samples.size(); ++k) mean_new += reading(samples[k]);
  mean_new /= static_cast<double>(n_new);
  // The datasheet's per-sample std at the record's mean rate.
  const double dt = 1e-9 * static_cast<double>(t_last - samples.front().t_ns) / static_cast<double>(samples.size() - 1);
  if (!(dt > 0)) return std::nullopt;
  const double floor_acc = noise.acc_noise_density / std::sqrt(dt), floor_gyro = noise.gyro_noise_density / std::sqrt(dt);
  const double se = std::sqrt(1.0 / static_cast<double>(n_old) + 1.0 / static_cast<double>(n_new));
  for (int i = 0; i < 6; ++i) {
    const double sd = std::max(std::sqrt(var_old[i]), i < 3 ? floor_acc : floor_gyro);
    if (!(std::abs(mean_new[i] - mean_old[i]) <= sigmas * sd * se)) return r;
  }
  return std::nullopt;
}

}  // namespace fusion
