// Tests of BIT-VO's pose tracking, pose covariance and local bundle adjustment
// (bitvo/pose_optimizer.hpp, bitvo/bundle_adjust.hpp), tag [bitvo][pose].
//
// Conventions: bitvo/types.hpp. Pose errors are e = [p_est - p_true; Log(q_true^-1 q_est)]
// (dp in v, dtheta in c), the error state of the covariance. Synthetic camera:
// fx 257.27, fy 258, cx 127.44, cy 128.17, 256x256 (the seed paper's sensor).
// Independent references: central differences, Ceres autodiff + ceres::Covariance,
// Monte Carlo statistics with fixed seeds.
// Ceres pulls in glog, whose CHECK replaces Catch's: only REQUIRE is used here.
#include <catch2/catch.hpp>
#include <ceres/autodiff_cost_function.h>
#include <ceres/cost_function.h>
#include <ceres/covariance.h>
#include <ceres/manifold.h>
#include <ceres/loss_function.h>
#include <ceres/problem.h>
#include <ceres/sized_cost_function.h>
#include <ceres/solver.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <ctime>
#include <limits>
#include <random>
#include <stdexcept>
#include <utility>
#include <vector>

#include "bitvo/bundle_adjust.hpp"
#include "bitvo/pose_optimizer.hpp"

namespace {

constexpr double kFx = 257.27, kFy = 258.0, kCx = 127.44, kCy = 128.17;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

Eigen::Vector3d gauss3(std::mt19937_64& rng, double s) {
  std::normal_distribution<double> n(0.0, s);
  return Eigen::Vector3d(n(rng), n(rng), n(rng));
}

// A rotation of exactly `angle` rad about a random axis.
Eigen::Quaterniond random_rotation(std::mt19937_64& rng, double angle) {
  return bitvo::exp_so3(gauss3(rng, 1.0).normalized() * angle);
}

bitvo::SE3 perturb(const bitvo::SE3& T, std::mt19937_64& rng, double angle, double dist) {
  bitvo::SE3 out = T;
  out.q = (T.q * random_rotation(rng, angle)).normalized();
  out.p = T.p + gauss3(rng, 1.0).normalized() * dist;
  return out;
}

Vec6 pose_error(const bitvo::SE3& est, const bitvo::SE3& truth) {
  Vec6 e;
  e.head<3>() = est.p - truth.p;
  e.tail<3>() = bitvo::log_so3(truth.q.conjugate() * est.q);
  return e;
}

// n points at pixels uniform in the 256x256 image, depth uniform in [zmin, zmax], seen from T_v_c.
std::vector<Eigen::Vector3d> make_points(const bitvo::SE3& T_v_c, int n, std::mt19937_64& rng, double zmin = 1.0,
                                         double zmax = 4.0) {
  std::uniform_real_distribution<double> u(0.0, 255.0), z(zmin, zmax);
  std::vector<Eigen::Vector3d> p;
  for (int i = 0; i < n; ++i) {
    const double zi = z(rng);
    const Eigen::Vector3d X((u(rng) - kCx) / kFx * zi, (u(rng) - kCy) / kFy * zi, zi);
    p.push_back(T_v_c * X);
  }
  return p;
}

// Exact normalised coordinates (rotation-matrix form, independent of the library's quaternion polynomial).
Eigen::Vector2d project_xn(const bitvo::SE3& T_v_c, const Eigen::Vector3d& p_v) {
  const Eigen::Vector3d X = T_v_c.q.toRotationMatrix().transpose() * (p_v - T_v_c.p);
  return Eigen::Vector2d(X.x() / X.z(), X.y() / X.z());
}

std::vector<Eigen::Vector2d> observe(const bitvo::SE3& T_v_c, const std::vector<Eigen::Vector3d>& p,
                                     std::mt19937_64& rng, double sigma_px) {
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<Eigen::Vector2d> xn;
  for (const auto& pi : p) {
    Eigen::Vector2d x = project_xn(T_v_c, pi);
    x.x() += sigma_px * n(rng) / kFx;
    x.y() += sigma_px * n(rng) / kFy;
    xn.push_back(x);
  }
  return xn;
}

bitvo::SE3 test_pose() {
  bitvo::SE3 T;
  T.q = bitvo::exp_so3(Eigen::Vector3d(0.3, -0.5, 0.2));
  T.p = Eigen::Vector3d(0.4, -0.2, 1.1);
  return T;
}

// CPU time of this thread, ms (less sensitive than wall time to a loaded machine).
double thread_cpu_ms() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return 1e3 * static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_nsec);
}

double max_abs(const Eigen::MatrixXd& m) { return m.cwiseAbs().maxCoeff(); }

// Autodiff reference cost for ceres::Covariance (Ceres' own quaternion manifold).
struct AutoReprojection {
  Eigen::Vector3d p_v;
  Eigen::Vector2d xn;
  double fx_w, fy_w;
  template <class T>
  bool operator()(const T* q, const T* t, T* r) const {
    const Eigen::Map<const Eigen::Quaternion<T>> qq(q);
    const Eigen::Matrix<T, 3, 1> d = p_v.cast<T>() - Eigen::Map<const Eigen::Matrix<T, 3, 1>>(t);
    const Eigen::Matrix<T, 3, 1> X = qq.conjugate() * d;
    r[0] = fx_w * (X.x() / X.z() - xn.x());
    r[1] = fy_w * (X.y() / X.z() - xn.y());
    return true;
  }
};

// Ceres wrappers of the library's building blocks (the library keeps its own
// in its .cpp files so its headers stay free of Ceres and glog).
class TestRightManifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 4; }
  int TangentSize() const override { return 3; }
  bool Plus(const double* x, const double* d, double* out) const override {
    bitvo::right_quaternion_plus(x, d, out);
    return true;
  }
  bool PlusJacobian(const double* x, double* J) const override {
    bitvo::right_quaternion_plus_jacobian(x, J);
    return true;
  }
  bool Minus(const double* y, const double* x, double* out) const override {
    bitvo::right_quaternion_minus(y, x, out);
    return true;
  }
  bool MinusJacobian(const double* x, double* J) const override {
    bitvo::right_quaternion_minus_jacobian(x, J);
    return true;
  }
};

// One observation: blocks q_v_c, p_v_c, p_v.
class TestPointCost final : public ceres::SizedCostFunction<2, 4, 3, 3> {
 public:
  TestPointCost(const Eigen::Vector2d& xn, double fx_w, double fy_w) : xn_(xn), fx_w_(fx_w), fy_w_(fy_w) {}
  bool Evaluate(double const* const* x, double* r, double** J) const override {
    return bitvo::whitened_reprojection(x[0], x[1], x[2], xn_, fx_w_, fy_w_, 1e-6, r, J ? J[0] : nullptr,
                                        J ? J[1] : nullptr, J ? J[2] : nullptr);
  }

 private:
  Eigen::Vector2d xn_;
  double fx_w_, fy_w_;
};

// All points: blocks q_v_c, p_v_c.
class TestBatchCost final : public ceres::CostFunction {
 public:
  TestBatchCost(std::vector<Eigen::Vector3d> p, std::vector<Eigen::Vector2d> xn, double fx_w, double fy_w, double a)
      : p_(std::move(p)), xn_(std::move(xn)), fx_w_(fx_w), fy_w_(fy_w), a_(a) {
    set_num_residuals(static_cast<int>(3 * p_.size()));
    mutable_parameter_block_sizes()->assign({4, 3});
  }
  bool Evaluate(double const* const* x, double* r, double** J) const override {
    return bitvo::pose_batch_residuals(x[0], x[1], p_, xn_, {}, fx_w_, fy_w_, a_, 1e-6, r, J ? J[0] : nullptr,
                                       J ? J[1] : nullptr);
  }

 private:
  std::vector<Eigen::Vector3d> p_;
  std::vector<Eigen::Vector2d> xn_;
  double fx_w_, fy_w_, a_;
};

}  // namespace

