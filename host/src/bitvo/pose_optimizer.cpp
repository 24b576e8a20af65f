// Pose tracking and pose covariance of BIT-VO (bitvo/pose_optimizer.hpp).
//
// Conventions: bitvo/types.hpp and the header. Quaternion arrays are (x, y, z, w)
// as Eigen stores them; Jacobian arrays are row-major as Ceres wants them.
// The solve runs on whitened residuals r / sigma with a Huber loss on their norm,
// all points in one Ceres cost (PoseBatchCost); the covariance is the inverse
// Gauss-Newton Hessian (J^T J)^-1 of the inliers, all with weight one (the
// Huber loss only guards the solve; the Monte Carlo test shows it is consistent).
#include "bitvo/pose_optimizer.hpp"

#include <ceres/autodiff_cost_function.h>
#include <ceres/cost_function.h>
#include <ceres/manifold.h>
#include <ceres/problem.h>
#include <ceres/solver.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <deque>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>

namespace bitvo {

namespace {

Eigen::Matrix3d skew(const Eigen::Vector3d& a) {
  Eigen::Matrix3d m;
  m << 0, -a.z(), a.y(), a.z(), 0, -a.x(), -a.y(), a.x(), 0;
  return m;
}

bool finite_se3(const SE3& T) { return T.q.coeffs().allFinite() && T.p.allFinite(); }

void require(bool ok, const char* field, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("PoseOptions: ") + field + " " + what);
}

}  // namespace

void PoseOptions::validate() const {
  require(std::isfinite(fx) && fx > 0, "fx", "must be > 0 (px)");
  require(std::isfinite(fy) && fy > 0, "fy", "must be > 0 (px)");
  require(std::isfinite(pixel_sigma_px) && pixel_sigma_px > 0, "pixel_sigma_px", "must be > 0 (px)");
  require(std::isfinite(huber_px) && huber_px > 0, "huber_px", "must be > 0 (px)");
  require(max_iterations >= 1, "max_iterations", "must be >= 1");
  require(refine_passes >= 0, "refine_passes", "must be >= 0");
  require(std::isfinite(outlier_chi2) && outlier_chi2 > 0, "outlier_chi2", "must be > 0");
  require(min_inliers >= 3, "min_inliers", "must be >= 3");
  require(std::isfinite(min_depth) && min_depth >= 0, "min_depth", "must be >= 0");
  require(std::isfinite(function_tolerance) && function_tolerance > 0, "function_tolerance", "must be > 0");
  require(std::isfinite(parameter_tolerance) && parameter_tolerance > 0, "parameter_tolerance", "must be > 0");
}

namespace {

// What one evaluation shares across points: R(q)^T as the quaternion
// polynomial I - 2w[v]x + 2[v]x^2 (equal to R^T on unit q, and what the
// ambient Jacobian differentiates).
struct PoseTerms {
  Eigen::Vector3d v, p;
  double w;
  Eigen::Matrix3d Rt;
  PoseTerms(const double* q, const double* p_v_c) : v(q[0], q[1], q[2]), p(p_v_c[0], p_v_c[1], p_v_c[2]), w(q[3]) {
    const Eigen::Matrix3d S = skew(v);
    Rt = Eigen::Matrix3d::Identity() - 2.0 * w * S + 2.0 * S * S;
  }
};

bool project_point(const PoseTerms& T, const double* p_v, const Eigen::Vector2d& xn, double fx_w, double fy_w,
                   double min_depth, double* r, double* J_q, double* J_p, double* J_point) {
  const Eigen::Vector3d d = Eigen::Map<const Eigen::Vector3d>(p_v) - T.p;
  const Eigen::Vector3d X = T.Rt * d;
  if (!(X.z() > min_depth) || !X.allFinite()) return false;  // also rejects NaN
  const double iz = 1.0 / X.z();
  const double xz = X.x() * iz, yz = X.y() * iz;
  r[0] = fx_w * (xz - xn.x());
  r[1] = fy_w * (yz - xn.y());
  if (!J_q && !J_p && !J_point) return true;

  Eigen::Matrix<double, 2, 3> dr_dX;
  dr_dX << fx_w * iz, 0.0, -fx_w * xz * iz, 0.0, fy_w * iz, -fy_w * yz * iz;
  if (J_q) {
    // X = d - 2w (v x d) + 2 v x (v x d): d/dv = 2w[d]x + 2 v d^T + 2 (v.d) I - 4 d v^T, d/dw = -2 v x d.
    Eigen::Matrix<double, 3, 4> dX_dq;
    dX_dq.leftCols<3>() = 2.0 * T.w * skew(d) + 2.0 * T.v * d.transpose() - 4.0 * d * T.v.transpose();
    dX_dq.diagonal().array() += 2.0 * T.v.dot(d);
    dX_dq.col(3) = -2.0 * T.v.cross(d);
    Eigen::Map<Eigen::Matrix<double, 2, 4, Eigen::RowMajor>> Jq(J_q);
    Jq.noalias() = dr_dX * dX_dq;
  }
  if (J_p || J_point) {
    const Eigen::Matrix<double, 2, 3> Jd = dr_dX * T.Rt;
    if (J_p) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> Jp(J_p);
      Jp = -Jd;
    }
    if (J_point) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> Jx(J_point);
      Jx = Jd;
    }
  }
  return true;
}

