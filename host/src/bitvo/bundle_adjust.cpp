// Local bundle adjustment of BIT-VO (bitvo/bundle_adjust.hpp).
//
// Conventions: the header and bitvo/types.hpp. Quaternion arrays are (x, y, z, w);
// the residual and its Jacobians are whitened_reprojection (Ceres' cost) and
// reprojection_residual_rt (the native solver), both in pose_optimizer.cpp and
// shared with the tracker, so every path optimises exactly the same cost.
#include "bitvo/bundle_adjust.hpp"

#include <ceres/loss_function.h>
#include <ceres/manifold.h>
#include <ceres/ordered_groups.h>
#include <ceres/problem.h>
#include <ceres/sized_cost_function.h>
#include <ceres/solver.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <deque>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

#include "bitvo/pose_optimizer.hpp"

namespace bitvo {

namespace {

void require(bool ok, const char* field, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("BAOptions: ") + field + " " + what);
}

using Quat = std::array<double, 4>;  // x y z w
using Vec3 = std::array<double, 3>;

// Whitened reprojection residual of one observation; parameters q_v_c (4,
// x y z w), p_v_c (3), p_v (3); fails (Ceres rejects the step) if behind.
class BAReprojectionCost final : public ceres::SizedCostFunction<2, 4, 3, 3> {
 public:
  BAReprojectionCost(const Eigen::Vector2d& xn, double fx_w, double fy_w, double min_depth)
      : xn_(xn), fx_w_(fx_w), fy_w_(fy_w), min_depth_(min_depth) {}
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    return whitened_reprojection(parameters[0], parameters[1], parameters[2], xn_, fx_w_, fy_w_, min_depth_,
                                 residuals, jacobians ? jacobians[0] : nullptr, jacobians ? jacobians[1] : nullptr,
                                 jacobians ? jacobians[2] : nullptr);
  }

 private:
  Eigen::Vector2d xn_;
  double fx_w_, fy_w_;  // fx / sigma, fy / sigma
  double min_depth_;
};

// Keyframe parameters interleaved in one buffer (q_0 p_0 q_1 p_1 ...):
// Ceres orders blocks of a group by address, so one allocation keeps the
// elimination order, and the result, the same from run to run.
struct KfParams {
  Quat q;
  Vec3 p;
};

// Whitened residuals of observations at the keyframes' parameters as they are
// now (R^T computed once per keyframe); false if behind the camera.
class ObsResiduals {
 public:
  ObsResiduals(const std::vector<KfParams>& kpar, double fx_w, double fy_w, double min_depth)
      : fx_w_(fx_w), fy_w_(fy_w), min_depth_(min_depth) {
    for (const KfParams& k : kpar) {
      Rt_.push_back(Eigen::Quaterniond(k.q[3], k.q[0], k.q[1], k.q[2]).normalized().toRotationMatrix().transpose());
      p_.emplace_back(k.p[0], k.p[1], k.p[2]);
    }
  }
  bool operator()(const BAObservation& ob, const Vec3& x, Eigen::Vector2d* r) const {
    const size_t k = static_cast<size_t>(ob.keyframe);
    return reprojection_residual_rt(Rt_[k], p_[k], Eigen::Vector3d(x[0], x[1], x[2]), ob.xn, fx_w_, fy_w_, min_depth_, r);
  }

 private:
  std::vector<Eigen::Matrix3d> Rt_;
  std::vector<Eigen::Vector3d> p_;
  double fx_w_, fy_w_, min_depth_;
};

// What the problem is, after the selection of bundle_adjust(): the
// observations taking part (use) and the blocks they touch.
struct Selection {
  const std::vector<BAKeyframe>& kfs;
  const std::vector<BAPoint>& pts;
  const std::vector<BAObservation>& obs;
  const std::vector<uint8_t>& use;
  const std::vector<uint8_t>& kf_used;
  const std::vector<uint8_t>& pt_used;
};

struct SolveOutcome {
  bool usable = false;    // false: nothing to write back (SolverFailed)
  bool converged = false;  // a tolerance was met (else the iteration or time budget)
  double initial_cost = 0, final_cost = 0, time_s = 0;
  int iterations = 0;
};