TEST_CASE("pose: analytic Jacobians agree with central differences", "[bitvo][pose]") {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> ang(0.05, 3.0);
  const double h = 1e-6;
  const double sigma = 0.7;
  const double fxw = kFx / sigma, fyw = kFy / sigma;
  ceres::EigenQuaternionManifold left;
  int checked = 0;
  for (int trial = 0; trial < 40; ++trial) {
    bitvo::SE3 T;
    T.q = random_rotation(rng, ang(rng));
    T.p = gauss3(rng, 1.0);
    const Eigen::Vector3d p_v = make_points(T, 1, rng, 0.5, 5.0)[0];
    const Eigen::Vector2d xn = project_xn(T, p_v) + Eigen::Vector2d(0.01, -0.02);

    Eigen::Vector2d r;
    Eigen::Matrix<double, 2, 6> Jpose;
    Eigen::Matrix<double, 2, 3> Jpt;
    REQUIRE(bitvo::reprojection_residual(T, p_v, xn, kFx, kFy, 1e-6, &r, &Jpose, &Jpt));
    // The residual itself against the rotation-matrix projection.
    const Eigen::Vector2d ref = (project_xn(T, p_v) - xn).cwiseProduct(Eigen::Vector2d(kFx, kFy));
    REQUIRE((r - ref).norm() < 1e-9);

    // J_pose: the convention p + dp, q * Exp(dtheta).
    Eigen::Matrix<double, 2, 6> Jnum;
    for (int k = 0; k < 6; ++k) {
      Vec6 d = Vec6::Zero();
      d(k) = h;
      auto plus = [&](const Vec6& dx) {
        bitvo::SE3 Tp = T;
        Tp.p += dx.head<3>();
        Tp.q = T.q * bitvo::exp_so3(dx.tail<3>());
        Eigen::Vector2d rr;
        REQUIRE(bitvo::reprojection_residual(Tp, p_v, xn, kFx, kFy, 1e-6, &rr));
        return rr;
      };
      Jnum.col(k) = (plus(d) - plus(-d)) / (2 * h);
    }
    REQUIRE(max_abs(Jnum - Jpose) < 1e-6 * std::max(1.0, max_abs(Jpose)));
    Eigen::Matrix<double, 2, 3> Jpt_num;
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      d(k) = h;
      Eigen::Vector2d a, b;
      REQUIRE(bitvo::reprojection_residual(T, p_v + d, xn, kFx, kFy, 1e-6, &a));
      REQUIRE(bitvo::reprojection_residual(T, p_v - d, xn, kFx, kFy, 1e-6, &b));
      Jpt_num.col(k) = (a - b) / (2 * h);
    }
    REQUIRE(max_abs(Jpt_num - Jpt) < 1e-6 * std::max(1.0, max_abs(Jpt)));

    // Ceres cost core: ambient Jacobians against differences of the same function.
    double q[4] = {T.q.x(), T.q.y(), T.q.z(), T.q.w()};
    double pc[3] = {T.p.x(), T.p.y(), T.p.z()};
    double pv[3] = {p_v.x(), p_v.y(), p_v.z()};
    double rw[2];
    Eigen::Matrix<double, 2, 4, Eigen::RowMajor> Jq;
    Eigen::Matrix<double, 2, 3, Eigen::RowMajor> Jp, Jx;
    REQUIRE(bitvo::whitened_reprojection(q, pc, pv, xn, fxw, fyw, 1e-6, rw, Jq.data(), Jp.data(), Jx.data()));
    REQUIRE((Eigen::Vector2d(rw[0], rw[1]) - r / sigma).norm() < 1e-9);
    auto eval = [&](const double* qq, const double* pp, const double* xx) {
      double out[2];
      REQUIRE(bitvo::whitened_reprojection(qq, pp, xx, xn, fxw, fyw, 1e-6, out, nullptr, nullptr, nullptr));
      return Eigen::Vector2d(out[0], out[1]);
    };
    Eigen::Matrix<double, 2, 4> Jq_num;
    for (int k = 0; k < 4; ++k) {
      double a[4], b[4];
      std::copy(q, q + 4, a);
      std::copy(q, q + 4, b);
      a[k] += h;
      b[k] -= h;
      Jq_num.col(k) = (eval(a, pc, pv) - eval(b, pc, pv)) / (2 * h);
    }
    REQUIRE(max_abs(Jq_num - Jq) < 1e-6 * std::max(1.0, max_abs(Jq)));
    Eigen::Matrix<double, 2, 3> Jp_num, Jx_num;
    for (int k = 0; k < 3; ++k) {
      double a[3], b[3];
      std::copy(pc, pc + 3, a);
      std::copy(pc, pc + 3, b);
      a[k] += h;
      b[k] -= h;
      Jp_num.col(k) = (eval(q, a, pv) - eval(q, b, pv)) / (2 * h);
      std::copy(pv, pv + 3, a);
      std::copy(pv, pv + 3, b);
      a[k] += h;
      b[k] -= h;
      Jx_num.col(k) = (eval(q, pc, a) - eval(q, pc, b)) / (2 * h);
    }
    REQUIRE(max_abs(Jp_num - Jp) < 1e-6 * std::max(1.0, max_abs(Jp)));
    REQUIRE(max_abs(Jx_num - Jx) < 1e-6 * std::max(1.0, max_abs(Jx)));

    // Through the right manifold the ambient Jacobian is the convention's one.
    Eigen::Matrix<double, 4, 3, Eigen::RowMajor> P;
    bitvo::right_quaternion_plus_jacobian(q, P.data());
    REQUIRE(max_abs(Jq * P - Jpose.rightCols<3>() / sigma) < 1e-9 * std::max(1.0, max_abs(Jpose)));
    REQUIRE(max_abs(Jp - Jpose.leftCols<3>() / sigma) < 1e-9 * std::max(1.0, max_abs(Jpose)));
    // Manifold: PlusJacobian by differences, MinusJacobian its left inverse, Minus inverts Plus.
    Eigen::Matrix<double, 4, 3> P_num;
    for (int k = 0; k < 3; ++k) {
      double d[3] = {0, 0, 0}, a[4], b[4];
      d[k] = h;
      bitvo::right_quaternion_plus(q, d, a);
      d[k] = -h;
      bitvo::right_quaternion_plus(q, d, b);
      P_num.col(k) = (Eigen::Map<Eigen::Vector4d>(a) - Eigen::Map<Eigen::Vector4d>(b)) / (2 * h);
    }
    REQUIRE(max_abs(P_num - P) < 1e-8);
    Eigen::Matrix<double, 3, 4, Eigen::RowMajor> M;
    bitvo::right_quaternion_minus_jacobian(q, M.data());
    REQUIRE(max_abs(M * P - Eigen::Matrix3d::Identity()) < 1e-12);
    const Eigen::Vector3d dd = gauss3(rng, 0.3);
    double qp[4];
    Eigen::Vector3d back;
    bitvo::right_quaternion_plus(q, dd.data(), qp);
    bitvo::right_quaternion_minus(qp, q, back.data());
    REQUIRE((back - dd).norm() < 1e-12);

    // Through Ceres' own quaternion manifold (bundle adjustment): numerical
    // tangent Jacobian, and the documented conversion dtheta = 2 R^T delta.
    Eigen::Matrix<double, 4, 3, Eigen::RowMajor> PL;
    REQUIRE(left.PlusJacobian(q, PL.data()));
    Eigen::Matrix<double, 2, 3> JL_num;
    for (int k = 0; k < 3; ++k) {
      double d[3] = {0, 0, 0}, a[4], b[4];
      d[k] = h;
      left.Plus(q, d, a);
      d[k] = -h;
      left.Plus(q, d, b);
      JL_num.col(k) = (eval(a, pc, pv) - eval(b, pc, pv)) / (2 * h);
    }
    REQUIRE(max_abs(JL_num - Jq * PL) < 1e-6 * std::max(1.0, max_abs(Jq)));
    const Eigen::Matrix3d R = T.q.toRotationMatrix();
    REQUIRE(max_abs(Jq * PL - Jpose.rightCols<3>() / sigma * 2.0 * R.transpose()) < 1e-8 * std::max(1.0, max_abs(Jpose)));

    ++checked;
  }
  REQUIRE(checked == 40);

  // The documented conversion from a T_c_v parameterisation (p_c_v + dp',
  // q_c_v * Exp(phi)): [dp; dtheta] = B [dp'; phi], B = [[-R_v_c, [p_v_c]x], [0, -R_c_v]].
  for (int trial = 0; trial < 10; ++trial) {
    bitvo::SE3 T;
    T.q = random_rotation(rng, ang(rng));
    T.p = gauss3(rng, 1.0);
    Vec6 x;
    x << gauss3(rng, 1e-6), gauss3(rng, 1e-6);
    bitvo::SE3 Tcv = T.inverse();
    Tcv.p += x.head<3>();
    Tcv.q = Tcv.q * bitvo::exp_so3(x.tail<3>());
    const Vec6 e = pose_error(Tcv.inverse(), T);
    const Eigen::Matrix3d R = T.q.toRotationMatrix();
    Eigen::Matrix3d P;
    P << 0, -T.p.z(), T.p.y(), T.p.z(), 0, -T.p.x(), -T.p.y(), T.p.x(), 0;
    Mat6 B = Mat6::Zero();
    B.topLeftCorner<3, 3>() = -R;
    B.topRightCorner<3, 3>() = P;
    B.bottomRightCorner<3, 3>() = -R.transpose();
    REQUIRE((e - B * x).norm() < 1e-4 * x.norm());
  }

  // Behind the camera: no residual, no NaN.
  bitvo::SE3 I;
  Eigen::Vector2d r(7, 7);
  REQUIRE_FALSE(bitvo::reprojection_residual(I, Eigen::Vector3d(0.1, 0.2, -1.0), Eigen::Vector2d::Zero(), kFx, kFy, 1e-6, &r));
  REQUIRE(r == Eigen::Vector2d(7, 7));
  REQUIRE_FALSE(bitvo::reprojection_residual(I, Eigen::Vector3d(0.1, 0.2, std::nan("")), Eigen::Vector2d::Zero(), kFx, kFy, 1e-6, &r));
}