// The chi2 |r/sigma|^2 of one point; false if behind.
bool point_chi2(const PoseTerms& T, const Eigen::Vector3d& p_v, const Eigen::Vector2d& xn, double fx_w, double fy_w,
                double min_depth, double* chi2) {
  double r[2];
  if (!project_point(T, p_v.data(), xn, fx_w, fy_w, min_depth, r, nullptr, nullptr, nullptr)) return false;
  *chi2 = r[0] * r[0] + r[1] * r[1];
  return std::isfinite(*chi2);
}

}  // namespace

bool whitened_reprojection(const double* q, const double* p_v_c, const double* p_v, const Eigen::Vector2d& xn,
                           double fx_w, double fy_w, double min_depth, double* r, double* J_q, double* J_p,
                           double* J_point) {
  return project_point(PoseTerms(q, p_v_c), p_v, xn, fx_w, fy_w, min_depth, r, J_q, J_p, J_point);
}

bool reprojection_residual_rt(const Eigen::Matrix3d& Rt, const Eigen::Vector3d& p_v_c, const Eigen::Vector3d& p_v,
                              const Eigen::Vector2d& xn, double fx, double fy, double min_depth, Eigen::Vector2d* r,
                              Eigen::Matrix<double, 2, 6>* J_pose, Eigen::Matrix<double, 2, 3>* J_point) {
  if (!p_v.allFinite() || !xn.allFinite()) return false;
  const Eigen::Vector3d X = Rt * (p_v - p_v_c);
  if (!(X.z() > min_depth)) return false;
  const double iz = 1.0 / X.z();
  const double xz = X.x() * iz, yz = X.y() * iz;
  const Eigen::Vector2d res(fx * (xz - xn.x()), fy * (yz - xn.y()));
  if (!res.allFinite()) return false;
  if (r) *r = res;
  Eigen::Matrix<double, 2, 3> dr_dX;
  dr_dX << fx * iz, 0.0, -fx * xz * iz, 0.0, fy * iz, -fy * yz * iz;
  if (J_pose) {
    // X = Exp(-dtheta) R^T (p_v - p): dX/dp = -R^T, dX/ddtheta = [X]x.
    J_pose->leftCols<3>() = -dr_dX * Rt;
    J_pose->rightCols<3>() = dr_dX * skew(X);
  }
  if (J_point) *J_point = dr_dX * Rt;
  return true;
}

bool reprojection_residual(const SE3& T_v_c, const Eigen::Vector3d& p_v, const Eigen::Vector2d& xn, double fx,
                           double fy, double min_depth, Eigen::Vector2d* r, Eigen::Matrix<double, 2, 6>* J_pose,
                           Eigen::Matrix<double, 2, 3>* J_point) {
  if (!finite_se3(T_v_c) || !std::isfinite(fx) || !std::isfinite(fy) || !(T_v_c.q.norm() > 0)) return false;
  const Eigen::Matrix3d Rt = T_v_c.q.normalized().toRotationMatrix().transpose();
  return reprojection_residual_rt(Rt, T_v_c.p, p_v, xn, fx, fy, min_depth, r, J_pose, J_point);
}

