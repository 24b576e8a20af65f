// Visual-inertial alignment (fusion/vi_align.hpp, docs/fusion_init.md).
// Conventions as the header: metric v frame, lambda in vision units per
// metre (s = 1 / lambda), Hamilton quaternions, rotation errors and bias
// Jacobians on the right.
#include "fusion/vi_align.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "fusion/so3.hpp"

namespace fusion {

namespace {

using Eigen::Matrix3d;
using Eigen::MatrixXd;
using Eigen::Quaterniond;
using Eigen::Vector3d;
using Eigen::VectorXd;

void require(bool ok, const char* field) {
  if (!ok) throw std::invalid_argument(std::string("ViAlignOptions::") + field + " is invalid");
}

double seconds(int64_t dt_ns) { return static_cast<double>(dt_ns) * 1e-9; }

bool finite_pose(const VisualPose& p) {
  return p.p_v_c.allFinite() && p.q_v_c.coeffs().allFinite() && p.q_v_c.coeffs().norm() > 1e-12;
}

// Linear interpolation of the rates at t (a.t_ns <= t <= b.t_ns, a before b).
ImuSample interpolate(const ImuSample& a, const ImuSample& b, int64_t t_ns) {
  ImuSample s;
  s.t_ns = t_ns;
  const double w = static_cast<double>(t_ns - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
  s.acc = (1.0 - w) * a.acc + w * b.acc;
  s.gyro = (1.0 - w) * a.gyro + w * b.gyro;
  return s;
}

// Least squares min |A x - b| with columns scaled to unit norm (the unknowns
// mix m/s, m/s^2 and metres per vision unit), by column-pivoting QR, so that
// a rank-deficient system (degenerate motion) is detected rather than solved.
struct LsSolution {
  bool ok = false;      // full column rank
  VectorXd x;
  MatrixXd cov;         // (A^T A)^-1 (unscaled by the residual variance)
  double rss = 0;       // |A x - b|^2
  double sigma2 = 0;    // rss / (rows - cols): the residual variance
};

LsSolution solve_ls(const MatrixXd& A, const VectorXd& b) {
  LsSolution out;
  const Eigen::Index m = A.rows(), n = A.cols();
  if (m <= n) return out;
  VectorXd d(n);
  for (Eigen::Index j = 0; j < n; ++j) {
    const double c = A.col(j).norm();
    if (!(c > 0) || !std::isfinite(c)) return out;
    d(j) = 1.0 / c;
  }
  const MatrixXd As = A * d.asDiagonal();
  const Eigen::ColPivHouseholderQR<MatrixXd> qr(As);
  const MatrixXd R = qr.matrixR().topLeftCorner(n, n).triangularView<Eigen::Upper>();
  // The pivoted diagonal decreases in magnitude; its ratio estimates the
  // conditioning of the unit-norm columns (well above round-off).
  const double r0 = std::abs(R(0, 0)), rn = std::abs(R(n - 1, n - 1));
  if (!(rn > 1e-9 * r0)) return out;
  const MatrixXd Rinv = R.triangularView<Eigen::Upper>().solve(MatrixXd::Identity(n, n));
  const auto& P = qr.colsPermutation();
  const MatrixXd cov_y = P * (Rinv * Rinv.transpose()) * P.transpose();
  out.x = d.asDiagonal() * qr.solve(b);
  out.cov = d.asDiagonal() * cov_y * d.asDiagonal();
  out.rss = (A * out.x - b).squaredNorm();
  out.sigma2 = out.rss / static_cast<double>(m - n);
  out.ok = out.x.allFinite() && out.cov.allFinite() && std::isfinite(out.rss);
  return out;
}

// The keyframe data the linear system needs.
struct Keyframe {
  int64_t t_ns;
  Vector3d p_v_c;   // vision units
  Matrix3d R_v_i;   // from VO
};

// How gravity enters the linear system.
enum class GravityMode { Free, Tangent, Fixed };

// The constraints of pair k (k -> k+1) multiplied by lambda, so that the
// unknowns are y = [u_k = lambda v_k (3n), gamma = lambda g_v, lambda] and
// the VO positions appear only on the right-hand side (with s = 1 / lambda
// as the unknown they would multiply it, and their noise would bias s
// towards zero: errors in variables). 6 rows per pair, in vision units:
//   position:        u_k dt + gamma dt^2/2 + lambda c_k = p_k+1 - p_k,
//                    c_k = R_k alpha_k + (R_k+1 - R_k) p_ic
//   velocity (x dt): (u_k+1 - u_k - gamma dt - lambda R_k beta_k) dt = 0.
// Gravity columns: Free, gamma (3); Tangent, gamma = lambda g0 + B mu (mu,
// 2, lambda's column takes the g0 terms); Fixed, gamma = lambda g0.
void build_system(const std::vector<Keyframe>& kf, const std::vector<ImuPreintegration>& pre, const Vector3d& p_i_c,
                  GravityMode mode, const Vector3d& g0, const Eigen::Matrix<double, 3, 2>& B, MatrixXd* A,
                  VectorXd* b) {
  const int n = static_cast<int>(kf.size());
  const int ng = mode == GravityMode::Free ? 3 : (mode == GravityMode::Tangent ? 2 : 0);
  const int cg = 3 * n, cl = 3 * n + ng;
  A->setZero(6 * (n - 1), 3 * n + ng + 1);
  b->setZero(6 * (n - 1));
  for (int k = 0; k + 1 < n; ++k) {
    const double dt = pre[k].dt;
    const Matrix3d& Rk = kf[k].R_v_i;
    const int rp = 6 * k, rv = 6 * k + 3;
    const Matrix3d Gp = Matrix3d::Identity() * (0.5 * dt * dt), Gv = -Matrix3d::Identity() * (dt * dt);
    A->block<3, 3>(rp, 3 * k) = Matrix3d::Identity() * dt;
    A->block<3, 1>(rp, cl) = Rk * pre[k].alpha + (kf[k + 1].R_v_i - Rk) * p_i_c;
    b->segment<3>(rp) = kf[k + 1].p_v_c - kf[k].p_v_c;
    A->block<3, 3>(rv, 3 * (k + 1)) = Matrix3d::Identity() * dt;
    A->block<3, 3>(rv, 3 * k) = -Matrix3d::Identity() * dt;
    A->block<3, 1>(rv, cl) = -Rk * pre[k].beta * dt;
    switch (mode) {
      case GravityMode::Free:
        A->block<3, 3>(rp, cg) = Gp;
        A->block<3, 3>(rv, cg) = Gv;
        break;
      case GravityMode::Tangent:
        A->block<3, 2>(rp, cg) = Gp * B;
        A->block<3, 2>(rv, cg) = Gv * B;
        A->block<3, 1>(rp, cl) += Gp * g0;
        A->block<3, 1>(rv, cl) += Gv * g0;
        break;
      case GravityMode::Fixed:
        A->block<3, 1>(rp, cl) += Gp * g0;
        A->block<3, 1>(rv, cl) += Gv * g0;
        break;
    }
  }
}

// An orthonormal basis of the plane orthogonal to g.
Eigen::Matrix<double, 3, 2> tangent_basis(const Vector3d& g) {
  const Vector3d u = g.normalized();
  const Vector3d a = std::abs(u.x()) < 0.9 ? Vector3d::UnitX() : Vector3d::UnitY();
  const Vector3d e1 = (a - a.dot(u) * u).normalized();
  Eigen::Matrix<double, 3, 2> B;
  B.col(0) = e1;
  B.col(1) = u.cross(e1);
  return B;
}

// Keyframe selection: the first pose, then the first pose at least `interval`
// after the previous keyframe (1e-3 relative slack for rounded stamps); the
// last pose always ends the list (appended if at least interval / 2 after
// the last keyframe, else replacing it).
std::vector<size_t> select_keyframes(const std::vector<VisualPose>& p, double interval) {
  std::vector<size_t> idx;
  if (p.empty()) return idx;
  idx.push_back(0);
  for (size_t j = 1; j < p.size(); ++j)
    if (seconds(p[j].t_ns - p[idx.back()].t_ns) >= interval * (1.0 - 1e-3)) idx.push_back(j);
  const size_t last = p.size() - 1;
  if (idx.back() != last) {
    if (idx.size() == 1 || seconds(p[last].t_ns - p[idx.back()].t_ns) >= 0.5 * interval)
      idx.push_back(last);
    else
      idx.back() = last;
  }
  return idx;
}


// The IMU rotations of the window's poses fitted to VO: with dR_0j the gyro
// preintegrated from pose 0 to pose j,
//   Log(dR_0j(b)^T R_0^T R_j) ~= J_0j delta_b + dR_0j^T psi + n_j,
// delta_b the bias correction and psi the correction of pose 0's rotation
// (R_0 true = R_0 Exp(psi)): an intercept-and-slope fit, so that iid VO
// rotation noise is averaged over all poses instead of telescoping to the
// two ends of the window as with consecutive pairs alone.
struct RotationFit {
  bool imu_ok = false;
  bool ok = false;
  Vector3d b_g = Vector3d::Zero();
  std::vector<Matrix3d> R;   // fitted R_v_i per pose of the window
  std::vector<Matrix3d> dR;  // gyro rotation from pose 0, per pose
  std::vector<Matrix3d> J;   // its bias Jacobian
  // Covariance of the fit's error u = [e_b; e_psi] (e_b zero if the bias
  // is not estimated), from the residual variance: the fitted rotation of
  // pose j errs by dR_0j^T e_psi + J_0j e_b (on the right).
  Eigen::Matrix<double, 6, 6> cov_u = Eigen::Matrix<double, 6, 6>::Zero();
  double rms = 0;            // rad, RMS of |residual|
};

RotationFit fit_rotations(const std::vector<int64_t>& t, const std::vector<Matrix3d>& R_vo,
                          const std::vector<ImuSample>& imu, const ViAlignOptions& o) {
  RotationFit out;
  const size_t m = t.size();
  std::vector<Matrix3d> dR(m), J(m);
  auto chain = [&](const Vector3d& b_g) {
    dR[0] = Matrix3d::Identity();
    J[0] = Matrix3d::Zero();
    for (size_t j = 1; j < m; ++j) {
      const ImuPreintegration p = preintegrate_imu(imu, t[j - 1], t[j], b_g, o.b_a, o.max_imu_gap_s);
      if (!p.ok) return false;
      const Matrix3d step = p.dR.toRotationMatrix();
      dR[j] = dR[j - 1] * step;
      J[j] = step.transpose() * J[j - 1] + p.J_R_bg;
    }
    return true;
  };
  // One linearised solve of u = [delta_b; psi] (delta_b = 0 if !with_bias);
  // returns the sum of squared residuals (< 0 on failure) and (H^T H)^-1.
  auto solve = [&](bool with_bias, Vector3d* delta_b, Vector3d* psi, MatrixXd* Hinv) {
    const int nu = with_bias ? 6 : 3;
    MatrixXd H = MatrixXd::Zero(nu, nu);
    VectorXd g = VectorXd::Zero(nu);
    std::vector<Vector3d> e(m);
    std::vector<Eigen::Matrix<double, 3, 6>> rows(m);
    for (size_t j = 0; j < m; ++j) {
      e[j] = log_so3(Quaterniond(dR[j].transpose() * R_vo[0].transpose() * R_vo[j]));
      rows[j] << J[j], dR[j].transpose();
      const MatrixXd aj = with_bias ? MatrixXd(rows[j]) : MatrixXd(rows[j].rightCols<3>());
      H += aj.transpose() * aj;
      g += aj.transpose() * e[j];
    }
    const Eigen::LDLT<MatrixXd> ldlt(H);
    const VectorXd x = ldlt.solve(g);
    if (ldlt.info() != Eigen::Success || !x.allFinite()) return -1.0;
    *Hinv = ldlt.solve(MatrixXd::Identity(nu, nu));
    *delta_b = with_bias ? Vector3d(x.head<3>()) : Vector3d::Zero();
    *psi = x.tail<3>();
    Eigen::Matrix<double, 6, 1> u;
    u << *delta_b, *psi;
    double ss = 0;
    for (size_t j = 0; j < m; ++j) ss += (e[j] - rows[j] * u).squaredNorm();
    return ss;
  };
  Vector3d b_g = o.b_g, delta_b, psi;
  MatrixXd Hinv;
  if (o.estimate_gyro_bias) {
    for (int it = 0; it < o.gyro_bias_iterations; ++it) {
      if (!chain(b_g)) return out;
      if (solve(true, &delta_b, &psi, &Hinv) < 0) {
        out.imu_ok = true;
        return out;
      }
      b_g += delta_b;
    }
  }
  if (!chain(b_g)) return out;
  out.imu_ok = true;
  // psi at the final bias; the covariance with the bias if it was estimated.
  const double ss = solve(false, &delta_b, &psi, &Hinv);
  if (!(ss >= 0) || !b_g.allFinite()) return out;
  const int nu = o.estimate_gyro_bias ? 6 : 3;
  const double dof = static_cast<double>(3 * m) - nu;
  const double var = dof > 0 ? ss / dof : 0.0;
  if (o.estimate_gyro_bias) {
    Vector3d db, dp;
    if (solve(true, &db, &dp, &Hinv) < 0) return out;
    out.cov_u = var * Hinv;
  } else {
    out.cov_u.bottomRightCorner<3, 3>() = var * Hinv;
  }
  const Matrix3d R0 = R_vo[0] * exp_so3(psi).toRotationMatrix();
  out.R.resize(m);
  for (size_t j = 0; j < m; ++j) out.R[j] = R0 * dR[j];
  out.dR = dR;
  out.J = J;
  out.b_g = b_g;
  out.rms = std::sqrt(ss / static_cast<double>(m));
  out.ok = out.cov_u.allFinite();
  return out;
}

// Covariance of the rows of build_system (its residual A y - b at the
// truth), divided by lambda^2 (every term scales with it, so the weighting
// needs no scale), from: independent per-pose VO position errors (sigma_p metres);
// the error u of the rotation fit, common to all rows (through the fitted
// rotations, E_k u = dR_0k^T e_psi + J_0k e_b, and through alpha, beta's
// bias Jacobians); independent per-keyframe rotation errors (sigma_r rad,
// the integrated gyro noise); and white accelerometer noise (density
// sigma_a): Cov(alpha, beta) = sigma_a^2 [dt^3/3, dt^2/2; dt^2/2, dt].
MatrixXd row_covariance(const std::vector<Keyframe>& kf, const std::vector<ImuPreintegration>& pre,
                        const std::vector<Eigen::Matrix<double, 3, 6>>& E, const Eigen::Matrix<double, 6, 6>& cov_u,
                        const Vector3d& p_i_c, double sigma_p, double sigma_r, double sigma_a) {
  const int n = static_cast<int>(kf.size()), m = 6 * (n - 1);
  MatrixXd S = MatrixXd::Zero(m, m);
  const Matrix3d I = Matrix3d::Identity();
  const double vp = sigma_p * sigma_p, vr = sigma_r * sigma_r, va = sigma_a * sigma_a;
  // d rows / d (right rotation error of keyframe j): R_j (p_ic - alpha_j) and
  // R_j beta_j dt in pair j, -R_j p_ic in pair j-1.
  auto rotation_block = [&](int j, MatrixXd* G) {
    G->setZero(m, 3);
    const Matrix3d& R = kf[j].R_v_i;
    if (j + 1 < n) {
      G->block<3, 3>(6 * j, 0) = -R * skew(p_i_c - pre[j].alpha);
      G->block<3, 3>(6 * j + 3, 0) = -R * skew(pre[j].beta) * pre[j].dt;
    }
    if (j >= 1) G->block<3, 3>(6 * (j - 1), 0) = R * skew(p_i_c);
  };
  MatrixXd Gu = MatrixXd::Zero(m, 6), G;
  for (int j = 0; j < n; ++j) {
    // Pose j's position: -s p_j in pair j-1, +s p_j in pair j.
    if (j >= 1) S.block<3, 3>(6 * (j - 1), 6 * (j - 1)) += vp * I;
    if (j + 1 < n) S.block<3, 3>(6 * j, 6 * j) += vp * I;
    if (j >= 1 && j + 1 < n) {
      S.block<3, 3>(6 * (j - 1), 6 * j) -= vp * I;
      S.block<3, 3>(6 * j, 6 * (j - 1)) -= vp * I;
    }
    rotation_block(j, &G);
    if (vr > 0) S.noalias() += vr * G * G.transpose();
    Gu.noalias() += G * E[j];
    if (j + 1 < n) {
      // -R_j alpha_j and R_j beta_j dt through the bias error (first 3 of u).
      Gu.block<3, 3>(6 * j, 0) -= kf[j].R_v_i * pre[j].J_alpha_bg;
      Gu.block<3, 3>(6 * j + 3, 0) += kf[j].R_v_i * pre[j].J_beta_bg * pre[j].dt;
    }
  }
  S.noalias() += Gu * cov_u * Gu.transpose();
  for (int k = 0; k + 1 < n; ++k) {
    const double dt = pre[k].dt, d3 = dt * dt * dt;
    S.block<3, 3>(6 * k, 6 * k) += va * d3 / 3.0 * I;
    S.block<3, 3>(6 * k, 6 * k + 3) -= va * d3 / 2.0 * I;
    S.block<3, 3>(6 * k + 3, 6 * k) -= va * d3 / 2.0 * I;
    S.block<3, 3>(6 * k + 3, 6 * k + 3) += va * d3 * I;
  }
  return S;
}
}  // namespace

void ViAlignOptions::validate() const {
  require(q_i_c.coeffs().allFinite() && q_i_c.coeffs().norm() > 1e-12, "q_i_c");
  require(p_i_c.allFinite(), "p_i_c");
  require(gravity_w.allFinite() && gravity_w.norm() > 0, "gravity_w");
  require(std::isfinite(keyframe_interval_s) && keyframe_interval_s >= 0, "keyframe_interval_s");
  require(std::isfinite(min_duration_s) && min_duration_s >= 0, "min_duration_s");
  require(min_keyframes >= 4, "min_keyframes");
  require(b_g.allFinite(), "b_g");
  require(b_a.allFinite(), "b_a");
  require(std::isfinite(max_scale_rel_sigma) && max_scale_rel_sigma > 0, "max_scale_rel_sigma");
  require(gravity_refinements >= 0, "gravity_refinements");
  require(gyro_bias_iterations >= 1, "gyro_bias_iterations");
  require(std::isfinite(max_imu_gap_s) && max_imu_gap_s > 0, "max_imu_gap_s");
  imu.validate();
  require(std::isfinite(vo_sigma_p_m) && vo_sigma_p_m >= 0, "vo_sigma_p_m");
}

const char* to_string(ViAlignStatus s) {
  switch (s) {
    case ViAlignStatus::Ok: return "ok";
    case ViAlignStatus::TooFewPoses: return "too few poses";
    case ViAlignStatus::TooShort: return "too short";
    case ViAlignStatus::NoImu: return "no imu";
    case ViAlignStatus::NonFinite: return "non-finite";
    case ViAlignStatus::NotObservable: return "not observable";
    case ViAlignStatus::BadScale: return "bad scale";
  }
  return "unknown";
}

ImuPreintegration preintegrate_imu(const std::vector<ImuSample>& samples, int64_t ta_ns, int64_t tb_ns,
                                   const Vector3d& b_g, const Vector3d& b_a, double max_gap_s) {
  ImuPreintegration out;
  if (tb_ns <= ta_ns || samples.size() < 2 || samples.front().t_ns > ta_ns || samples.back().t_ns < tb_ns)
    return out;
  const auto later = [](int64_t t, const ImuSample& s) { return t < s.t_ns; };
  // j0: the last sample at or before ta (exists, by the bracket test).
  size_t j = static_cast<size_t>(std::upper_bound(samples.begin(), samples.end(), ta_ns, later) - samples.begin()) - 1;
  if (j + 1 >= samples.size()) return out;  // ta is the last sample: tb > ta is not covered
  ImuSample prev = interpolate(samples[j], samples[j + 1], ta_ns);
  Matrix3d R = Matrix3d::Identity();
  Vector3d alpha = Vector3d::Zero(), beta = Vector3d::Zero();
  Matrix3d J = Matrix3d::Zero(), Ja = Matrix3d::Zero(), Jb = Matrix3d::Zero();
  for (;;) {
    const ImuSample& a = samples[j];
    const ImuSample& c = samples[j + 1];
    if (!(c.t_ns > a.t_ns) || seconds(c.t_ns - a.t_ns) > max_gap_s) return out;
    const bool end = c.t_ns >= tb_ns;
    const ImuSample next = end ? interpolate(a, c, tb_ns) : c;
    const double dt = seconds(next.t_ns - prev.t_ns);
    if (dt > 0) {
      const Vector3d w = 0.5 * (prev.gyro + next.gyro) - b_g;
      const Vector3d f = 0.5 * (prev.acc + next.acc) - b_a;
      const Vector3d phi = w * dt;
      const Vector3d g2f = second_integral(phi) * f, jlf = left_jacobian(phi) * f;
      // Bias Jacobians: through R (right perturbation J) and, to first order
      // in phi, through G2(phi) ~= I/2 + [phi]x/6 and Jl(phi) ~= I + [phi]x/2.
      const Matrix3d fx = skew(f);
      Ja += Jb * dt - R * skew(g2f) * J * (dt * dt) + R * fx * (dt * dt * dt / 6.0);
      Jb += -R * skew(jlf) * J * dt + R * fx * (dt * dt / 2.0);
      alpha += beta * dt + R * g2f * (dt * dt);
      beta += R * jlf * dt;
      const Matrix3d dR = exp_so3(phi).toRotationMatrix();
      J = dR.transpose() * J - right_jacobian(phi) * dt;
      R = R * dR;
    }
    prev = next;
    if (end) break;
    ++j;
  }
  out.dt = seconds(tb_ns - ta_ns);
  out.dR = Quaterniond(R).normalized();
  out.alpha = alpha;
  out.beta = beta;
  out.J_R_bg = J;
  out.J_alpha_bg = Ja;
  out.J_beta_bg = Jb;
  out.ok = R.allFinite() && alpha.allFinite() && beta.allFinite() && J.allFinite() && Ja.allFinite() && Jb.allFinite();
  return out;
}

ViAlignment align_visual_inertial(const std::vector<VisualPose>& poses_in, const std::vector<ImuSample>& imu_in,
                                  const ViAlignOptions& o) {
  o.validate();
  ViAlignment out;
  out.b_g = o.b_g;

  for (const VisualPose& p : poses_in)
    if (!finite_pose(p)) {
      out.status = ViAlignStatus::NonFinite;
      return out;
    }
  for (const ImuSample& s : imu_in)
    if (!s.acc.allFinite() || !s.gyro.allFinite()) {
      out.status = ViAlignStatus::NonFinite;
      return out;
    }

  // Time order, one entry per stamp.
  std::vector<VisualPose> poses = poses_in;
  std::stable_sort(poses.begin(), poses.end(), [](const VisualPose& a, const VisualPose& b) { return a.t_ns < b.t_ns; });
  poses.erase(std::unique(poses.begin(), poses.end(),
                          [](const VisualPose& a, const VisualPose& b) { return a.t_ns == b.t_ns; }),
              poses.end());
  std::vector<ImuSample> imu = imu_in;
  std::stable_sort(imu.begin(), imu.end(), [](const ImuSample& a, const ImuSample& b) { return a.t_ns < b.t_ns; });
  imu.erase(std::unique(imu.begin(), imu.end(), [](const ImuSample& a, const ImuSample& b) { return a.t_ns == b.t_ns; }),
            imu.end());

  // (1) Keyframes.
  const std::vector<size_t> sel = select_keyframes(poses, o.keyframe_interval_s);
  if (static_cast<int>(sel.size()) < o.min_keyframes) {
    out.status = ViAlignStatus::TooFewPoses;
    return out;
  }
  for (size_t j : sel) out.t_ns.push_back(poses[j].t_ns);
  if (seconds(out.t_ns.back() - out.t_ns.front()) < o.min_duration_s) {
    out.status = ViAlignStatus::TooShort;
    return out;
  }
  const int n = static_cast<int>(sel.size());
  const Quaterniond q_i_c = o.q_i_c.normalized();
  const Matrix3d R_c_i = q_i_c.toRotationMatrix().transpose();

  // (2) Gyroscope bias and the IMU rotations, fitted to every pose of the window.
  std::vector<int64_t> t_all;
  std::vector<Matrix3d> R_vo;
  for (size_t j = sel.front(); j <= sel.back(); ++j) {
    t_all.push_back(poses[j].t_ns);
    R_vo.push_back(poses[j].q_v_c.normalized().toRotationMatrix() * R_c_i);
  }
  const RotationFit rot = fit_rotations(t_all, R_vo, imu, o);
  if (!rot.imu_ok) {
    out.status = ViAlignStatus::NoImu;
    return out;
  }
  if (!rot.ok) {
    out.status = ViAlignStatus::NotObservable;
    return out;
  }
  const Vector3d b_g = rot.b_g;
  out.b_g = b_g;
  out.rotation_rms = rot.rms;

  std::vector<Keyframe> kf;
  std::vector<Eigen::Matrix<double, 3, 6>> E;
  kf.reserve(sel.size());
  for (size_t j : sel) {
    const size_t w = j - sel.front();
    kf.push_back({poses[j].t_ns, poses[j].p_v_c, rot.R[w]});
    Eigen::Matrix<double, 3, 6> e;
    e << rot.J[w], rot.dR[w].transpose();
    E.push_back(e);
  }

  // (3) Acceleration preintegrated between keyframes with the final bias.
  std::vector<ImuPreintegration> pre(static_cast<size_t>(n - 1));
  for (int k = 0; k + 1 < n; ++k) {
    pre[k] = preintegrate_imu(imu, kf[k].t_ns, kf[k + 1].t_ns, b_g, o.b_a, o.max_imu_gap_s);
    if (!pre[k].ok) {
      out.status = ViAlignStatus::NoImu;
      return out;
    }
  }

  // Whitening of the rows; the fitted rotations also carry the gyro noise
  // integrated over about a third of the window (independent per keyframe).
  const double window_s = seconds(out.t_ns.back() - out.t_ns.front());
  const double sigma_rot = o.imu.gyro_noise_density * std::sqrt(window_s / 3.0);
  const Eigen::LLT<MatrixXd> llt(
      row_covariance(kf, pre, E, rot.cov_u, o.p_i_c, o.vo_sigma_p_m, sigma_rot, o.imu.acc_noise_density));
  if (llt.info() != Eigen::Success) {
    out.status = ViAlignStatus::NotObservable;
    return out;
  }
  const auto whiten = [&llt](const MatrixXd& A, const VectorXd& b, MatrixXd* Aw, VectorXd* bw) {
    *Aw = llt.matrixL().solve(A);
    *bw = llt.matrixL().solve(b);
  };

  // (4) Unconstrained solve for [lambda v_k, lambda g_v, lambda].
  MatrixXd A, Aw;
  VectorXd b, bw;
  Eigen::Matrix<double, 3, 2> B = Eigen::Matrix<double, 3, 2>::Zero();
  build_system(kf, pre, o.p_i_c, GravityMode::Free, Vector3d::Zero(), B, &A, &b);
  whiten(A, b, &Aw, &bw);
  LsSolution ls = solve_ls(Aw, bw);
  if (!ls.ok) {
    out.status = ViAlignStatus::NotObservable;
    return out;
  }
  const double g_norm = o.gravity_w.norm();
  // The scale's (and tilt's, velocity's) sigma from the last system that
  // estimated gravity, so that it includes the gravity uncertainty; first
  // order in the ratios u / lambda, gamma / lambda.
  const auto take_sigmas = [&](const LsSolution& sol, int ng) {
    const int cl = 3 * n + ng;
    const double lam = sol.x(cl);
    const MatrixXd C = sol.cov * sol.sigma2;
    out.lambda = lam;
    out.lambda_rel_sigma = std::abs(lam) > 0 ? std::sqrt(std::max(C(cl, cl), 0.0)) / std::abs(lam)
                                             : std::numeric_limits<double>::infinity();
    if (!(std::abs(lam) > 0)) return;
    // d(y_i / lambda) = (dy_i - (y_i / lambda) dlambda) / lambda.
    auto ratio_cov = [&](int c0, int dim) {
      MatrixXd Jr = MatrixXd::Zero(dim, C.cols());
      Jr.block(0, c0, dim, dim).setIdentity();
      Jr.col(cl) = -sol.x.segment(c0, dim) / lam;
      return MatrixXd(Jr * C * Jr.transpose() / (lam * lam));
    };
    // Tangent: mu / lambda is the gravity correction along B; Free:
    // gamma / lambda = g, projected on its tangent plane.
    MatrixXd Cg = ratio_cov(3 * n, ng);
    if (ng == 3) {
      const Eigen::Matrix<double, 3, 2> Bt = tangent_basis(sol.x.segment<3>(3 * n));
      Cg = Bt.transpose() * Cg * Bt;
    }
    const Eigen::SelfAdjointEigenSolver<MatrixXd> es(Cg, Eigen::EigenvaluesOnly);
    out.tilt_sigma = std::sqrt(std::max(es.eigenvalues().maxCoeff(), 0.0)) / g_norm;
    out.v_sigma = std::sqrt(std::max(ratio_cov(3 * (n - 1), 3).trace() / 3.0, 0.0));
  };
  take_sigmas(ls, 3);
  if (!(std::abs(ls.x(3 * n + 3)) > 0)) {
    out.status = ViAlignStatus::NotObservable;
    return out;
  }
  Vector3d g = ls.x.segment<3>(3 * n) / ls.x(3 * n + 3);
  out.g_free_norm = g.norm();
  out.g_v = g;
  if (!(out.g_free_norm > 1e-6 * g_norm) || !g.allFinite()) {
    out.status = ViAlignStatus::NotObservable;
    return out;
  }

  // (5) |g_v| = |gravity_w|: g = g0 + B delta on the tangent of the sphere
  // (delta = mu / lambda), retracted.
  g = g.normalized() * g_norm;
  for (int it = 0; it < o.gravity_refinements; ++it) {
    B = tangent_basis(g);
    build_system(kf, pre, o.p_i_c, GravityMode::Tangent, g, B, &A, &b);
    whiten(A, b, &Aw, &bw);
    ls = solve_ls(Aw, bw);
    if (!ls.ok || !(std::abs(ls.x(3 * n + 2)) > 0)) {
      out.status = ViAlignStatus::NotObservable;
      return out;
    }
    take_sigmas(ls, 2);
    const Vector3d g_new = (g + B * ls.x.segment<2>(3 * n) / ls.x(3 * n + 2)).normalized() * g_norm;
    if (!g_new.allFinite()) {
      out.status = ViAlignStatus::NotObservable;
      return out;
    }
    g = g_new;
    out.iterations = it + 1;
  }
  out.g_v = g;
  // Velocities and scale consistent with the final gravity.
  build_system(kf, pre, o.p_i_c, GravityMode::Fixed, g, B, &A, &b);
  whiten(A, b, &Aw, &bw);
  ls = solve_ls(Aw, bw);
  if (!ls.ok) {
    out.status = ViAlignStatus::NotObservable;
    return out;
  }
  const double lambda = ls.x(3 * n);
  out.lambda = lambda;
  // Vision units -> metres.
  out.residual_rms = std::sqrt((A * ls.x - b).squaredNorm() / static_cast<double>(A.rows())) / std::abs(lambda);

  // (6) Observability and sign of the scale.
  if (!(out.lambda_rel_sigma <= o.max_scale_rel_sigma) || !std::isfinite(lambda)) {
    out.status = ViAlignStatus::NotObservable;
    if (!std::isfinite(out.lambda)) out.lambda = 0;
    if (!std::isfinite(out.residual_rms)) out.residual_rms = 0;
    return out;
  }
  if (!(lambda > 0)) {
    out.status = ViAlignStatus::BadScale;
    return out;
  }
  const double s = 1.0 / lambda;

  const Quaterniond q_w_v = Quaterniond::FromTwoVectors(g, o.gravity_w).normalized();
  const Matrix3d R_w_v = q_w_v.toRotationMatrix();
  out.q_w_v = q_w_v;
  out.v_w_i.reserve(kf.size());
  for (int k = 0; k < n; ++k) out.v_w_i.push_back(R_w_v * ls.x.segment<3>(3 * k) * s);

  // The state from the last VO pose itself (so that it reproduces it exactly).
  const VisualPose& last = poses[sel.back()];
  NominalState& x = out.state;
  x.t_ns = last.t_ns;
  x.p_w_v = Vector3d::Zero();
  x.q_w_v = q_w_v;
  x.lambda = out.lambda;
  x.q_i_c = q_i_c;
  x.q_w_i = (q_w_v * last.q_v_c.normalized() * q_i_c.conjugate()).normalized();
  x.p_w_i = R_w_v * (s * last.p_v_c - R_vo.back() * o.p_i_c);
  x.v_w_i = out.v_w_i.back();
  x.b_g = b_g;
  x.b_a = o.b_a;
  x.p_i_c = o.p_i_c;
  out.status = ViAlignStatus::Ok;
  return out;
}

}  // namespace fusion