// The native solver: Levenberg-Marquardt with the points eliminated by the
// Schur complement and the reduced camera system solved by a dense Cholesky
// factorisation. It takes the steps Ceres takes with the options solve_ceres()
// gives it, to rounding (tests/test_bitvo_pose.cpp checks it iteration by
// iteration): the same tangent (p_v_c + dp; q = Exp(2 delta) * q_hat, as
// EigenQuaternionManifold), Jacobi column scaling fixed at the first
// iteration, damping diag(Js^T Js) / radius clamped to [1e-6, 1e32], radius
// 1e4 at the start, step quality rho = actual / model decrease, success above
// 1e-3 (radius / max(1/3, 1 - (2 rho - 1)^3), the factor back to 2), else the
// radius divided by a factor that doubles; the parameter, function and
// gradient (1e-10) tolerances end it, as do the iteration and time budgets; a
// step with a non-positive model decrease or a system that is not positive
// definite is invalid, and 5 in a row fail the solve. Huber is applied as
// Ceres' corrector does when rho'' <= 0: residual and Jacobian times
// sqrt(rho'). Why: at 12 keyframes and 2,000 points Ceres' per-block
// bookkeeping took two thirds of its time (docs/performance.md).
SolveOutcome solve_native(const Selection& sel, std::vector<KfParams>& kpar, std::vector<Vec3>& pp, double fx_w,
                          double fy_w, const BAOptions& o) {
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  SolveOutcome out;
  const size_t nk = sel.kfs.size(), np = sel.pts.size(), no = sel.obs.size();
  std::vector<int> kcol(nk, -1), pcol(np, -1);
  int nf = 0, npf = 0;
  for (size_t k = 0; k < nk; ++k)
    if (sel.kf_used[k] && !sel.kfs[k].fixed) kcol[k] = nf++;
  for (size_t i = 0; i < np; ++i)
    if (sel.pt_used[i] && !sel.pts[i].fixed) pcol[i] = npf++;

  // Residuals on free blocks only; the others are a constant (Ceres' fixed cost).
  struct Row {
    int kf, pt, kc, pc;  // keyframe, point, and their column blocks (-1: fixed)
    Eigen::Vector2d xn;
  };
  std::vector<Row> rows, fixed_rows;
  for (size_t j = 0; j < no; ++j) {
    if (!sel.use[j]) continue;
    const auto& ob = sel.obs[j];
    const Row r{ob.keyframe, ob.point, kcol[static_cast<size_t>(ob.keyframe)], pcol[static_cast<size_t>(ob.point)], ob.xn};
    (r.kc < 0 && r.pc < 0 ? fixed_rows : rows).push_back(r);
  }
  // Rows of each free point, contiguous (CSR).
  std::vector<int> pstart(static_cast<size_t>(npf) + 1, 0), prow(rows.size());
  for (const Row& r : rows)
    if (r.pc >= 0) ++pstart[static_cast<size_t>(r.pc) + 1];
  for (int c = 0; c < npf; ++c) pstart[static_cast<size_t>(c) + 1] += pstart[static_cast<size_t>(c)];
  {
    std::vector<int> fill(pstart.begin(), pstart.end() - 1);
    for (size_t j = 0; j < rows.size(); ++j)
      if (rows[j].pc >= 0) prow[static_cast<size_t>(fill[static_cast<size_t>(rows[j].pc)]++)] = static_cast<int>(j);
  }

  // State: the free blocks as Eigen types (fixed ones read from kpar / pp).
  struct State {
    std::vector<Eigen::Quaterniond> q;
    std::vector<Eigen::Vector3d> p, x;
  };
  State cur;
  cur.q.resize(nk);
  cur.p.resize(nk);
  cur.x.resize(np);
  for (size_t k = 0; k < nk; ++k) {
    cur.q[k] = Eigen::Quaterniond(kpar[k].q[3], kpar[k].q[0], kpar[k].q[1], kpar[k].q[2]).normalized();
    cur.p[k] = Eigen::Vector3d(kpar[k].p[0], kpar[k].p[1], kpar[k].p[2]);
  }
  for (size_t i = 0; i < np; ++i) cur.x[i] = Eigen::Vector3d(pp[i][0], pp[i][1], pp[i][2]);

  const double a = o.huber_px / o.pixel_sigma_px, a2 = a * a;
  // Ceres' HuberLoss on s = |r|^2: adds rho(s) / 2 to *cost, returns sqrt(rho'(s)).
  const auto huber = [a, a2](const Eigen::Vector2d& r, double* cost) {
    const double sq = r.squaredNorm();
    if (sq <= a2) {
      *cost += 0.5 * sq;
      return 1.0;
    }
    const double n = std::sqrt(sq);
    *cost += 0.5 * (2.0 * a * n - a2);
    return std::sqrt(a / n);
  };
  std::vector<Eigen::Matrix3d> Rt(nk);
  const auto set_rotations = [&](const State& st) {
    for (size_t k = 0; k < nk; ++k)
      if (sel.kf_used[k]) Rt[k] = st.q[k].toRotationMatrix().transpose();
  };
  // The cost of a list of rows at st; false if a point is behind its camera.
  const auto cost_of = [&](const std::vector<Row>& list, const State& st, double* cost) {
    set_rotations(st);
    *cost = 0;
    for (const Row& rw : list) {
      Eigen::Vector2d r;
      const size_t k = static_cast<size_t>(rw.kf), i = static_cast<size_t>(rw.pt);
      if (!reprojection_residual_rt(Rt[k], st.p[k], st.x[i], rw.xn, fx_w, fy_w, o.min_depth, &r)) return false;
      huber(r, cost);
    }
    return std::isfinite(*cost);
  };
  // The rows' robustified residuals and Jacobians at st, and their cost.
  std::vector<Eigen::Vector2d> res(rows.size());
  std::vector<Eigen::Matrix<double, 2, 6>> Jc(rows.size());
  std::vector<Eigen::Matrix<double, 2, 3>> Jp(rows.size());
  const auto linearise = [&](const State& st, double* cost) {
    set_rotations(st);
    *cost = 0;
    for (size_t j = 0; j < rows.size(); ++j) {
      const Row& rw = rows[j];
      const size_t k = static_cast<size_t>(rw.kf), i = static_cast<size_t>(rw.pt);
      if (!reprojection_residual_rt(Rt[k], st.p[k], st.x[i], rw.xn, fx_w, fy_w, o.min_depth, &res[j], &Jc[j], &Jp[j]))
        return false;
      const double w = huber(res[j], cost);
      res[j] *= w;
      Jc[j].leftCols<3>() *= w;
      Jc[j].rightCols<3>() = Jc[j].rightCols<3>() * (2.0 * w * Rt[k]);  // to Ceres' tangent: dtheta = 2 R^T delta
      Jp[j] *= w;
    }
    return std::isfinite(*cost);
  };

  double fixed_cost = 0;
  double cost = 0;  // of the rows (Ceres' x_cost)
  if (!cost_of(fixed_rows, cur, &fixed_cost) || !linearise(cur, &cost)) return out;  // in front by construction
  out.initial_cost = out.final_cost = cost + fixed_cost;
  out.usable = true;
  if (rows.empty()) {
    out.converged = true;
    out.time_s = elapsed();
    return out;
  }

  const int ncam = 6 * nf;
  // Jacobi scaling of the columns, from the first Jacobian; the Jacobians are
  // kept scaled (Js = J diag(s)), so the step solved for is y = d / s.
  Eigen::VectorXd sc = Eigen::VectorXd::Zero(ncam), sp = Eigen::VectorXd::Zero(3 * npf);
  for (size_t j = 0; j < rows.size(); ++j) {
    if (rows[j].kc >= 0) sc.segment<6>(6 * rows[j].kc) += Jc[j].colwise().squaredNorm().transpose();
    if (rows[j].pc >= 0) sp.segment<3>(3 * rows[j].pc) += Jp[j].colwise().squaredNorm().transpose();
  }
  sc = (1.0 + sc.array().sqrt()).inverse().matrix();
  sp = (1.0 + sp.array().sqrt()).inverse().matrix();
  const auto scale_jacobians = [&] {
    for (size_t j = 0; j < rows.size(); ++j) {
      if (rows[j].kc >= 0) Jc[j] = Jc[j] * sc.segment<6>(6 * rows[j].kc).asDiagonal();
      if (rows[j].pc >= 0) Jp[j] = Jp[j] * sp.segment<3>(3 * rows[j].pc).asDiagonal();
    }
  };
  scale_jacobians();

  double radius = 1e4, decrease = 2.0;
  int invalid_in_a_row = 0;
  double x_norm = -1;  // as Ceres: unset until the first accepted step
  using Mat6 = Eigen::Matrix<double, 6, 6>;
  std::vector<Mat6> Sb(static_cast<size_t>(nf) * static_cast<size_t>(nf));  // S's 6x6 blocks, lower ones used
  Eigen::MatrixXd S = Eigen::MatrixXd::Zero(ncam, ncam);
  Eigen::VectorXd rhs(ncam), yc(ncam);
  // W = Jc^T Jp of one point's rows at a time: kept for all rows it would be
  // the largest buffer, and first touching its pages cost more than the
  // products (the back-substitution forms Jp^T (Jc y) instead).
  int max_point_rows = 0;
  for (int c = 0; c < npf; ++c)
    max_point_rows = std::max(max_point_rows, pstart[static_cast<size_t>(c) + 1] - pstart[static_cast<size_t>(c)]);
  std::vector<Eigen::Matrix<double, 6, 3>> W(static_cast<size_t>(max_point_rows));
  std::vector<Eigen::Matrix3d> Vinv(static_cast<size_t>(npf));
  std::vector<Eigen::Vector3d> bp(static_cast<size_t>(npf)), yp(static_cast<size_t>(npf));
  State cand = cur;
  bool gradient_small = false;
  for (int it = 1;; ++it) {
    // Ceres' checks after each iteration (the first: after the start).
    if (elapsed() >= o.max_time_s || it > o.max_iterations) break;
    if (gradient_small || radius <= 1e-32) {
      out.converged = true;
      break;
    }
    out.iterations = it;
    // Normal equations of the scaled Jacobian, damped, points eliminated; the
    // reduced system's lower 6x6 blocks are summed in fixed-size matrices
    // (vectorised) and copied into S at the end.
    for (auto& B : Sb) B.setZero();
    rhs.setZero();
    const auto block = [&](int ka, int kb) -> Mat6& { return Sb[static_cast<size_t>(ka * nf + kb)]; };
    for (size_t j = 0; j < rows.size(); ++j) {
      const int kc = rows[j].kc;
      if (kc < 0) continue;
      block(kc, kc).noalias() += Jc[j].transpose() * Jc[j];
      rhs.segment<6>(6 * kc).noalias() += Jc[j].transpose() * res[j];
    }
    const auto damp = [&](double d) { return std::clamp(d, 1e-6, 1e32) / radius; };
    for (int k = 0; k < nf; ++k)
      for (int d = 0; d < 6; ++d) block(k, k)(d, d) += damp(block(k, k)(d, d));
    bool valid = true;
    for (int c = 0; c < npf && valid; ++c) {
      Eigen::Matrix3d V = Eigen::Matrix3d::Zero();
      Eigen::Vector3d b = Eigen::Vector3d::Zero();
      const int r0 = pstart[static_cast<size_t>(c)], r1 = pstart[static_cast<size_t>(c) + 1];
      for (int t = r0; t < r1; ++t) {
        const size_t j = static_cast<size_t>(prow[static_cast<size_t>(t)]);
        V.noalias() += Jp[j].transpose() * Jp[j];
        b.noalias() += Jp[j].transpose() * res[j];
        if (rows[j].kc >= 0) W[static_cast<size_t>(t - r0)].noalias() = Jc[j].transpose() * Jp[j];
      }
      for (int d = 0; d < 3; ++d) V(d, d) += damp(V(d, d));
      // Cholesky, as Ceres inverts its e-blocks (a determinant test would
      // refuse the tiny but positive definite blocks of far points).
      const Eigen::LLT<Eigen::Matrix3d> llt_v(V);
      if (llt_v.info() == Eigen::Success) Vinv[static_cast<size_t>(c)] = llt_v.solve(Eigen::Matrix3d::Identity());
      if (llt_v.info() != Eigen::Success || !Vinv[static_cast<size_t>(c)].allFinite()) {
        valid = false;
        break;
      }
      const Eigen::Matrix3d& Vi = Vinv[static_cast<size_t>(c)];
      bp[static_cast<size_t>(c)] = b;
      for (int t = r0; t < r1; ++t) {
        const int ka = rows[static_cast<size_t>(prow[static_cast<size_t>(t)])].kc;
        if (ka < 0) continue;
        const Eigen::Matrix<double, 6, 3> T = W[static_cast<size_t>(t - r0)] * Vi;
        rhs.segment<6>(6 * ka).noalias() -= T * b;
        for (int u = r0; u < r1; ++u) {
          const int kb = rows[static_cast<size_t>(prow[static_cast<size_t>(u)])].kc;
          if (kb < 0 || kb > ka) continue;
          block(ka, kb).noalias() -= T * W[static_cast<size_t>(u - r0)].transpose();
        }
      }
    }
    if (valid && ncam > 0) {
      for (int ka = 0; ka < nf; ++ka)
        for (int kb = 0; kb <= ka; ++kb) S.block<6, 6>(6 * ka, 6 * kb) = block(ka, kb);
      const Eigen::LLT<Eigen::MatrixXd, Eigen::Lower> llt(S);
      valid = llt.info() == Eigen::Success;
      if (valid) yc = llt.solve(-rhs);
      valid = valid && yc.allFinite();
    }
    double model_change = 0;
    if (valid) {
      for (int c = 0; c < npf; ++c) {
        Eigen::Vector3d b = bp[static_cast<size_t>(c)];
        for (int t = pstart[static_cast<size_t>(c)]; t < pstart[static_cast<size_t>(c) + 1]; ++t) {
          const size_t j = static_cast<size_t>(prow[static_cast<size_t>(t)]);
          if (rows[j].kc >= 0) b.noalias() += Jp[j].transpose() * (Jc[j] * yc.segment<6>(6 * rows[j].kc));
        }
        yp[static_cast<size_t>(c)] = -(Vinv[static_cast<size_t>(c)] * b);
      }
      // The model's decrease -(Js y).(f + Js y / 2).
      for (size_t j = 0; j < rows.size(); ++j) {
        Eigen::Vector2d m = Eigen::Vector2d::Zero();
        if (rows[j].kc >= 0) m.noalias() += Jc[j] * yc.segment<6>(6 * rows[j].kc);
        if (rows[j].pc >= 0) m.noalias() += Jp[j] * yp[static_cast<size_t>(rows[j].pc)];
        model_change -= m.dot(res[j] + 0.5 * m);
      }
      valid = model_change > 0 && std::isfinite(model_change);
    }
    if (!valid) {
      if (++invalid_in_a_row >= 5) {
        out.usable = false;
        return out;
      }
      radius /= decrease;
      decrease *= 2;
      continue;
    }
    invalid_in_a_row = 0;
    // The candidate, d = s y, and its cost (infinite if a point falls behind a camera).
    double step2 = 0;
    for (size_t k = 0; k < nk; ++k) {
      const int c = kcol[k];
      if (c < 0) continue;
      const Eigen::Matrix<double, 6, 1> d = yc.segment<6>(6 * c).cwiseProduct(sc.segment<6>(6 * c));
      cand.p[k] = cur.p[k] + d.head<3>();
      cand.q[k] = (exp_so3(2.0 * d.tail<3>()) * cur.q[k]).normalized();  // Ceres' EigenQuaternionManifold::Plus
      step2 += (cand.p[k] - cur.p[k]).squaredNorm() + (cand.q[k].coeffs() - cur.q[k].coeffs()).squaredNorm();
    }
    for (size_t i = 0; i < np; ++i) {
      const int c = pcol[i];
      if (c < 0) continue;
      const Eigen::Vector3d d = yp[static_cast<size_t>(c)].cwiseProduct(sp.segment<3>(3 * c));
      cand.x[i] = cur.x[i] + d;
      step2 += d.squaredNorm();
    }
    double cand_cost = 0;
    if (!cost_of(rows, cand, &cand_cost)) cand_cost = std::numeric_limits<double>::max();
    if (std::sqrt(step2) <= o.parameter_tolerance * (x_norm + o.parameter_tolerance) ||
        std::abs(cost - cand_cost) <= o.function_tolerance * cost) {
      out.converged = true;
      out.iterations = it - 1;  // Ceres does not count the iteration that converges
      break;
    }
    const double rho = (cost - cand_cost) / model_change;
    if (!(rho > 1e-3)) {
      radius /= decrease;
      decrease *= 2;
      continue;
    }
    std::swap(cur, cand);
    double new_cost = 0;
    if (!linearise(cur, &new_cost)) {
      out.usable = false;  // Ceres: a failed Jacobian evaluation is fatal
      return out;
    }
    scale_jacobians();
    cost = new_cost;
    x_norm = 0;
    for (size_t k = 0; k < nk; ++k)
      if (kcol[k] >= 0) x_norm += cur.p[k].squaredNorm() + cur.q[k].coeffs().squaredNorm();
    for (size_t i = 0; i < np; ++i)
      if (pcol[i] >= 0) x_norm += cur.x[i].squaredNorm();
    x_norm = std::sqrt(x_norm);
    out.final_cost = cost + fixed_cost;
    radius = std::min(1e16, radius / std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3)));
    decrease = 2.0;
    // Max-norm of the gradient J^T f = (Js^T f) / s.
    Eigen::VectorXd gc = Eigen::VectorXd::Zero(ncam), gp = Eigen::VectorXd::Zero(3 * npf);
    for (size_t j = 0; j < rows.size(); ++j) {
      if (rows[j].kc >= 0) gc.segment<6>(6 * rows[j].kc).noalias() += Jc[j].transpose() * res[j];
      if (rows[j].pc >= 0) gp.segment<3>(3 * rows[j].pc).noalias() += Jp[j].transpose() * res[j];
    }
    const double gmax = std::max(ncam > 0 ? gc.cwiseQuotient(sc).lpNorm<Eigen::Infinity>() : 0.0,
                                 npf > 0 ? gp.cwiseQuotient(sp).lpNorm<Eigen::Infinity>() : 0.0);
    gradient_small = gmax <= 1e-10;
  }
  for (size_t k = 0; k < nk; ++k) {
    if (kcol[k] < 0) continue;
    kpar[k].q = {cur.q[k].x(), cur.q[k].y(), cur.q[k].z(), cur.q[k].w()};
    kpar[k].p = {cur.p[k].x(), cur.p[k].y(), cur.p[k].z()};
  }
  for (size_t i = 0; i < np; ++i)
    if (pcol[i] >= 0) pp[i] = {cur.x[i].x(), cur.x[i].y(), cur.x[i].z()};
  out.time_s = elapsed();
  return out;
}