TEST_CASE("pose: batched Huber cost, its Jacobians and Ceres' HuberLoss agree", "[bitvo][pose]") {
  std::mt19937_64 rng(12);
  const bitvo::SE3 T = test_pose();
  const double sigma = 1.3, huber_px = 2.45, h = 1e-7;
  const double fxw = kFx / sigma, fyw = kFy / sigma, a = huber_px / sigma;
  auto p = make_points(T, 60, rng);
  auto xn = observe(T, p, rng, 1.0);
  for (size_t i = 0; i < p.size(); i += 4) xn[i] += Eigen::Vector2d(15.0 / kFx, -9.0 / kFy);  // linear zone
  const bitvo::SE3 prior = perturb(T, rng, 0.01, 0.01);
  const int m = 3 * static_cast<int>(p.size());
  std::vector<uint8_t> active;  // empty: all
  double q[4] = {prior.q.x(), prior.q.y(), prior.q.z(), prior.q.w()};
  double t[3] = {prior.p.x(), prior.p.y(), prior.p.z()};
  auto eval = [&](const double* qq, const double* tt, Eigen::VectorXd* r, Eigen::MatrixXd* Jq, Eigen::MatrixXd* Jt) {
    r->resize(m);
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> A(m, 4), B(m, 3);
    const bool ok = bitvo::pose_batch_residuals(qq, tt, p, xn, active, fxw, fyw, a, 1e-6, r->data(),
                                                Jq ? A.data() : nullptr, Jt ? B.data() : nullptr);
    if (Jq) *Jq = A;
    if (Jt) *Jt = B;
    return ok;
  };
  Eigen::VectorXd r0, ra, rb;
  Eigen::MatrixXd Jq, Jt;
  REQUIRE(eval(q, t, &r0, &Jq, &Jt));
  // The cost is exactly 1/2 sum rho(s) of the whitened residuals (independent Huber).
  double huber_cost = 0;
  int linear_zone = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    Eigen::Vector2d rp;
    REQUIRE(bitvo::reprojection_residual(prior, p[i], xn[i], kFx, kFy, 1e-6, &rp));
    const double si = (rp / sigma).squaredNorm();
    huber_cost += 0.5 * (si <= a * a ? si : 2 * a * std::sqrt(si) - a * a);
    linear_zone += si > a * a ? 1 : 0;
  }
  REQUIRE(linear_zone >= 15);
  REQUIRE(0.5 * r0.squaredNorm() == Approx(huber_cost).epsilon(1e-12));
  // Numerical ambient derivatives: rows of quadratic-zone points are the plain
  // residual, so their Jacobian must match; the gradient J~^T r~ must match the
  // numerical gradient of the cost for all points.
  Eigen::MatrixXd Jq_num(m, 4), Jt_num(m, 3);
  Eigen::Matrix<double, 7, 1> grad_num;
  for (int k = 0; k < 7; ++k) {
    double qa[4], qb[4], ta[3], tb[3];
    std::copy(q, q + 4, qa);
    std::copy(q, q + 4, qb);
    std::copy(t, t + 3, ta);
    std::copy(t, t + 3, tb);
    if (k < 4) {
      qa[k] += h;
      qb[k] -= h;
    } else {
      ta[k - 4] += h;
      tb[k - 4] -= h;
    }
    REQUIRE(eval(qa, ta, &ra, nullptr, nullptr));
    REQUIRE(eval(qb, tb, &rb, nullptr, nullptr));
    (k < 4 ? Jq_num.col(k) : Jt_num.col(k - 4)) = (ra - rb) / (2 * h);
    grad_num(k) = (0.5 * ra.squaredNorm() - 0.5 * rb.squaredNorm()) / (2 * h);
  }
  int quadratic_rows = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    if (r0(3 * i + 2) != 0.0) continue;  // linear zone
    ++quadratic_rows;
    REQUIRE(max_abs(Jq_num.middleRows<3>(3 * i) - Jq.middleRows<3>(3 * i)) < 1e-5 * max_abs(Jq));
    REQUIRE(max_abs(Jt_num.middleRows<3>(3 * i) - Jt.middleRows<3>(3 * i)) < 1e-5 * max_abs(Jt));
  }
  REQUIRE(quadratic_rows == 60 - linear_zone);
  Eigen::Matrix<double, 7, 1> grad;
  grad.head<4>() = Jq.transpose() * r0;
  grad.tail<3>() = Jt.transpose() * r0;
  REQUIRE(max_abs(grad - grad_num) < 1e-5 * max_abs(grad));

  // Reference: one residual block per point (whitened_reprojection, point held
  // constant) with ceres::HuberLoss. Same cost and same gradient.
  std::vector<std::array<double, 3>> pts(p.size());
  ceres::Problem::Options po;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem ref(po);
  ceres::HuberLoss huber(a);
  TestRightManifold manifold;
  double q2[4], t2[3];
  std::copy(q, q + 4, q2);
  std::copy(t, t + 3, t2);
  ref.AddParameterBlock(q2, 4, &manifold);
  ref.AddParameterBlock(t2, 3);
  for (size_t i = 0; i < p.size(); ++i) {
    pts[i] = {p[i].x(), p[i].y(), p[i].z()};
    ref.AddResidualBlock(new TestPointCost(xn[i], fxw, fyw), &huber, q2, t2, pts[i].data());
    ref.SetParameterBlockConstant(pts[i].data());
  }
  ceres::Problem ours(po);
  ours.AddParameterBlock(q, 4, &manifold);
  ours.AddParameterBlock(t, 3);
  ours.AddResidualBlock(new TestBatchCost(p, xn, fxw, fyw, a), nullptr, q, t);
  double c_ref = 0, c_ours = 0;
  std::vector<double> g_ref, g_ours;
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = {q2, t2};
  REQUIRE(ref.Evaluate(eo, &c_ref, nullptr, &g_ref, nullptr));
  eo.parameter_blocks = {q, t};
  REQUIRE(ours.Evaluate(eo, &c_ours, nullptr, &g_ours, nullptr));
  REQUIRE(c_ours == Approx(c_ref).epsilon(1e-12));
  REQUIRE(g_ours.size() == 6);
  REQUIRE(g_ref.size() == 6);
  for (int k = 0; k < 6; ++k) REQUIRE(std::abs(g_ours[k] - g_ref[k]) < 1e-9 * std::abs(c_ref));
  // And the same minimiser.
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.function_tolerance = 1e-14;
  so.parameter_tolerance = 1e-14;
  so.gradient_tolerance = 1e-16;
  so.max_num_iterations = 100;
  ceres::Solver::Summary s1, s2;
  ceres::Solve(so, &ref, &s1);
  ceres::Solve(so, &ours, &s2);
  REQUIRE(s1.IsSolutionUsable());
  REQUIRE(s2.IsSolutionUsable());
  for (int k = 0; k < 4; ++k) REQUIRE(std::abs(q[k] - q2[k]) < 1e-8);
  for (int k = 0; k < 3; ++k) REQUIRE(std::abs(t[k] - t2[k]) < 1e-8);
  // With the same Gauss-Newton model, also the same path.
  REQUIRE(s1.iterations.size() == s2.iterations.size());

  // Inactive points give zero rows; an active point behind the camera fails the evaluation.
  active.assign(60, 1);
  active[5] = 0;
  REQUIRE(eval(q, t, &r0, &Jq, &Jt));
  REQUIRE(r0.segment<3>(15).norm() == 0.0);
  REQUIRE(Jq.middleRows<3>(15).norm() + Jt.middleRows<3>(15).norm() == 0.0);
  std::vector<Eigen::Vector3d> behind = p;
  behind[3] = T * Eigen::Vector3d(0.1, 0.1, -1.0);
  std::vector<double> rr(m);
  active.clear();
  REQUIRE_FALSE(bitvo::pose_batch_residuals(q, t, behind, xn, active, fxw, fyw, a, 1e-6, rr.data(), nullptr, nullptr));
  active.assign(60, 1);
  active[3] = 0;
  REQUIRE(bitvo::pose_batch_residuals(q, t, behind, xn, active, fxw, fyw, a, 1e-6, rr.data(), nullptr, nullptr));
  for (double v : rr) REQUIRE(std::isfinite(v));
  active.pop_back();  // sizes differ
  REQUIRE_FALSE(bitvo::pose_batch_residuals(q, t, p, xn, active, fxw, fyw, a, 1e-6, rr.data(), nullptr, nullptr));
}