bool pose_covariance(const std::vector<Eigen::Vector3d>& p_v, const std::vector<Eigen::Vector2d>& xn,
                     const std::vector<uint8_t>& use, const SE3& T_v_c, double fx, double fy, double sigma_px,
                     double min_depth, Eigen::Matrix<double, 6, 6>* cov) {
  cov->setZero();
  if (p_v.size() != xn.size() || (!use.empty() && use.size() != p_v.size())) return false;
  if (!(sigma_px > 0) || !std::isfinite(sigma_px)) return false;
  if (!finite_se3(T_v_c) || !(T_v_c.q.norm() > 0) || !std::isfinite(fx) || !std::isfinite(fy)) return false;
  const Eigen::Matrix3d Rt = T_v_c.q.normalized().toRotationMatrix().transpose();
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  int n = 0;
  Eigen::Matrix<double, 2, 6> J;
  std::vector<double> depth;
  for (size_t i = 0; i < p_v.size(); ++i) {
    if (!use.empty() && !use[i]) continue;
    if (!reprojection_residual_rt(Rt, T_v_c.p, p_v[i], xn[i], fx, fy, min_depth, nullptr, &J, nullptr)) continue;
    H.noalias() += J.transpose() * J;
    depth.push_back((Rt * (p_v[i] - T_v_c.p)).z());
    ++n;
  }
  if (n < 3) return false;
  H /= sigma_px * sigma_px;
  if (!H.allFinite()) return false;
  // Translation in units of the median depth, so that the conditioning test
  // below does not depend on the map's arbitrary unit: H^-1 = D (D H D)^-1 D.
  std::nth_element(depth.begin(), depth.begin() + static_cast<std::ptrdiff_t>(depth.size() / 2), depth.end());
  Eigen::Matrix<double, 6, 1> d = Eigen::Matrix<double, 6, 1>::Ones();
  d.head<3>().setConstant(depth[depth.size() / 2]);
  const Eigen::Matrix<double, 6, 6> Hs = d.asDiagonal() * H * d.asDiagonal();
  // Eigen-decomposition rather than LLT: it also measures how close to singular
  // H is, and V diag(1/lambda) V^T is symmetric by construction.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> es(Hs);
  if (es.info() != Eigen::Success) return false;
  const Eigen::Matrix<double, 6, 1> lam = es.eigenvalues();  // ascending
  if (!(lam(0) > 0) || !(lam(0) > 1e-12 * lam(5))) return false;
  const Eigen::Matrix<double, 6, 6> Cs = es.eigenvectors() * lam.cwiseInverse().asDiagonal() * es.eigenvectors().transpose();
  const Eigen::Matrix<double, 6, 6> C = d.asDiagonal() * Cs * d.asDiagonal();
  if (!C.allFinite()) return false;
  *cov = 0.5 * (C + C.transpose());
  return true;
}

void right_quaternion_plus(const double* x, const double* delta, double* x_plus_delta) {
  const Eigen::Map<const Eigen::Quaterniond> q(x);
  const Eigen::Map<const Eigen::Vector3d> d(delta);
  Eigen::Map<Eigen::Quaterniond> out(x_plus_delta);
  out = (q * exp_so3(d)).normalized();
}

void right_quaternion_plus_jacobian(const double* x, double* jacobian) {
  // d(q * (1, d/2)) / dd: vector rows (w I + [v]x) / 2, scalar row -v^T / 2.
  const Eigen::Vector3d v(x[0], x[1], x[2]);
  const double w = x[3];
  Eigen::Map<Eigen::Matrix<double, 4, 3, Eigen::RowMajor>> J(jacobian);
  J.topRows<3>() = 0.5 * (w * Eigen::Matrix3d::Identity() + skew(v));
  J.row(3) = -0.5 * v.transpose();
}

void right_quaternion_minus(const double* y, const double* x, double* y_minus_x) {
  const Eigen::Map<const Eigen::Quaterniond> qy(y), qx(x);
  Eigen::Map<Eigen::Vector3d> out(y_minus_x);
  out = log_so3(qx.conjugate() * qy);
}