// Ceres' DENSE_SCHUR or SPARSE_SCHUR on the same problem (the reference the
// native solver is tested against).
SolveOutcome solve_ceres(const Selection& sel, std::vector<KfParams>& kpar, std::vector<Vec3>& pp, double fx_w,
                         double fy_w, const BAOptions& o, bool free_kf, bool free_pt,
                         ceres::LinearSolverType solver_type, ceres::SparseLinearAlgebraLibraryType sparse_lib) {
  const size_t nk = sel.kfs.size(), np = sel.pts.size(), no = sel.obs.size();
  ceres::Problem::Options po;
  po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  ceres::HuberLoss huber(o.huber_px / o.pixel_sigma_px);
  ceres::EigenQuaternionManifold quat_manifold;
  auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
  for (size_t i = 0; i < np; ++i) {
    if (!sel.pt_used[i]) continue;
    problem.AddParameterBlock(pp[i].data(), 3);
    if (sel.pts[i].fixed) problem.SetParameterBlockConstant(pp[i].data());
    ordering->AddElementToGroup(pp[i].data(), 0);  // eliminated first (Schur)
  }
  for (size_t k = 0; k < nk; ++k) {
    if (!sel.kf_used[k]) continue;
    problem.AddParameterBlock(kpar[k].q.data(), 4, &quat_manifold);
    problem.AddParameterBlock(kpar[k].p.data(), 3);
    if (sel.kfs[k].fixed) {
      problem.SetParameterBlockConstant(kpar[k].q.data());
      problem.SetParameterBlockConstant(kpar[k].p.data());
    }
    ordering->AddElementToGroup(kpar[k].q.data(), 1);
    ordering->AddElementToGroup(kpar[k].p.data(), 1);
  }
  std::deque<BAReprojectionCost> costs;  // stable addresses, not copyable
  for (size_t j = 0; j < no; ++j) {
    if (!sel.use[j]) continue;
    const auto& ob = sel.obs[j];
    costs.emplace_back(ob.xn, fx_w, fy_w, o.min_depth);
    problem.AddResidualBlock(&costs.back(), &huber, kpar[ob.keyframe].q.data(), kpar[ob.keyframe].p.data(), pp[ob.point].data());
  }

  ceres::Solver::Options so;
  // Schur needs blocks to eliminate and blocks to keep; motion- or
  // structure-only problems go to a normal-equation solver instead.
  if (free_pt && free_kf) {
    so.linear_solver_type = solver_type;
    so.linear_solver_ordering = ordering;
  } else {
    so.linear_solver_type = sparse_lib != ceres::NO_SPARSE ? ceres::SPARSE_NORMAL_CHOLESKY : ceres::DENSE_QR;
  }
  so.sparse_linear_algebra_library_type = sparse_lib;
  so.max_num_iterations = o.max_iterations;
  so.max_solver_time_in_seconds = o.max_time_s;
  so.function_tolerance = o.function_tolerance;
  so.parameter_tolerance = o.parameter_tolerance;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  bool finite = true;
  for (size_t k = 0; k < nk; ++k)
    finite = finite && Eigen::Map<const Eigen::Vector4d>(kpar[k].q.data()).allFinite() &&
             Eigen::Map<const Eigen::Vector3d>(kpar[k].p.data()).allFinite();
  for (size_t i = 0; i < np; ++i) finite = finite && Eigen::Map<const Eigen::Vector3d>(pp[i].data()).allFinite();
  SolveOutcome out;
  out.usable = summary.IsSolutionUsable() && finite;
  out.converged = summary.termination_type == ceres::CONVERGENCE;
  out.initial_cost = summary.initial_cost;
  out.final_cost = summary.final_cost;
  out.iterations = summary.iterations.empty() ? 0 : static_cast<int>(summary.iterations.size()) - 1;
  out.time_s = summary.total_time_in_seconds;
  return out;
}

}  // namespace