TEST_CASE("pose: noise-free data converge from a perturbed prior to the true pose", "[bitvo][pose]") {
  std::mt19937_64 rng(5);
  const bitvo::SE3 T = test_pose();
  bitvo::PoseOptions o;
  for (int trial = 0; trial < 10; ++trial) {
    const auto p = make_points(T, 150, rng);
    const auto xn = observe(T, p, rng, 0.0);
    const bitvo::SE3 prior = perturb(T, rng, 10.0 * M_PI / 180.0, 0.2);
    const bitvo::PoseResult res = bitvo::optimize_pose(p, xn, prior, o);
    REQUIRE(res.status == bitvo::PoseStatus::Ok);
    const Vec6 e = pose_error(res.T_v_c, T);
    REQUIRE(e.head<3>().norm() < 1e-9);
    REQUIRE(e.tail<3>().norm() < 1e-9);
    REQUIRE(res.inliers == 150);
    REQUIRE(res.rms_px < 1e-6);
    REQUIRE(res.initial_cost > 1e3);  // the prior really was off
    REQUIRE(res.covariance.allFinite());
  }
}

TEST_CASE("pose: a rotation prior pulls the pose by its information against the map's", "[bitvo][pose]") {
  // Noise-free points put the map's optimum at the truth; a prior at
  // q_true * Exp(delta) with sigma moves the optimum, to first order, to
  // (I_map + P)^-1 P [0; delta] with I_map the map's information (the inverse
  // of its covariance) and P = diag(0, 0, 0, 1/sigma^2 x 3).
  std::mt19937_64 rng(11);
  const bitvo::SE3 T = test_pose();
  const auto p = make_points(T, 150, rng);
  const auto xn = observe(T, p, rng, 0.0);
  bitvo::PoseOptions o;
  const bitvo::PoseResult map_only = bitvo::optimize_pose(p, xn, T, o);
  REQUIRE(map_only.status == bitvo::PoseStatus::Ok);
  const Mat6 I_map = map_only.covariance.inverse();
  const Eigen::Vector3d delta(1e-3, -2e-3, 0.5e-3);  // rad
  bitvo::RotationPrior prior;
  prior.q_v_c = (T.q * bitvo::exp_so3(delta)).normalized();
  for (double sigma : {1e-4, 3e-4, 1e-3}) {
    prior.sigma_rad = sigma;
    Mat6 P = Mat6::Zero();
    P.bottomRightCorner<3, 3>() = Eigen::Matrix3d::Identity() / (sigma * sigma);
    Vec6 z = Vec6::Zero();
    z.tail<3>() = delta;
    const Vec6 expected = (I_map + P).ldlt().solve(P * z);
    const bitvo::PoseResult r = bitvo::optimize_pose(p, xn, T, o, &prior);
    REQUIRE(r.status == bitvo::PoseStatus::Ok);
    const Vec6 e = pose_error(r.T_v_c, T);
    INFO("sigma " << sigma << ": moved " << e.transpose() << ", expected " << expected.transpose());
    REQUIRE((e - expected).norm() < 0.01 * expected.norm());
    REQUIRE(expected.tail<3>().norm() > 0.3 * delta.norm());  // the prior matters in this case
    // The covariance stays the map's (the prior's information is the gyro's).
    REQUIRE(max_abs(r.covariance - map_only.covariance) < 0.05 * max_abs(map_only.covariance));
  }
  // A vanishing prior changes nothing; an overwhelming one sets the rotation.
  prior.sigma_rad = 1e3;
  REQUIRE(pose_error(bitvo::optimize_pose(p, xn, T, o, &prior).T_v_c, T).norm() < 1e-9);
  prior.sigma_rad = 1e-9;
  const bitvo::PoseResult tight = bitvo::optimize_pose(p, xn, T, o, &prior);
  REQUIRE((bitvo::log_so3(prior.q_v_c.conjugate() * tight.T_v_c.q)).norm() < 1e-6);
  // q and -q are the same prior.
  prior.sigma_rad = 1e-3;
  const bitvo::SE3 a = bitvo::optimize_pose(p, xn, T, o, &prior).T_v_c;
  prior.q_v_c.coeffs() = -prior.q_v_c.coeffs();
  const bitvo::SE3 b = bitvo::optimize_pose(p, xn, T, o, &prior).T_v_c;
  REQUIRE(pose_error(a, b).norm() < 1e-9);
  // Invalid priors are refused.
  for (double bad : {0.0, -1.0, std::nan("")}) {
    prior.sigma_rad = bad;
    REQUIRE_THROWS_AS(bitvo::optimize_pose(p, xn, T, o, &prior), std::invalid_argument);
  }
  prior.sigma_rad = 1e-3;
  prior.q_v_c.coeffs() << std::nan(""), 0, 0, 1;
  REQUIRE_THROWS_AS(bitvo::optimize_pose(p, xn, T, o, &prior), std::invalid_argument);
}

TEST_CASE("pose: predicted covariance matches the Monte Carlo error covariance", "[bitvo][pose]") {
  std::mt19937_64 rng(2024);
  const bitvo::SE3 T = test_pose();
  const auto p = make_points(T, 150, rng);
  bitvo::PoseOptions o;
  const int N = 1000;
  Mat6 S = Mat6::Zero(), P_mean = Mat6::Zero();
  Vec6 mean = Vec6::Zero();
  double nees = 0;
  int ok = 0;
  for (int rep = 0; rep < N; ++rep) {
    const auto xn = observe(T, p, rng, 1.0);
    const bitvo::SE3 prior = perturb(T, rng, 2.0 * M_PI / 180.0, 0.05);
    const bitvo::PoseResult res = bitvo::optimize_pose(p, xn, prior, o);
    if (res.status != bitvo::PoseStatus::Ok) continue;
    ++ok;
    const Vec6 e = pose_error(res.T_v_c, T);
    S += e * e.transpose();
    mean += e;
    P_mean += res.covariance;
    // Symmetric positive definite, as promised.
    REQUIRE((res.covariance - res.covariance.transpose()).cwiseAbs().maxCoeff() == 0.0);
    REQUIRE(res.covariance.llt().info() == Eigen::Success);
    nees += e.dot(res.covariance.ldlt().solve(e));
  }
  REQUIRE(ok == N);
  S /= N;
  mean /= N;
  P_mean /= N;
  nees /= N;
  WARN("pose covariance Monte Carlo (N " << N << ", 150 points, 1 px): mean NEES " << nees
       << ", mean/sqrt(P/N) " << mean.cwiseQuotient((P_mean.diagonal() / N).cwiseSqrt()).transpose()
       << ", sample/predicted diagonal " << (S.diagonal().cwiseQuotient(P_mean.diagonal())).transpose());
  // Diagonals within 20 % (the sample variance's relative std is sqrt(2/N) = 4.5 %).
  for (int k = 0; k < 6; ++k) {
    INFO("k " << k << " sample " << S(k, k) << " predicted " << P_mean(k, k));
    REQUIRE(std::abs(S(k, k) / P_mean(k, k) - 1.0) < 0.2);
    REQUIRE(std::abs(mean(k)) < 4.0 * std::sqrt(P_mean(k, k) / N));  // no visible bias
  }
  // The whole matrix: the sample covariance whitened by the prediction has
  // eigenvalues near 1 (Wishart spread for N = 1000, p = 6 is about +-0.16).
  const Eigen::Matrix<double, 6, 6> L = P_mean.llt().matrixL();
  const Mat6 W = L.triangularView<Eigen::Lower>().solve(L.triangularView<Eigen::Lower>().solve(S).transpose());
  const Eigen::SelfAdjointEigenSolver<Mat6> es(0.5 * (W + W.transpose()));
  INFO("whitened eigenvalues " << es.eigenvalues().transpose() << " NEES " << nees);
  REQUIRE(es.eigenvalues().minCoeff() > 0.75);
  REQUIRE(es.eigenvalues().maxCoeff() < 1.3);
  // Mean NEES: 6 for a consistent estimator; its Monte Carlo std is sqrt(12 / N) = 0.11.
  REQUIRE(std::abs(nees - 6.0) < 4.0 * std::sqrt(12.0 / N));
}