void right_quaternion_minus_jacobian(const double* x, double* jacobian) {
  // d(2 vec(x^-1 * y)) / dy at y = x: [2 (w I - [v]x) | -2 v]; the left inverse of PlusJacobian.
  const Eigen::Vector3d v(x[0], x[1], x[2]);
  const double w = x[3];
  Eigen::Map<Eigen::Matrix<double, 3, 4, Eigen::RowMajor>> J(jacobian);
  J.leftCols<3>() = 2.0 * (w * Eigen::Matrix3d::Identity() - skew(v));
  J.col(3) = -2.0 * v;
}

bool pose_batch_residuals(const double* q, const double* p_v_c, const std::vector<Eigen::Vector3d>& p_v,
                          const std::vector<Eigen::Vector2d>& xn, const std::vector<uint8_t>& active, double fx_w,
                          double fy_w, double huber_w, double min_depth, double* residuals, double* J_q, double* J_p) {
  if (xn.size() != p_v.size() || (!active.empty() && active.size() != p_v.size())) return false;
  const PoseTerms T(q, p_v_c);
  const double a = huber_w, a2 = huber_w * huber_w;
  double Jq[8], Jp[6];
  for (size_t i = 0; i < p_v.size(); ++i) {
    double* r = residuals + 3 * i;
    double* Jq_i = J_q ? J_q + 12 * i : nullptr;  // 3x4 rows of point i
    double* Jp_i = J_p ? J_p + 9 * i : nullptr;   // 3x3 rows
    if (Jq_i) std::fill(Jq_i, Jq_i + 12, 0.0);
    if (Jp_i) std::fill(Jp_i, Jp_i + 9, 0.0);
    r[0] = r[1] = r[2] = 0.0;
    if (!active.empty() && !active[i]) continue;
    if (!project_point(T, p_v[i].data(), xn[i], fx_w, fy_w, min_depth, r, Jq_i ? Jq : nullptr, Jp_i ? Jp : nullptr,
                       nullptr))
      return false;
    const double s = r[0] * r[0] + r[1] * r[1];
    double w = 1.0;  // sqrt(rho'(s))
    if (s > a2) {
      const double sq = std::sqrt(s);
      w = std::sqrt(a / sq);
      r[2] = std::sqrt(std::max(0.0, a * sq - a2));  // rho - rho' s, so the cost is exact
      r[0] *= w;
      r[1] *= w;
    }
    if (Jq_i) {
      for (int k = 0; k < 8; ++k) Jq_i[k] = w * Jq[k];
    }
    if (Jp_i) {
      for (int k = 0; k < 6; ++k) Jp_i[k] = w * Jp[k];
    }
  }
  return true;
}

namespace {

constexpr size_t kChunk = 64;  // points per tracking residual block

// Ceres glue; the maths is in the functions above.
class RightQuaternionManifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 4; }
  int TangentSize() const override { return 3; }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    right_quaternion_plus(x, delta, x_plus_delta);
    return true;
  }
  bool PlusJacobian(const double* x, double* jacobian) const override {
    right_quaternion_plus_jacobian(x, jacobian);
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    right_quaternion_minus(y, x, y_minus_x);
    return true;
  }
  bool MinusJacobian(const double* x, double* jacobian) const override {
    right_quaternion_minus_jacobian(x, jacobian);
    return true;
  }
};

class PoseBatchCost final : public ceres::CostFunction {
 public:
  PoseBatchCost(std::vector<Eigen::Vector3d> p_v, std::vector<Eigen::Vector2d> xn, double fx_w, double fy_w,
                double huber_w, double min_depth)
      : p_v_(std::move(p_v)), xn_(std::move(xn)), fx_w_(fx_w), fy_w_(fy_w), huber_w_(huber_w), min_depth_(min_depth) {
    set_num_residuals(static_cast<int>(3 * p_v_.size()));
    mutable_parameter_block_sizes()->assign({4, 3});
  }
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    return pose_batch_residuals(parameters[0], parameters[1], p_v_, xn_, active_, fx_w_, fy_w_, huber_w_, min_depth_,
                                residuals, jacobians ? jacobians[0] : nullptr, jacobians ? jacobians[1] : nullptr);
  }
  void set_active(std::vector<uint8_t> active) { active_ = std::move(active); }
  size_t size() const { return p_v_.size(); }

 private:
  std::vector<Eigen::Vector3d> p_v_;
  std::vector<Eigen::Vector2d> xn_;
  std::vector<uint8_t> active_;  // empty: all
  double fx_w_, fy_w_, huber_w_, min_depth_;
};