void BAOptions::validate() const {
  require(std::isfinite(fx) && fx > 0, "fx", "must be > 0 (px)");
  require(std::isfinite(fy) && fy > 0, "fy", "must be > 0 (px)");
  require(std::isfinite(pixel_sigma_px) && pixel_sigma_px > 0, "pixel_sigma_px", "must be > 0 (px)");
  require(std::isfinite(huber_px) && huber_px > 0, "huber_px", "must be > 0 (px)");
  require(max_iterations >= 1, "max_iterations", "must be >= 1");
  require(std::isfinite(max_time_s) && max_time_s > 0, "max_time_s", "must be > 0 (s)");
  require(std::isfinite(outlier_chi2) && outlier_chi2 > 0, "outlier_chi2", "must be > 0");
  require(std::isfinite(min_depth) && min_depth >= 0, "min_depth", "must be >= 0");
  require(std::isfinite(function_tolerance) && function_tolerance > 0, "function_tolerance", "must be > 0");
  require(std::isfinite(parameter_tolerance) && parameter_tolerance > 0, "parameter_tolerance", "must be > 0");
  require(linear_solver == BALinearSolver::Native || linear_solver == BALinearSolver::DenseSchur ||
              linear_solver == BALinearSolver::SparseSchur,
          "linear_solver", "must be Native, DenseSchur or SparseSchur");
}