TEST_CASE("pose: covariance equals ceres::Covariance of an autodiff problem, converted", "[bitvo][pose]") {
  std::mt19937_64 rng(77);
  const bitvo::SE3 T = test_pose();
  const auto p = make_points(T, 120, rng);
  const auto xn = observe(T, p, rng, 1.0);
  bitvo::PoseOptions o;
  o.pixel_sigma_px = 1.5;
  o.huber_px = 4.0;
  o.refine_passes = 0;
  o.outlier_chi2 = 1e9;  // every point an inlier, so both use the same set
  const bitvo::PoseResult res = bitvo::optimize_pose(p, xn, perturb(T, rng, 0.02, 0.02), o);
  REQUIRE(res.status == bitvo::PoseStatus::Ok);
  REQUIRE(res.inliers == 120);

  // Reference: Ceres autodiff at the estimate, on Ceres' quaternion manifold
  // (q = Exp(2 delta) q_hat), covariance by dense SVD.
  double q[4] = {res.T_v_c.q.x(), res.T_v_c.q.y(), res.T_v_c.q.z(), res.T_v_c.q.w()};
  double t[3] = {res.T_v_c.p.x(), res.T_v_c.p.y(), res.T_v_c.p.z()};
  ceres::Problem problem;
  problem.AddParameterBlock(q, 4, new ceres::EigenQuaternionManifold);
  problem.AddParameterBlock(t, 3);
  for (size_t i = 0; i < p.size(); ++i) {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<AutoReprojection, 2, 4, 3>(
                                 new AutoReprojection{p[i], xn[i], kFx / 1.5, kFy / 1.5}),
                             nullptr, q, t);
  }
  ceres::Covariance::Options co;
  co.algorithm_type = ceres::DENSE_SVD;
  ceres::Covariance cov(co);
  std::vector<const double*> blocks = {q, t};
  REQUIRE(cov.Compute(blocks, &problem));
  Eigen::Matrix<double, 6, 6, Eigen::RowMajor> C;  // [delta; t]
  REQUIRE(cov.GetCovarianceMatrixInTangentSpace(blocks, C.data()));
  // [dp; dtheta] = A [delta; t], A = [[0, I], [2 R^T, 0]].
  Mat6 A = Mat6::Zero();
  A.block<3, 3>(0, 3).setIdentity();
  A.block<3, 3>(3, 0) = 2.0 * res.T_v_c.q.toRotationMatrix().transpose();
  const Mat6 ref = A * C * A.transpose();
  INFO("ours\n" << res.covariance << "\nref\n" << ref);
  REQUIRE(max_abs(res.covariance - ref) < 1e-6 * max_abs(ref));
  // Without the conversion they disagree (the test can fail).
  Mat6 raw = Mat6::Zero();
  raw.topLeftCorner<3, 3>() = C.bottomRightCorner<3, 3>();
  raw.bottomRightCorner<3, 3>() = C.topLeftCorner<3, 3>();
  REQUIRE(max_abs(res.covariance - raw) > 0.1 * max_abs(ref));
}

// A monocular map's unit is arbitrary and drifts by orders of magnitude over
// minutes: the covariance must scale with it (translation rows and columns by
// the unit), not be refused as ill-conditioned when the map is tiny or huge.
TEST_CASE("pose: the covariance follows the map's unit", "[bitvo][pose]") {
  std::mt19937_64 rng(5);
  const bitvo::SE3 T = test_pose();
  const auto p = make_points(T, 80, rng);
  const auto xn = observe(T, p, rng, 1.0);
  Mat6 ref;
  REQUIRE(bitvo::pose_covariance(p, xn, {}, T, kFx, kFy, 1.0, 1e-6, &ref));
  for (const double unit : {1e-7, 1e7}) {
    std::vector<Eigen::Vector3d> q;
    for (const Eigen::Vector3d& x : p) q.push_back(unit * x);
    Mat6 c;
    INFO("unit " << unit);
    REQUIRE(bitvo::pose_covariance(q, xn, {}, bitvo::SE3{T.q, unit * T.p}, kFx, kFy, 1.0, 1e-6 * unit, &c));
    Eigen::Matrix<double, 6, 1> d = Eigen::Matrix<double, 6, 1>::Ones();
    d.head<3>().setConstant(unit);
    const Mat6 expect = d.asDiagonal() * ref * d.asDiagonal();
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) {
        INFO("entry " << i << ", " << j);
        REQUIRE(std::abs(c(i, j) - expect(i, j)) <= 1e-7 * std::sqrt(expect(i, i) * expect(j, j)));
      }
  }
}

TEST_CASE("pose: 20 % gross outliers are rejected", "[bitvo][pose]") {
  std::mt19937_64 rng(99);
  const bitvo::SE3 T = test_pose();
  bitvo::PoseOptions o;
  std::uniform_real_distribution<double> u(0.0, 255.0);
  int flagged_out = 0, n_out = 0, kept_in = 0, n_in = 0;
  double nees = 0;
  const int reps = 50;
  for (int rep = 0; rep < reps; ++rep) {
    const auto p = make_points(T, 200, rng);
    auto xn = observe(T, p, rng, 1.0);
    std::vector<uint8_t> is_out(p.size(), 0);
    for (size_t i = 0; i < p.size(); i += 5) {  // every fifth: a random pixel far from the truth
      Eigen::Vector2d x;
      do {
        x = Eigen::Vector2d((u(rng) - kCx) / kFx, (u(rng) - kCy) / kFy);
      } while (((x - project_xn(T, p[i])).cwiseProduct(Eigen::Vector2d(kFx, kFy))).norm() < 10.0);
      xn[i] = x;
      is_out[i] = 1;
    }
    const bitvo::PoseResult res = bitvo::optimize_pose(p, xn, perturb(T, rng, 2.0 * M_PI / 180.0, 0.05), o);
    REQUIRE(res.status == bitvo::PoseStatus::Ok);
    REQUIRE(res.passes == 2);
    for (size_t i = 0; i < p.size(); ++i) {
      if (is_out[i]) {
        ++n_out;
        flagged_out += res.inlier[i] ? 0 : 1;
      } else {
        ++n_in;
        kept_in += res.inlier[i];
      }
    }
    const Vec6 e = pose_error(res.T_v_c, T);
    const double ni = e.dot(res.covariance.ldlt().solve(e));
    REQUIRE(ni < 27.9);  // chi2(6) at 99.99 %
    nees += ni;
  }
  nees /= reps;
  INFO("outliers flagged " << flagged_out << "/" << n_out << ", inliers kept " << kept_in << "/" << n_in << ", NEES " << nees);
  REQUIRE(flagged_out >= 0.98 * n_out);
  REQUIRE(kept_in >= 0.92 * n_in);
  // Still consistent: mean NEES of 50 runs, std sqrt(12/50) = 0.5.
  REQUIRE(std::abs(nees - 6.0) < 2.0);
}

TEST_CASE("pose: bad input gives a status, never NaN", "[bitvo][pose]") {
  std::mt19937_64 rng(3);
  const bitvo::SE3 T = test_pose();
  bitvo::PoseOptions o;
  auto p = make_points(T, 100, rng);
  auto xn = observe(T, p, rng, 1.0);
  const bitvo::SE3 prior = perturb(T, rng, 0.02, 0.02);

  SECTION("points behind the camera and non-finite points are left out") {
    for (int i = 0; i < 15; ++i) {
      p.push_back(T * Eigen::Vector3d(0.1 * i, -0.2, -1.0 - 0.1 * i));  // behind
      xn.push_back(Eigen::Vector2d(0.01 * i, 0.02));
    }
    p.push_back(Eigen::Vector3d(std::nan(""), 0, 1));
    xn.push_back(Eigen::Vector2d(0, 0));
    p.push_back(T * Eigen::Vector3d(0, 0, 2));
    xn.push_back(Eigen::Vector2d(std::numeric_limits<double>::infinity(), 0));
    p.push_back(T * Eigen::Vector3d(0, 0, 0));  // at the centre of projection
    xn.push_back(Eigen::Vector2d(0, 0));
    const bitvo::PoseResult res = bitvo::optimize_pose(p, xn, prior, o);
    REQUIRE(res.status == bitvo::PoseStatus::Ok);
    REQUIRE(res.T_v_c.p.allFinite());
    REQUIRE(res.covariance.allFinite());
    for (size_t i = 100; i < p.size(); ++i) REQUIRE(res.inlier[i] == 0);
    const Vec6 e = pose_error(res.T_v_c, T);
    REQUIRE(e.dot(res.covariance.ldlt().solve(e)) < 27.9);
  }
  SECTION("sizes differ or the prior is unusable") {
    xn.pop_back();
    REQUIRE(bitvo::optimize_pose(p, xn, prior, o).status == bitvo::PoseStatus::InvalidInput);
    xn.push_back(Eigen::Vector2d::Zero());
    bitvo::SE3 bad = prior;
    bad.p.x() = std::nan("");
    REQUIRE(bitvo::optimize_pose(p, xn, bad, o).status == bitvo::PoseStatus::InvalidInput);
    bad = prior;
    bad.q.coeffs().setZero();
    const bitvo::PoseResult r = bitvo::optimize_pose(p, xn, bad, o);
    REQUIRE(r.status == bitvo::PoseStatus::InvalidInput);
    REQUIRE(r.inlier.size() == p.size());
  }
  SECTION("too few points") {
    p.resize(o.min_inliers - 1);
    xn.resize(o.min_inliers - 1);
    REQUIRE(bitvo::optimize_pose(p, xn, prior, o).status == bitvo::PoseStatus::TooFewPoints);
    REQUIRE(bitvo::optimize_pose({}, {}, prior, o).status == bitvo::PoseStatus::TooFewPoints);
  }
  SECTION("every point behind the prior") {
    bitvo::SE3 flipped = prior;
    flipped.q = prior.q * bitvo::exp_so3(Eigen::Vector3d(0, M_PI, 0));
    REQUIRE(bitvo::optimize_pose(p, xn, flipped, o).status == bitvo::PoseStatus::TooFewPoints);
  }
  SECTION("one point seen many times: the pose is not observable") {
    const std::vector<Eigen::Vector3d> same(30, p[0]);
    const std::vector<Eigen::Vector2d> same_xn(30, xn[0]);
    const bitvo::PoseResult res = bitvo::optimize_pose(same, same_xn, prior, o);
    REQUIRE(res.status == bitvo::PoseStatus::Degenerate);
    REQUIRE(res.covariance == Mat6::Zero());
    REQUIRE(res.T_v_c.p.allFinite());
    REQUIRE(res.T_v_c.q.coeffs().allFinite());
  }
  SECTION("invalid options throw, naming the field") {
    auto throws_with = [&](bitvo::PoseOptions bad, const char* field) {
      try {
        bitvo::optimize_pose(p, xn, prior, bad);
      } catch (const std::invalid_argument& e) {
        return std::string(e.what()).find(field) != std::string::npos;
      }
      return false;
    };
    bitvo::PoseOptions b = o;
    b.fx = 0;
    REQUIRE(throws_with(b, "fx"));
    b = o;
    b.pixel_sigma_px = -1;
    REQUIRE(throws_with(b, "pixel_sigma_px"));
    b = o;
    b.huber_px = std::nan("");
    REQUIRE(throws_with(b, "huber_px"));
    b = o;
    b.max_iterations = 0;
    REQUIRE(throws_with(b, "max_iterations"));
    b = o;
    b.min_inliers = 2;
    REQUIRE(throws_with(b, "min_inliers"));
    b = o;
    b.outlier_chi2 = 0;
    REQUIRE(throws_with(b, "outlier_chi2"));
    REQUIRE_NOTHROW(o.validate());
  }
}

