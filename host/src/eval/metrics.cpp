#include "eval/metrics.hpp"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <numeric>

namespace eval {

const char* alignment_name(Alignment a) {
  switch (a) {
    case Alignment::None: return "none";
    case Alignment::SE3: return "se3";
    case Alignment::Sim3: return "sim3";
  }
  return "?";
}

Alignment parse_alignment(const std::string& name) {
  for (Alignment a : {Alignment::None, Alignment::SE3, Alignment::Sim3})
    if (name == alignment_name(a)) return a;
  throw Error("alignment '" + name + "' is not one of none, se3, sim3");
}

void EvalOptions::validate() const {
  if (!(t_max_diff_s >= 0) || !std::isfinite(t_max_diff_s)) throw Error("t_max_diff must be finite and >= 0 [s]");
  if (!std::isfinite(t_offset_s)) throw Error("t_offset must be finite [s]");
  if (rpe_delta < 1) throw Error("rpe_delta must be at least 1");
}

Association associate(const Trajectory& gt, const Trajectory& est, double t_max_diff_s, double t_offset_s) {
  // Stamps in seconds, the estimate's shifted by the offset, as evo does.
  const bool est_longer = est.size() > gt.size();
  const Trajectory& shorter = est_longer ? gt : est;
  const Trajectory& longer = est_longer ? est : gt;
  const double off_long = est_longer ? t_offset_s : 0.0, off_short = est_longer ? 0.0 : t_offset_s;
  std::vector<double> ls(longer.size());
  for (size_t i = 0; i < longer.size(); ++i) ls[i] = static_cast<double>(longer[i].t_ns) * 1e-9 + off_long;
  Association a;
  for (size_t i = 0; i < shorter.size(); ++i) {
    const double s = static_cast<double>(shorter[i].t_ns) * 1e-9 + off_short;
    // The stamps increase, so the nearest is next to the insertion point;
    // on a tie the earlier one wins, as numpy's argmin.
    const size_t hi = static_cast<size_t>(std::lower_bound(ls.begin(), ls.end(), s) - ls.begin());
    size_t best = hi;
    if (hi == ls.size()) best = hi - 1;
    else if (hi > 0 && std::abs(ls[hi - 1] - s) <= std::abs(ls[hi] - s)) best = hi - 1;
    if (std::abs(ls[best] - s) <= t_max_diff_s) {
      (est_longer ? a.gt : a.est).push_back(i);
      (est_longer ? a.est : a.gt).push_back(best);
    }
  }
  return a;
}

Similarity umeyama(const std::vector<Eigen::Vector3d>& x, const std::vector<Eigen::Vector3d>& y, bool with_scale) {
  if (x.size() != y.size()) throw Error("umeyama: point sets of different sizes");
  if (x.size() < 2) throw Error("umeyama: need at least 2 point pairs, got " + std::to_string(x.size()));
  const double n = static_cast<double>(x.size());
  Eigen::Vector3d mx = Eigen::Vector3d::Zero(), my = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < x.size(); ++i) {
    mx += x[i];
    my += y[i];
  }
  mx /= n;
  my /= n;
  double var_x = 0;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < x.size(); ++i) {
    var_x += (x[i] - mx).squaredNorm();
    cov += (y[i] - my) * (x[i] - mx).transpose();
  }
  var_x /= n;
  cov /= n;
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) S(2, 2) = -1;
  Similarity r;
  r.R = svd.matrixU() * S * svd.matrixV().transpose();
  r.s = with_scale ? (svd.singularValues().asDiagonal() * S).trace() / var_x : 1.0;
  r.t = my - r.s * r.R * mx;
  return r;
}

ErrorStats stats_of(std::vector<double> e) {
  ErrorStats s;
  s.n = e.size();
  if (e.empty()) return s;
  const double n = static_cast<double>(e.size());
  double sum = 0, sse = 0;
  for (double v : e) {
    sum += v;
    sse += v * v;
  }
  s.sse = sse;
  s.mean = sum / n;
  s.rmse = std::sqrt(sse / n);
  double var = 0;
  for (double v : e) var += (v - s.mean) * (v - s.mean);
  s.std = std::sqrt(var / n);
  std::sort(e.begin(), e.end());
  s.min = e.front();
  s.max = e.back();
  s.median = e.size() % 2 ? e[e.size() / 2] : 0.5 * (e[e.size() / 2 - 1] + e[e.size() / 2]);
  return s;
}