BAResult bundle_adjust(std::vector<BAKeyframe>& kfs, std::vector<BAPoint>& pts, const std::vector<BAObservation>& obs,
                       const BAOptions& o) {
  o.validate();
  BAResult res;
  const size_t nk = kfs.size(), np = pts.size(), no = obs.size();
  res.outlier.assign(no, 1);
  res.outliers = static_cast<int>(no);

  for (const auto& ob : obs) {
    if (ob.keyframe < 0 || ob.point < 0 || static_cast<size_t>(ob.keyframe) >= nk || static_cast<size_t>(ob.point) >= np) {
      res.status = BAStatus::InvalidObservation;
      return res;
    }
  }
  for (const auto& ob : obs) {
    if (!ob.xn.allFinite()) return res;  // InvalidInput
  }
  for (const auto& k : kfs) {
    if (!k.T_v_c.q.coeffs().allFinite() || !k.T_v_c.p.allFinite() || !(k.T_v_c.q.norm() > 1e-12)) return res;
  }
  for (const auto& pt : pts) {
    if (!pt.p_v.allFinite()) return res;
  }

  ceres::LinearSolverType solver_type = ceres::DENSE_SCHUR;
  ceres::SparseLinearAlgebraLibraryType sparse_lib = ceres::NO_SPARSE;
  for (auto lib : {ceres::SUITE_SPARSE, ceres::EIGEN_SPARSE, ceres::CX_SPARSE}) {
    if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(lib)) {
      sparse_lib = lib;
      break;
    }
  }
  if (o.linear_solver == BALinearSolver::SparseSchur) {
    if (sparse_lib == ceres::NO_SPARSE) {
      res.status = BAStatus::SolverUnavailable;
      return res;
    }
    solver_type = ceres::SPARSE_SCHUR;
  }

  const double fx_w = o.fx / o.pixel_sigma_px, fy_w = o.fy / o.pixel_sigma_px;
  std::vector<KfParams> kpar(nk);
  std::vector<Vec3> pp(np);
  for (size_t k = 0; k < nk; ++k) {
    const Eigen::Quaterniond q = kfs[k].T_v_c.q.normalized();
    kpar[k].q = {q.x(), q.y(), q.z(), q.w()};
    kpar[k].p = {kfs[k].T_v_c.p.x(), kfs[k].T_v_c.p.y(), kfs[k].T_v_c.p.z()};
  }
  for (size_t i = 0; i < np; ++i) pp[i] = {pts[i].p_v.x(), pts[i].p_v.y(), pts[i].p_v.z()};

  // Observations in front at the start (Ceres needs a valid start); free
  // points need two of them to be constrained along their rays.
  std::vector<uint8_t> front(no, 0);
  std::vector<int> n_front(np, 0);
  const ObsResiduals at_start(kpar, fx_w, fy_w, o.min_depth);
  for (size_t j = 0; j < no; ++j) {
    Eigen::Vector2d r;
    const auto& ob = obs[j];
    if (at_start(ob, pp[ob.point], &r)) {
      front[j] = 1;
      ++n_front[ob.point];
    }
  }
  std::vector<uint8_t> use(no, 0), kf_used(nk, 0), pt_used(np, 0);
  for (size_t j = 0; j < no; ++j) {
    const int i = obs[j].point;
    if (front[j] && (pts[i].fixed || n_front[i] >= 2)) {
      use[j] = 1;
      kf_used[obs[j].keyframe] = 1;
      pt_used[i] = 1;
    }
  }

  // Gauge and scale from the fixed entities that take part.
  int fixed_kf = 0, fixed_pt = 0, free_kf = 0, free_pt = 0;
  std::vector<Eigen::Vector3d> anchors;
  for (size_t k = 0; k < nk; ++k) {
    if (!kf_used[k]) continue;
    if (kfs[k].fixed) {
      ++fixed_kf;
      anchors.push_back(kfs[k].T_v_c.p);
    } else {
      ++free_kf;
    }
  }
  for (size_t i = 0; i < np; ++i) {
    if (!pt_used[i]) continue;
    if (pts[i].fixed) {
      ++fixed_pt;
      anchors.push_back(pts[i].p_v);
    } else {
      ++free_pt;
    }
  }
  for (size_t a = 1; a < anchors.size() && !res.scale_fixed; ++a)
    res.scale_fixed = (anchors[a] - anchors[0]).norm() > 1e-12;
  if (fixed_kf < 1 && fixed_pt < 3 && (free_kf > 0 || free_pt > 0)) {
    res.status = BAStatus::NoGauge;
    return res;
  }

  res.used_observations = 0;
  for (size_t j = 0; j < no; ++j) res.used_observations += use[j];

  auto rms_px = [&](const ObsResiduals& residual) {
    double s = 0;
    int n = 0;
    for (size_t j = 0; j < no; ++j) {
      Eigen::Vector2d r;
      if (!use[j] || !residual(obs[j], pp[obs[j].point], &r)) continue;
      s += r.squaredNorm() * o.pixel_sigma_px * o.pixel_sigma_px;  // back to px
      ++n;
    }
    return n > 0 ? std::sqrt(s / n) : 0.0;
  };
  res.initial_rms_px = rms_px(at_start);

  const Selection sel{kfs, pts, obs, use, kf_used, pt_used};
  // Nothing free: the native solver only evaluates the cost.
  const SolveOutcome so = o.linear_solver == BALinearSolver::Native || (free_kf == 0 && free_pt == 0)
                              ? solve_native(sel, kpar, pp, fx_w, fy_w, o)
                              : solve_ceres(sel, kpar, pp, fx_w, fy_w, o, free_kf > 0, free_pt > 0, solver_type, sparse_lib);
  if (!so.usable) {
    res.status = BAStatus::SolverFailed;
    return res;
  }
  res.initial_cost = so.initial_cost;
  res.final_cost = so.final_cost;
  res.iterations = so.iterations;
  res.time_s = so.time_s;
  res.status = so.converged ? BAStatus::Ok : BAStatus::BudgetReached;
  const ObsResiduals at_end(kpar, fx_w, fy_w, o.min_depth);
  res.final_rms_px = rms_px(at_end);

  for (size_t k = 0; k < nk; ++k) {
    if (kfs[k].fixed || !kf_used[k]) continue;
    kfs[k].T_v_c.q = Eigen::Quaterniond(kpar[k].q[3], kpar[k].q[0], kpar[k].q[1], kpar[k].q[2]).normalized();
    kfs[k].T_v_c.p = Eigen::Vector3d(kpar[k].p[0], kpar[k].p[1], kpar[k].p[2]);
  }
  for (size_t i = 0; i < np; ++i) {
    if (pts[i].fixed || !pt_used[i]) continue;
    pts[i].p_v = Eigen::Vector3d(pp[i][0], pp[i][1], pp[i][2]);
  }

  res.outliers = 0;
  for (size_t j = 0; j < no; ++j) {
    Eigen::Vector2d r;
    const bool ok = at_end(obs[j], pp[obs[j].point], &r) && r.squaredNorm() <= o.outlier_chi2;
    res.outlier[j] = ok ? 0 : 1;
    res.outliers += ok ? 0 : 1;
  }
  return res;
}

}  // namespace bitvo