TEST_CASE("pose: optimize_pose time for 100, 200, 300 points", "[bitvo][pose]") {
  std::mt19937_64 rng(8);
  const bitvo::SE3 T = test_pose();
  bitvo::PoseOptions o;
  for (int n : {100, 200, 300}) {
    const auto p = make_points(T, n, rng);
    std::vector<double> wall_ms, cpu_ms;
    int iterations = 0, passes = 0;
    const int reps = 200;
    for (int rep = 0; rep < reps; ++rep) {
      const auto xn = observe(T, p, rng, 1.0);
      const bitvo::SE3 prior = perturb(T, rng, 1.0 * M_PI / 180.0, 0.02);  // a motion-model prior
      const auto t0 = std::chrono::steady_clock::now();
      const double c0 = thread_cpu_ms();
      const bitvo::PoseResult res = bitvo::optimize_pose(p, xn, prior, o);
      cpu_ms.push_back(thread_cpu_ms() - c0);
      wall_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      REQUIRE(res.status == bitvo::PoseStatus::Ok);
      iterations += res.iterations;
      passes += res.passes;
    }
    std::sort(wall_ms.begin(), wall_ms.end());
    std::sort(cpu_ms.begin(), cpu_ms.end());
    WARN("optimize_pose " << n << " points: median " << cpu_ms[reps / 2] << " ms CPU (90 % " << cpu_ms[reps * 9 / 10]
                          << "), " << wall_ms[reps / 2] << " ms wall; " << double(iterations) / reps
                          << " iterations, " << double(passes) / reps << " passes");
    // Well below 1 ms for 300 points; the bound is loose for a shared machine.
    REQUIRE(cpu_ms[reps / 2] < n / 300.0);
  }
}

// ---- bundle adjustment ----

namespace {

struct BAScene {
  std::vector<bitvo::BAKeyframe> kfs;
  std::vector<bitvo::BAPoint> pts;
  std::vector<bitvo::BAObservation> obs;
};

// 5 keyframes on a 0.8 m baseline looking roughly along +z, 200 points at 2-5 m
// seen by all of them; observations with pixel noise sigma_px.
BAScene make_ba_scene(std::mt19937_64& rng, double sigma_px) {
  BAScene s;
  for (int k = 0; k < 5; ++k) {
    bitvo::BAKeyframe kf;
    kf.T_v_c.p = Eigen::Vector3d(-0.4 + 0.2 * k, 0.05 * std::sin(k), 0.1 * k);
    kf.T_v_c.q = bitvo::exp_so3(Eigen::Vector3d(0.03 * k, -0.05 * k, 0.02));
    s.kfs.push_back(kf);
  }
  std::uniform_real_distribution<double> xy(-1.6, 1.6), z(2.0, 5.0);
  while (s.pts.size() < 200) {
    const Eigen::Vector3d pv(xy(rng), xy(rng), z(rng));
    bool visible = true;
    for (const auto& kf : s.kfs) {
      const Eigen::Vector2d x = project_xn(kf.T_v_c, pv);
      const double u = kFx * x.x() + kCx, v = kFy * x.y() + kCy;
      visible = visible && u > 0 && u < 255 && v > 0 && v < 255;
    }
    if (visible) s.pts.push_back({pv, false});
  }
  std::normal_distribution<double> n(0.0, 1.0);
  for (int k = 0; k < 5; ++k) {
    for (int i = 0; i < 200; ++i) {
      bitvo::BAObservation ob;
      ob.keyframe = k;
      ob.point = i;
      ob.xn = project_xn(s.kfs[k].T_v_c, s.pts[i].p_v) +
              Eigen::Vector2d(sigma_px * n(rng) / kFx, sigma_px * n(rng) / kFy);
      s.obs.push_back(ob);
    }
  }
  s.kfs[0].fixed = s.kfs[1].fixed = true;
  return s;
}

void perturb_scene(BAScene& s, std::mt19937_64& rng, double angle = 2.0 * M_PI / 180.0, double dist = 0.05,
                   double point_sigma = 0.05) {
  for (auto& kf : s.kfs)
    if (!kf.fixed) kf.T_v_c = perturb(kf.T_v_c, rng, angle, dist);
  for (auto& pt : s.pts) pt.p_v += gauss3(rng, point_sigma);
}

struct SceneError {
  double pose_p = 0, pose_theta = 0, point = 0;  // RMS
};

SceneError scene_error(const BAScene& est, const BAScene& truth) {
  SceneError e;
  int nk = 0;
  for (size_t k = 0; k < est.kfs.size(); ++k) {
    if (truth.kfs[k].fixed) continue;
    const Vec6 d = pose_error(est.kfs[k].T_v_c, truth.kfs[k].T_v_c);
    e.pose_p += d.head<3>().squaredNorm();
    e.pose_theta += d.tail<3>().squaredNorm();
    ++nk;
  }
  for (size_t i = 0; i < est.pts.size(); ++i) e.point += (est.pts[i].p_v - truth.pts[i].p_v).squaredNorm();
  e.pose_p = std::sqrt(e.pose_p / nk);
  e.pose_theta = std::sqrt(e.pose_theta / nk);
  e.point = std::sqrt(e.point / est.pts.size());
  return e;
}

}  // namespace

TEST_CASE("bundle adjustment: noise-free perturbed scene converges to the truth", "[bitvo][pose]") {
  std::mt19937_64 rng(21);
  const BAScene truth = make_ba_scene(rng, 0.0);
  bitvo::BAOptions o;
  o.max_iterations = 50;
  o.max_time_s = 10.0;
  o.function_tolerance = 1e-16;
  o.parameter_tolerance = 1e-14;
  for (auto solver : {bitvo::BALinearSolver::Native, bitvo::BALinearSolver::DenseSchur, bitvo::BALinearSolver::SparseSchur}) {
    BAScene s = truth;
    perturb_scene(s, rng);
    const SceneError e0 = scene_error(s, truth);
    REQUIRE(e0.point > 0.03);
    o.linear_solver = solver;
    const bitvo::BAResult res = bitvo::bundle_adjust(s.kfs, s.pts, s.obs, o);
    REQUIRE(res.status == bitvo::BAStatus::Ok);
    REQUIRE(res.scale_fixed);
    REQUIRE(res.used_observations == 1000);
    REQUIRE(res.outliers == 0);
    REQUIRE(res.final_cost < 1e-12 * res.initial_cost);
    const SceneError e = scene_error(s, truth);
    INFO("errors p " << e.pose_p << " theta " << e.pose_theta << " points " << e.point);
    REQUIRE(e.pose_p < 1e-8);
    REQUIRE(e.pose_theta < 1e-8);
    REQUIRE(e.point < 1e-8);
    // Fixed keyframes untouched, bit for bit.
    REQUIRE(s.kfs[0].T_v_c.p == truth.kfs[0].T_v_c.p);
    REQUIRE(s.kfs[1].T_v_c.q.coeffs() == truth.kfs[1].T_v_c.q.coeffs());
  }
}