namespace {
double angle_deg(const Eigen::Quaterniond& q) {
  const double w = std::min(1.0, std::abs(q.normalized().w()));
  return 2.0 * std::acos(w) * 180.0 / M_PI;
}
}  // namespace

EvalResult evaluate(const Trajectory& gt, const Trajectory& est, const EvalOptions& o) {
  o.validate();
  const Association a = associate(gt, est, o.t_max_diff_s, o.t_offset_s);
  EvalResult r;
  r.pairs = a.gt.size();
  if (r.pairs == 0)
    throw Error("no timestamps of the two trajectories are within " + std::to_string(o.t_max_diff_s) +
                " s of each other (check --t-max-diff, --t-offset and the formats)");
  std::vector<Eigen::Vector3d> x, y;
  for (size_t k = 0; k < r.pairs; ++k) {
    x.push_back(est[a.est[k]].p_w_b);
    y.push_back(gt[a.gt[k]].p_w_b);
  }
  if (o.align != Alignment::None) {
    if (r.pairs < 3) throw Error("alignment needs at least 3 associated pairs, found " + std::to_string(r.pairs));
    r.alignment = umeyama(x, y, o.align == Alignment::Sim3);
  }
  const Eigen::Quaterniond qa(r.alignment.R);
  std::vector<double> et, er;
  for (size_t k = 0; k < r.pairs; ++k) {
    const Pose& g = gt[a.gt[k]];
    Pose e = est[a.est[k]];
    e.p_w_b = r.alignment.s * r.alignment.R * e.p_w_b + r.alignment.t;
    e.q_w_b = (qa * e.q_w_b).normalized();
    r.est_aligned.push_back(e);
    r.gt_associated.push_back(g);
    r.t_s.push_back(static_cast<double>(g.t_ns) * 1e-9);
    et.push_back((g.p_w_b - e.p_w_b).norm());
    er.push_back(angle_deg(g.q_w_b.conjugate() * e.q_w_b));
  }
  r.ate_trans_series = et;
  r.ate_trans_m = stats_of(et);
  r.ate_rot_deg = stats_of(er);
  // RPE between pairs delta apart (ids 0, d, 2d, ... as evo's default).
  std::vector<double> rt, rr;
  for (size_t i = 0; i + static_cast<size_t>(o.rpe_delta) < r.pairs; i += static_cast<size_t>(o.rpe_delta)) {
    const size_t j = i + static_cast<size_t>(o.rpe_delta);
    const auto rel = [](const Pose& p, const Pose& q) {
      Eigen::Isometry3d a2 = Eigen::Isometry3d::Identity(), b2 = Eigen::Isometry3d::Identity();
      a2.linear() = p.q_w_b.toRotationMatrix();
      a2.translation() = p.p_w_b;
      b2.linear() = q.q_w_b.toRotationMatrix();
      b2.translation() = q.p_w_b;
      return Eigen::Isometry3d(a2.inverse() * b2);
    };
    const Eigen::Isometry3d dg = rel(r.gt_associated[i], r.gt_associated[j]);
    const Eigen::Isometry3d de = rel(r.est_aligned[i], r.est_aligned[j]);
    const Eigen::Isometry3d err = dg.inverse() * de;
    rt.push_back(err.translation().norm());
    rr.push_back(angle_deg(Eigen::Quaterniond(err.rotation())));
  }
  r.rpe_trans_m = stats_of(rt);
  r.rpe_rot_deg = stats_of(rr);
  return r;
}

void JitterAccumulator::add(const Pose& p) {
  if (seen_ >= 2) {
    const int64_t d1 = b_.t_ns - a_.t_ns, d2 = p.t_ns - b_.t_ns;
    if (d1 > 0 && d2 > 0 && std::llabs(d1 - d2) * 100 <= std::max(d1, d2)) {
      sum_ += (p.p_w_b - 2.0 * b_.p_w_b + a_.p_w_b).squaredNorm();
      ++n_;
    }
  }
  a_ = b_;
  b_ = p;
  ++seen_;
}

double JitterAccumulator::rms_m() const { return n_ ? std::sqrt(sum_ / static_cast<double>(n_)) : 0.0; }

double jitter_m(const Trajectory& t) {
  JitterAccumulator j;
  for (const Pose& p : t) j.add(p);
  return j.rms_m();
}

}  // namespace eval