// The rotation prior's residual (RotationPrior) on the quaternion block (x y z w).
struct RotationPriorResidual {
  double a[4];  // the prior's conjugate, x y z w
  double w;     // 2 / sigma
  template <typename T>
  bool operator()(const T* q, T* r) const {
    // d = a * q (Hamilton), a = conj(q_prior): the rotation from the prior to q.
    const T dx = a[3] * q[0] + a[0] * q[3] + a[1] * q[2] - a[2] * q[1];
    const T dy = a[3] * q[1] - a[0] * q[2] + a[1] * q[3] + a[2] * q[0];
    const T dz = a[3] * q[2] + a[0] * q[1] - a[1] * q[0] + a[2] * q[3];
    const T dw = a[3] * q[3] - a[0] * q[0] - a[1] * q[1] - a[2] * q[2];
    const T k = dw < T(0) ? T(-w) : T(w);  // q and -q are one rotation
    r[0] = k * dx;
    r[1] = k * dy;
    r[2] = k * dz;
    return true;
  }
};

}  // namespace

PoseResult optimize_pose(const std::vector<Eigen::Vector3d>& p_v, const std::vector<Eigen::Vector2d>& xn,
                         const SE3& T_v_c_prior, const PoseOptions& o, const RotationPrior* rotation) {
  o.validate();
  if (rotation && !(std::isfinite(rotation->sigma_rad) && rotation->sigma_rad > 0 &&
                    rotation->q_v_c.coeffs().allFinite() && rotation->q_v_c.norm() > 1e-12))
    throw std::invalid_argument("optimize_pose: the rotation prior needs a finite quaternion and sigma_rad > 0");
  PoseResult res;
  res.T_v_c = T_v_c_prior;
  const size_t n = p_v.size();
  res.inlier.assign(n, 0);
  if (xn.size() != n || !finite_se3(T_v_c_prior) || !(T_v_c_prior.q.norm() > 1e-12)) {
    res.status = PoseStatus::InvalidInput;
    return res;
  }
  res.T_v_c.q = T_v_c_prior.q.normalized();
  const double fx_w = o.fx / o.pixel_sigma_px, fy_w = o.fy / o.pixel_sigma_px;

  double q[4] = {res.T_v_c.q.x(), res.T_v_c.q.y(), res.T_v_c.q.z(), res.T_v_c.q.w()};
  double p[3] = {res.T_v_c.p.x(), res.T_v_c.p.y(), res.T_v_c.p.z()};

  // Usable points: finite and in front at the prior (Ceres needs a valid start).
  std::vector<int> idx;
  idx.reserve(n);
  const PoseTerms T0(q, p);
  for (size_t i = 0; i < n; ++i) {
    double chi2 = 0;
    if (p_v[i].allFinite() && xn[i].allFinite() && point_chi2(T0, p_v[i], xn[i], fx_w, fy_w, o.min_depth, &chi2))
      idx.push_back(static_cast<int>(i));
  }
  if (static_cast<int>(idx.size()) < o.min_inliers) {
    res.status = PoseStatus::TooFewPoints;
    return res;
  }

  // Chunks of points per residual block: few virtual calls, yet small Ceres
  // scratch buffers (one block of all points made the allocator trim and
  // re-fault the heap between calls, doubling the time for 300 points).
  const double huber_w = o.huber_px / o.pixel_sigma_px;
  std::deque<PoseBatchCost> costs;  // stable addresses (the problem keeps pointers), not copyable
  for (size_t b = 0; b < idx.size(); b += kChunk) {
    std::vector<Eigen::Vector3d> cp;
    std::vector<Eigen::Vector2d> cx;
    for (size_t k = b; k < std::min(idx.size(), b + kChunk); ++k) {
      cp.push_back(p_v[idx[k]]);
      cx.push_back(xn[idx[k]]);
    }
    costs.emplace_back(std::move(cp), std::move(cx), fx_w, fy_w, huber_w, o.min_depth);
  }

  std::unique_ptr<ceres::CostFunction> prior_cost;  // outlives the problem, like costs
  if (rotation) {
    const Eigen::Quaterniond c = rotation->q_v_c.normalized().conjugate();
    prior_cost = std::make_unique<ceres::AutoDiffCostFunction<RotationPriorResidual, 3, 4>>(
        new RotationPriorResidual{{c.x(), c.y(), c.z(), c.w()}, 2.0 / rotation->sigma_rad});
  }
  ceres::Problem::Options po;
  po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  RightQuaternionManifold manifold;
  problem.AddParameterBlock(q, 4, &manifold);
  problem.AddParameterBlock(p, 3);
  for (auto& c : costs) problem.AddResidualBlock(&c, nullptr, q, p);  // the Huber loss is inside the cost
  if (prior_cost) problem.AddResidualBlock(prior_cost.get(), nullptr, q);

  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;  // 6 unknowns: the normal equations are cheapest
  so.max_num_iterations = o.max_iterations;
  so.function_tolerance = o.function_tolerance;
  so.parameter_tolerance = o.parameter_tolerance;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;

  // Inlier flags of the usable points at the current (q, p); returns their count.
  std::vector<uint8_t> in_use(idx.size(), 1);
  auto classify = [&](std::vector<uint8_t>& flags) {
    int count = 0;
    const PoseTerms T(q, p);
    for (size_t k = 0; k < idx.size(); ++k) {
      double chi2 = 0;
      const bool ok = point_chi2(T, p_v[idx[k]], xn[idx[k]], fx_w, fy_w, o.min_depth, &chi2) && chi2 <= o.outlier_chi2;
      flags[k] = ok ? 1 : 0;
      count += ok ? 1 : 0;
    }
    return count;
  };

  bool converged = false;
  std::vector<uint8_t> flags(idx.size(), 0);
  int count = 0;
  for (int pass = 0; pass <= o.refine_passes; ++pass) {
    if (pass > 0) {
      if (count < o.min_inliers || flags == in_use) break;  // nothing to gain from another solve
      in_use = flags;
      for (size_t c = 0; c < costs.size(); ++c) {
        const auto first = in_use.begin() + static_cast<std::ptrdiff_t>(c * kChunk);
        costs[c].set_active(std::vector<uint8_t>(first, first + static_cast<std::ptrdiff_t>(costs[c].size())));
      }
    }
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    if (pass == 0) res.initial_cost = summary.initial_cost;
    res.final_cost = summary.final_cost;
    res.iterations += summary.iterations.empty() ? 0 : static_cast<int>(summary.iterations.size()) - 1;
    ++res.passes;
    converged = summary.termination_type == ceres::CONVERGENCE;
    const bool finite = Eigen::Map<const Eigen::Vector4d>(q).allFinite() && Eigen::Map<const Eigen::Vector3d>(p).allFinite();
    if (!finite || !summary.IsSolutionUsable()) {
      // Should not happen (Ceres keeps the last accepted state); fall back to the prior.
      res.T_v_c.q = T_v_c_prior.q.normalized();
      res.T_v_c.p = T_v_c_prior.p;
      res.status = PoseStatus::SolverFailed;
      return res;
    }
    count = classify(flags);
  }

  res.T_v_c.q = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).normalized();
  res.T_v_c.p = Eigen::Vector3d(p[0], p[1], p[2]);
  res.inliers = count;
  double sum_r2 = 0;
  const Eigen::Matrix3d Rt = res.T_v_c.q.toRotationMatrix().transpose();
  for (size_t k = 0; k < idx.size(); ++k) {
    if (!flags[k]) continue;
    res.inlier[idx[k]] = 1;
    Eigen::Vector2d r;
    if (reprojection_residual_rt(Rt, res.T_v_c.p, p_v[idx[k]], xn[idx[k]], o.fx, o.fy, o.min_depth, &r, nullptr, nullptr))
      sum_r2 += r.squaredNorm();
  }
  res.rms_px = count > 0 ? std::sqrt(sum_r2 / count) : 0.0;
  if (count < o.min_inliers) {
    res.status = PoseStatus::TooFewPoints;
    return res;
  }
  if (!pose_covariance(p_v, xn, res.inlier, res.T_v_c, o.fx, o.fy, o.pixel_sigma_px, o.min_depth, &res.covariance)) {
    res.status = PoseStatus::Degenerate;
    return res;
  }
  res.status = converged ? PoseStatus::Ok : PoseStatus::NotConverged;
  return res;
}

}  // namespace bitvo