TEST_CASE("bundle adjustment: with noise the cost drops, errors shrink, outliers are flagged", "[bitvo][pose]") {
  std::mt19937_64 rng(33);
  const BAScene truth = make_ba_scene(rng, 1.0);
  // Gross outliers in 2 % of the observations (each in one view of its point:
  // the stride does not divide the 200 points per keyframe).
  BAScene noisy = truth;
  std::vector<uint8_t> bad(noisy.obs.size(), 0);
  for (size_t j = 7; j < noisy.obs.size(); j += 51) {
    noisy.obs[j].xn += Eigen::Vector2d(20.0 / kFx, -15.0 / kFy);
    bad[j] = 1;
  }
  // The minimum near the truth: BA started at the truth, run to convergence.
  bitvo::BAOptions tight;
  tight.max_iterations = 100;
  tight.max_time_s = 10.0;
  tight.function_tolerance = 1e-14;
  tight.parameter_tolerance = 1e-12;
  BAScene best = noisy;
  const bitvo::BAResult rb = bitvo::bundle_adjust(best.kfs, best.pts, best.obs, tight);
  REQUIRE(rb.status == bitvo::BAStatus::Ok);

  BAScene s = noisy;
  perturb_scene(s, rng, 3.0 * M_PI / 180.0, 0.15, 0.3);
  const SceneError e0 = scene_error(s, truth);
  bitvo::BAOptions o;
  o.max_time_s = 1.0;  // the 10-iteration budget, not the clock, on a loaded machine
  const auto t0 = std::chrono::steady_clock::now();
  const bitvo::BAResult res = bitvo::bundle_adjust(s.kfs, s.pts, s.obs, o);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  REQUIRE((res.status == bitvo::BAStatus::Ok || res.status == bitvo::BAStatus::BudgetReached));
  REQUIRE(res.final_cost < 0.05 * res.initial_cost);
  REQUIRE(res.final_cost < 1.001 * rb.final_cost);
  const SceneError e = scene_error(s, truth), eb = scene_error(best, truth), d = scene_error(s, best);
  INFO("to truth before: p " << e0.pose_p << " theta " << e0.pose_theta << " points " << e0.point << "; after: p "
                             << e.pose_p << " theta " << e.pose_theta << " points " << e.point << "; at the minimum: p "
                             << eb.pose_p << " theta " << eb.pose_theta << " points " << eb.point
                             << "; to the minimum: p " << d.pose_p << " theta " << d.pose_theta << " points "
                             << d.point << "; rms " << res.initial_rms_px << " -> " << res.final_rms_px);
  REQUIRE(e.pose_p < 0.25 * e0.pose_p);
  REQUIRE(e.pose_theta < 0.25 * e0.pose_theta);
  REQUIRE(e.point < 0.5 * e0.point);
  // Within the budget it gets (close to) the minimum the truth leads to.
  REQUIRE(d.pose_p < 0.05 * e0.pose_p);
  REQUIRE(d.point < 0.05 * e0.point);
  REQUIRE(res.initial_rms_px > 10.0);
  REQUIRE(res.final_rms_px < 4.5);  // the 20 outliers of 25 px included: about 3.8
  int flagged_bad = 0, flagged_good = 0, n_bad = 0;
  for (size_t j = 0; j < bad.size(); ++j) {
    n_bad += bad[j];
    if (res.outlier[j]) (bad[j] ? flagged_bad : flagged_good) += 1;
  }
  REQUIRE(flagged_bad == n_bad);
  REQUIRE(flagged_good < 0.1 * (bad.size() - n_bad));
  WARN("bundle_adjust 5 kf x 200 points (1000 obs): " << ms << " ms, solver " << 1e3 * res.time_s << " ms, "
                                                      << res.iterations << " iterations, cost " << res.initial_cost
                                                      << " -> " << res.final_cost);
}

TEST_CASE("bundle adjustment: time for 5 keyframes x 200 points, and the time budget", "[bitvo][pose]") {
  std::mt19937_64 rng(55);
  const BAScene truth = make_ba_scene(rng, 1.0);
  for (auto solver : {bitvo::BALinearSolver::Native, bitvo::BALinearSolver::DenseSchur, bitvo::BALinearSolver::SparseSchur}) {
    bitvo::BAOptions o;
    o.linear_solver = solver;
    o.max_time_s = 1.0;  // measure the iterations, not the budget
    std::vector<double> cpu, per_it;
    int its = 0, ok = 0;
    const int reps = 10;
    for (int rep = 0; rep < reps; ++rep) {
      BAScene s = truth;
      perturb_scene(s, rng, 1.0 * M_PI / 180.0, 0.02, 0.02);  // a typical local-BA start
      const double c0 = thread_cpu_ms();
      const bitvo::BAResult res = bitvo::bundle_adjust(s.kfs, s.pts, s.obs, o);
      cpu.push_back(thread_cpu_ms() - c0);
      REQUIRE((res.status == bitvo::BAStatus::Ok || res.status == bitvo::BAStatus::BudgetReached));
      REQUIRE(res.final_cost < res.initial_cost);
      ok += res.status == bitvo::BAStatus::Ok ? 1 : 0;
      its += res.iterations;
      per_it.push_back(cpu.back() / std::max(1, res.iterations));
    }
    std::sort(cpu.begin(), cpu.end());
    std::sort(per_it.begin(), per_it.end());
    const char* name = solver == bitvo::BALinearSolver::Native       ? "native"
                       : solver == bitvo::BALinearSolver::DenseSchur ? "DENSE_SCHUR"
                                                                     : "SPARSE_SCHUR";
    WARN("bundle_adjust 5 kf x 200 points, " << name << ": median " << cpu[reps / 2] << " ms CPU, "
                                             << double(its) / reps << " iterations (" << per_it[reps / 2]
                                             << " ms each), converged " << ok << "/" << reps);
    REQUIRE(cpu[reps / 2] < 40.0);  // loose: a few ms expected
  }
  // A tiny budget stops early but still returns a usable, improved state.
  BAScene s = truth;
  perturb_scene(s, rng, 3.0 * M_PI / 180.0, 0.15, 0.3);
  bitvo::BAOptions o;
  o.max_time_s = 1e-5;
  o.max_iterations = 100;
  const bitvo::BAResult res = bitvo::bundle_adjust(s.kfs, s.pts, s.obs, o);
  REQUIRE(res.status == bitvo::BAStatus::BudgetReached);
  REQUIRE(res.iterations < 100);
  REQUIRE(res.final_cost <= res.initial_cost);
  for (const auto& kf : s.kfs) REQUIRE(kf.T_v_c.q.coeffs().allFinite());
}

TEST_CASE("bundle adjustment: the native solver takes Ceres' steps", "[bitvo][pose]") {
  // Same problem, same start, the same budget of iterations: the native
  // Levenberg-Marquardt takes Ceres' DENSE_SCHUR steps (same tangent, scaling,
  // damping and trust-region rules), so both agree to rounding after every
  // iteration. Huber is active (outliers),
  // three points are fixed, one point is seen by the fixed keyframes only.
  std::mt19937_64 rng(77);
  BAScene truth = make_ba_scene(rng, 1.0);
  for (size_t j = 5; j < truth.obs.size(); j += 37) truth.obs[j].xn += Eigen::Vector2d(12.0 / kFx, 9.0 / kFy);
  for (int i = 0; i < 3; ++i) truth.pts[static_cast<size_t>(i)].fixed = true;
  truth.pts.push_back({truth.kfs[0].T_v_c * Eigen::Vector3d(0.2, -0.1, 3.0), false});
  for (int k = 0; k < 2; ++k)
    truth.obs.push_back({k, 200, project_xn(truth.kfs[static_cast<size_t>(k)].T_v_c, truth.pts[200].p_v)});
  // A point at 100 m that starts at 1.5 m on the same ray of keyframe 0: as it
  // recedes its Jacobian shrinks, so its scaled 3x3 block becomes positive
  // definite with a tiny determinant.
  const Eigen::Vector3d far_c(0.5, 0.3, 100.0);
  truth.pts.push_back({truth.kfs[0].T_v_c * far_c, false});
  for (int k = 0; k < 5; ++k)
    truth.obs.push_back({k, 201, project_xn(truth.kfs[static_cast<size_t>(k)].T_v_c, truth.pts[201].p_v)});
  BAScene start = truth;
  perturb_scene(start, rng, 1.5 * M_PI / 180.0, 0.05, 0.1);
  for (int i = 0; i < 3; ++i) start.pts[static_cast<size_t>(i)] = truth.pts[static_cast<size_t>(i)];
  start.pts[201].p_v = truth.kfs[0].T_v_c * (far_c * (1.5 / 100.0));
  // Budgets of 1 to 10 iterations stop both on the budget; 100 lets both
  // converge, where the far point's ill-conditioned depth may move the last
  // tolerance test by an iteration and the result by more than rounding.
  for (int iters : {1, 2, 3, 5, 10, 100}) {
    const bool to_convergence = iters == 100;
    bitvo::BAOptions o;
    o.max_iterations = iters;
    o.max_time_s = 30;
    o.function_tolerance = 1e-15;
    o.parameter_tolerance = 1e-14;
    BAScene a = start, b = start;
    o.linear_solver = bitvo::BALinearSolver::Native;
    const bitvo::BAResult ra = bitvo::bundle_adjust(a.kfs, a.pts, a.obs, o);
    o.linear_solver = bitvo::BALinearSolver::DenseSchur;
    const bitvo::BAResult rb = bitvo::bundle_adjust(b.kfs, b.pts, b.obs, o);
    const SceneError moved = scene_error(b, start), apart = scene_error(a, b);
    INFO(iters << " iterations: native " << ra.iterations << ", cost " << ra.initial_cost << " -> " << ra.final_cost
               << "; Ceres " << rb.iterations << ", cost " << rb.initial_cost << " -> " << rb.final_cost
               << "; apart p " << apart.pose_p << " theta " << apart.pose_theta << " points " << apart.point
               << " (Ceres moved p " << moved.pose_p << " theta " << moved.pose_theta << " points " << moved.point
               << ")");
    REQUIRE(ra.status == (to_convergence ? bitvo::BAStatus::Ok : bitvo::BAStatus::BudgetReached));
    REQUIRE(rb.status == ra.status);
    REQUIRE(std::abs(ra.iterations - rb.iterations) <= (to_convergence ? 2 : 0));
    REQUIRE(ra.used_observations == rb.used_observations);
    REQUIRE(std::abs(ra.initial_cost - rb.initial_cost) <= 1e-12 * rb.initial_cost);
    REQUIRE(std::abs(ra.final_cost - rb.final_cost) <= 1e-9 * rb.final_cost);
    REQUIRE(ra.final_cost < 0.2 * ra.initial_cost);
    const double tol = to_convergence ? 1e-6 : 1e-9;
    REQUIRE(apart.pose_p <= tol * moved.pose_p);
    REQUIRE(apart.pose_theta <= tol * moved.pose_theta);
    REQUIRE(apart.point <= tol * moved.point);
    REQUIRE(ra.outliers == rb.outliers);
    // Fixed blocks stay bit for bit.
    for (int i = 0; i < 3; ++i) REQUIRE(a.pts[static_cast<size_t>(i)].p_v == start.pts[static_cast<size_t>(i)].p_v);
    REQUIRE(a.kfs[0].T_v_c.p == start.kfs[0].T_v_c.p);
  }
}

TEST_CASE("bundle adjustment: bad input gives a status and changes nothing", "[bitvo][pose]") {
  std::mt19937_64 rng(44);
  BAScene s = make_ba_scene(rng, 1.0);
  perturb_scene(s, rng);
  const BAScene before = s;
  bitvo::BAOptions o;
  // Bad input, not the time budget, is tested here: the default 20 ms would
  // stop a sanitizer build on a loaded machine before its first iteration.
  o.max_time_s = 30;
  auto unchanged = [&]() {
    for (size_t k = 0; k < s.kfs.size(); ++k)
      if (s.kfs[k].T_v_c.p != before.kfs[k].T_v_c.p || s.kfs[k].T_v_c.q.coeffs() != before.kfs[k].T_v_c.q.coeffs()) return false;
    for (size_t i = 0; i < s.pts.size(); ++i)
      if (s.pts[i].p_v != before.pts[i].p_v) return false;
    return true;
  };
  SECTION("observation indices out of range") {
    for (auto [k, i] : {std::pair{5, 0}, std::pair{-1, 0}, std::pair{0, 200}, std::pair{0, -3}}) {
      auto obs = s.obs;
      obs[17].keyframe = k;
      obs[17].point = i;
      const bitvo::BAResult res = bitvo::bundle_adjust(s.kfs, s.pts, obs, o);
      REQUIRE(res.status == bitvo::BAStatus::InvalidObservation);
      REQUIRE(res.outlier.size() == obs.size());
      REQUIRE(unchanged());
    }
  }
  SECTION("non-finite values") {
    auto obs = s.obs;
    obs[3].xn.x() = std::nan("");
    REQUIRE(bitvo::bundle_adjust(s.kfs, s.pts, obs, o).status == bitvo::BAStatus::InvalidInput);
    auto pts = s.pts;
    pts[5].p_v.z() = std::numeric_limits<double>::infinity();
    REQUIRE(bitvo::bundle_adjust(s.kfs, pts, s.obs, o).status == bitvo::BAStatus::InvalidInput);
    auto kfs = s.kfs;
    kfs[3].T_v_c.q.coeffs().setZero();
    REQUIRE(bitvo::bundle_adjust(kfs, s.pts, s.obs, o).status == bitvo::BAStatus::InvalidInput);
    REQUIRE(unchanged());
  }
  SECTION("no gauge") {
    for (auto& kf : s.kfs) kf.fixed = false;
    REQUIRE(bitvo::bundle_adjust(s.kfs, s.pts, s.obs, o).status == bitvo::BAStatus::NoGauge);
    REQUIRE(unchanged());
  }
  SECTION("one fixed keyframe: solved, scale not fixed") {
    s.kfs[1].fixed = false;
    const bitvo::BAResult res = bitvo::bundle_adjust(s.kfs, s.pts, s.obs, o);
    REQUIRE((res.status == bitvo::BAStatus::Ok || res.status == bitvo::BAStatus::BudgetReached));
    REQUIRE_FALSE(res.scale_fixed);
    REQUIRE(res.final_cost < res.initial_cost);
  }
  SECTION("points behind a camera and single-view points stay out") {
    auto obs = s.obs;
    auto pts = s.pts;
    pts.push_back({s.kfs[2].T_v_c * Eigen::Vector3d(0.1, 0.1, -2.0), false});  // behind keyframe 2 and the others
    pts.push_back({s.kfs[2].T_v_c * Eigen::Vector3d(0.1, 0.1, 2.0), false});   // seen once
    obs.push_back({2, 200, Eigen::Vector2d(0.05, 0.05)});
    obs.push_back({3, 200, Eigen::Vector2d(0.05, 0.05)});
    obs.push_back({2, 201, Eigen::Vector2d(0.05, 0.05)});
    const Eigen::Vector3d lonely = pts[201].p_v;
    const bitvo::BAResult res = bitvo::bundle_adjust(s.kfs, pts, obs, o);
    REQUIRE((res.status == bitvo::BAStatus::Ok || res.status == bitvo::BAStatus::BudgetReached));
    REQUIRE(res.used_observations == 1000);
    REQUIRE(res.outlier[1000] == 1);
    REQUIRE(res.outlier[1001] == 1);
    REQUIRE(pts[201].p_v == lonely);
    for (const auto& kf : s.kfs) REQUIRE(kf.T_v_c.p.allFinite());
  }
  SECTION("motion-only, structure-only and empty problems") {
    for (auto& pt : s.pts) pt.fixed = true;  // motion only: no Schur elimination
    bitvo::BAResult res = bitvo::bundle_adjust(s.kfs, s.pts, s.obs, o);
    REQUIRE((res.status == bitvo::BAStatus::Ok || res.status == bitvo::BAStatus::BudgetReached));
    REQUIRE(res.final_cost < res.initial_cost);
    for (size_t i = 0; i < s.pts.size(); ++i) REQUIRE(s.pts[i].p_v == before.pts[i].p_v);
    BAScene t = before;
    for (auto& kf : t.kfs) kf.fixed = true;  // structure only
    res = bitvo::bundle_adjust(t.kfs, t.pts, t.obs, o);
    REQUIRE((res.status == bitvo::BAStatus::Ok || res.status == bitvo::BAStatus::BudgetReached));
    REQUIRE(res.final_cost < res.initial_cost);
    REQUIRE(res.scale_fixed);
    res = bitvo::bundle_adjust(t.kfs, t.pts, {}, o);
    REQUIRE(res.status == bitvo::BAStatus::Ok);
    REQUIRE(res.used_observations == 0);
  }
  SECTION("invalid options throw, naming the field") {
    bitvo::BAOptions b = o;
    b.max_time_s = 0;
    REQUIRE_THROWS_WITH(bitvo::bundle_adjust(s.kfs, s.pts, s.obs, b), Catch::Contains("max_time_s"));
    b = o;
    b.fy = -2;
    REQUIRE_THROWS_WITH(bitvo::bundle_adjust(s.kfs, s.pts, s.obs, b), Catch::Contains("fy"));
    b = o;
    b.max_iterations = 0;
    REQUIRE_THROWS_WITH(bitvo::bundle_adjust(s.kfs, s.pts, s.obs, b), Catch::Contains("max_iterations"));
    REQUIRE(unchanged());
  }
}
