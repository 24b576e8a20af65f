// Two-view initialisation (bitvo/initializer.hpp, docs/bitvo_init.md).
// Conventions in the header. Internally the motion is kept as OpenCV returns
// it, T_c1_c0: X1 = R X0 + t with |t| = 1, and E = [t]x R (x1^T E x0 = 0).
#include "bitvo/initializer.hpp"

#include <Eigen/Cholesky>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <stdexcept>
#include <string>

#include "bitvo/triangulation.hpp"

namespace bitvo {

namespace {

constexpr double kRadToDeg = 180.0 / 3.14159265358979323846;
// Two candidate motions are "the same" below these differences (used to
// compare E's winner with the homography's solutions and among the latter).
constexpr double kSameRotationDeg = 1.0;
constexpr double kSameDirectionDeg = 10.0;

void require(bool ok, const char* field, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("InitOptions.") + field + ": " + what);
}

struct Motion {  // T_c1_c0, |t| = 1
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::UnitX();
};

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d S;
  S << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return S;
}

// Median (upper middle for even sizes); 0 for none. Deterministic.
double median_of(std::vector<double> v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

double rotation_angle_deg(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B) {
  const double c = std::clamp(((A.transpose() * B).trace() - 1) / 2, -1.0, 1.0);
  return std::acos(c) * kRadToDeg;
}

bool same_motion(const Motion& a, const Motion& b) {
  return rotation_angle_deg(a.R, b.R) < kSameRotationDeg && ray_angle_deg(a.t, b.t) < kSameDirectionDeg;
}

// Signed Sampson distance of a match under E, in the units of m0, m1.
double sampson(const Eigen::Matrix3d& E, const Eigen::Vector3d& m0, const Eigen::Vector3d& m1) {
  const Eigen::Vector3d Ex0 = E * m0, Etx1 = E.transpose() * m1;
  const double e = m1.dot(Ex0);
  const double den = Ex0.x() * Ex0.x() + Ex0.y() * Ex0.y() + Etx1.x() * Etx1.x() + Etx1.y() * Etx1.y();
  if (den <= 0) return e == 0 ? 0 : std::numeric_limits<double>::infinity();
  return e / std::sqrt(den);
}

// Kabsch: R_c0_c1 minimising sum |f0 - R f1|^2 over idx (unit rays).
Eigen::Matrix3d kabsch(const std::vector<Eigen::Vector3d>& f0, const std::vector<Eigen::Vector3d>& f1,
                       const std::vector<int>& idx) {
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  for (int i : idx) M += f0[static_cast<size_t>(i)] * f1[static_cast<size_t>(i)].transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

std::vector<double> angles_deg(const std::vector<Eigen::Vector3d>& f0, const std::vector<Eigen::Vector3d>& f1,
                               const std::vector<int>& idx, const Eigen::Matrix3d& R_c0_c1) {
  std::vector<double> a;
  a.reserve(idx.size());
  for (int i : idx) a.push_back(ray_angle_deg(f0[static_cast<size_t>(i)], R_c0_c1 * f1[static_cast<size_t>(i)]));
  return a;
}

// Pure-rotation fit with trimming (see fit_rotation_only).
Eigen::Matrix3d fit_rotation_rays(const std::vector<Eigen::Vector3d>& f0, const std::vector<Eigen::Vector3d>& f1,
                                  const std::vector<int>& idx) {
  if (idx.size() < 2) return Eigen::Matrix3d::Identity();
  Eigen::Matrix3d R = kabsch(f0, f1, idx);
  for (int it = 0; it < 3; ++it) {
    const std::vector<double> a = angles_deg(f0, f1, idx, R);
    const double cut = std::max(3 * median_of(a), 1e-9);
    std::vector<int> keep;
    for (size_t k = 0; k < idx.size(); ++k)
      if (a[k] <= cut) keep.push_back(idx[k]);
    if (keep.size() < 2) break;
    R = kabsch(f0, f1, keep);
  }
  return R;
}

struct Rays {
  std::vector<Eigen::Vector3d> m0, m1;  // (x, y, 1)
  std::vector<Eigen::Vector3d> f0, f1;  // unit
  std::vector<int> valid;               // indices of finite matches
};

Rays make_rays(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1) {
  Rays r;
  const size_t n = std::min(xn0.size(), xn1.size());
  r.m0.resize(n);
  r.m1.resize(n);
  r.f0.resize(n);
  r.f1.resize(n);
  for (size_t i = 0; i < n; ++i) {
    if (!xn0[i].allFinite() || !xn1[i].allFinite()) continue;
    r.m0[i] = xn0[i].homogeneous();
    r.m1[i] = xn1[i].homogeneous();
    r.f0[i] = r.m0[i].normalized();
    r.f1[i] = r.m1[i].normalized();
    r.valid.push_back(static_cast<int>(i));
  }
  return r;
}

// Points of idx in front of both cameras under the motion (depths from the
// least-squares ray intersection lambda1 m1 = lambda0 R m0 + t).
int count_in_front(const Motion& M, const Rays& r, const std::vector<int>& idx) {
  int n = 0;
  for (int i : idx) {
    const Eigen::Vector3d a = M.R * r.m0[static_cast<size_t>(i)], b = r.m1[static_cast<size_t>(i)];
    const double aa = a.dot(a), bb = b.dot(b), ab = a.dot(b);
    const double det = aa * bb - ab * ab;
    if (det <= 1e-14 * aa * bb) continue;  // parallel rays: no depth
    const double ra = -a.dot(M.t), rb = b.dot(M.t);
    const double l0 = (bb * ra + ab * rb) / det, l1 = (ab * ra + aa * rb) / det;
    if (l0 > 0 && l1 > 0) ++n;
  }
  return n;
}

// Motion <- Motion * small update (3 rotation, 2 on the sphere of t).
Motion perturbed(const Motion& M, const Eigen::Matrix<double, 5, 1>& d) {
  const Eigen::Vector3d helper = std::abs(M.t.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  const Eigen::Vector3d b1 = M.t.cross(helper).normalized(), b2 = M.t.cross(b1);
  Motion Q;
  Q.R = M.R * exp_so3(d.head<3>()).toRotationMatrix();
  Q.t = (M.t + d(3) * b1 + d(4) * b2).normalized();
  return Q;
}

void residuals(const Motion& M, const Rays& r, const std::vector<int>& idx, double f, Eigen::VectorXd* res) {
  const Eigen::Matrix3d E = skew(M.t) * M.R;
  res->resize(static_cast<Eigen::Index>(idx.size()));
  for (size_t k = 0; k < idx.size(); ++k)
    (*res)(static_cast<Eigen::Index>(k)) =
        f * sampson(E, r.m0[static_cast<size_t>(idx[k])], r.m1[static_cast<size_t>(idx[k])]);
}

// Cauchy cost sum c^2 log(1 + (r / c)^2) of the residuals, c in their units.
double robust_cost(const Eigen::VectorXd& r, double c) {
  double s = 0;
  for (Eigen::Index i = 0; i < r.size(); ++i) s += std::log1p(r(i) * r(i) / (c * c));
  return c * c * s;
}

// Levenberg-Marquardt on the Sampson distances (pixels) of idx with a Cauchy
// loss of scale c_px (so that outliers that slipped under the RANSAC threshold
// pull little), by iteratively reweighted least squares; numerical Jacobian
// (5 parameters, cheap). Never makes the cost worse.
void refine_motion(Motion* M, const Rays& r, const std::vector<int>& idx, double f, double c_px) {
  if (idx.size() < 5) return;
  Eigen::VectorXd res, trial, rp, rm, w;
  residuals(*M, r, idx, f, &res);
  double cost = robust_cost(res, c_px);
  double lambda = 1e-3;
  const double h = 1e-7;
  Eigen::Matrix<double, Eigen::Dynamic, 5> J(static_cast<Eigen::Index>(idx.size()), 5);
  for (int it = 0; it < 50 && std::isfinite(cost); ++it) {
    for (int k = 0; k < 5; ++k) {
      Eigen::Matrix<double, 5, 1> d = Eigen::Matrix<double, 5, 1>::Zero();
      d(k) = h;
      residuals(perturbed(*M, d), r, idx, f, &rp);
      residuals(perturbed(*M, -d), r, idx, f, &rm);
      J.col(k) = (rp - rm) / (2 * h);
    }
    w = (1.0 + res.array().square() / (c_px * c_px)).inverse().matrix();  // Cauchy IRLS weights
    const Eigen::Matrix<double, 5, 5> H = J.transpose() * w.asDiagonal() * J;
    const Eigen::Matrix<double, 5, 1> g = J.transpose() * w.cwiseProduct(res);
    bool accepted = false;
    Eigen::Matrix<double, 5, 1> step = Eigen::Matrix<double, 5, 1>::Zero();
    for (int inner = 0; inner < 10 && !accepted; ++inner) {
      Eigen::Matrix<double, 5, 5> A = H;
      A.diagonal() += lambda * H.diagonal() + Eigen::Matrix<double, 5, 1>::Constant(1e-12);
      step = A.ldlt().solve(-g);
      if (!step.allFinite()) break;
      const Motion Q = perturbed(*M, step);
      residuals(Q, r, idx, f, &trial);
      const double c = robust_cost(trial, c_px);
      if (c < cost) {
        const double gain = cost - c;
        *M = Q;
        res = trial;
        cost = c;
        lambda = std::max(lambda / 10, 1e-12);
        accepted = true;
        if (gain <= 1e-14 * (1 + cost)) return;
      } else {
        lambda *= 10;
      }
    }
    if (!accepted || step.norm() < 1e-12) return;
  }
}

// Standard deviations [deg] of the rotation and of the translation direction
// of T_c0_c1 (the output's parametrisation), from the Gauss-Newton
// covariance sigma^2 (J^T J)^-1 of the Sampson residuals of idx, with sigma
// estimated robustly from those residuals (1.4826 MAD, at least kMinNoisePx).
constexpr double kMinNoisePx = 0.3;  // integer corners alone: 1/sqrt(12) px
void motion_std(const Motion& M, const Rays& r, const std::vector<int>& idx, double f, InitResult* res) {
  const Eigen::Matrix3d R0 = M.R.transpose();
  const Eigen::Vector3d c = -(R0 * M.t);  // unit: the second camera's centre direction in c0
  const Eigen::Vector3d b1 = c.unitOrthogonal(), b2 = c.cross(b1);
  auto motion_of = [&](const Eigen::Matrix<double, 5, 1>& d) {
    Motion Q;
    const Eigen::Matrix3d R0d = R0 * exp_so3(d.head<3>()).toRotationMatrix();
    Q.R = R0d.transpose();
    Q.t = -(Q.R * (c + d(3) * b1 + d(4) * b2).normalized());
    return Q;
  };
  Eigen::VectorXd r0, rp, rm;
  residuals(M, r, idx, f, &r0);
  std::vector<double> a(static_cast<size_t>(r0.size()));
  for (Eigen::Index i = 0; i < r0.size(); ++i) a[static_cast<size_t>(i)] = std::abs(r0(i));
  const double sigma = std::max(1.4826 * median_of(a), kMinNoisePx);
  Eigen::Matrix<double, Eigen::Dynamic, 5> J(r0.size(), 5);
  const double h = 1e-7;
  for (int k = 0; k < 5; ++k) {
    Eigen::Matrix<double, 5, 1> d = Eigen::Matrix<double, 5, 1>::Zero();
    d(k) = h;
    residuals(motion_of(d), r, idx, f, &rp);
    residuals(motion_of(-d), r, idx, f, &rm);
    J.col(k) = (rp - rm) / (2 * h);
  }
  const Eigen::Matrix<double, 5, 5> H = J.transpose() * J;
  const Eigen::LDLT<Eigen::Matrix<double, 5, 5>> ldlt(H);
  const Eigen::Matrix<double, 5, 5> C = sigma * sigma * ldlt.solve(Eigen::Matrix<double, 5, 5>::Identity());
  const double vr = C.topLeftCorner<3, 3>().trace(), vt = C.bottomRightCorner<2, 2>().trace();
  const bool ok = ldlt.info() == Eigen::Success && C.allFinite() && vr >= 0 && vt >= 0;
  res->noise_px = sigma;
  res->rotation_std_deg = ok ? std::sqrt(vr) * kRadToDeg : std::numeric_limits<double>::infinity();
  res->direction_std_deg = ok ? std::sqrt(vt) * kRadToDeg : std::numeric_limits<double>::infinity();
}

std::vector<int> select_inliers(const Motion& M, const Rays& r, double f, double thr_px) {
  const Eigen::Matrix3d E = skew(M.t) * M.R;
  std::vector<int> in;
  for (int i : r.valid)
    if (std::abs(f * sampson(E, r.m0[static_cast<size_t>(i)], r.m1[static_cast<size_t>(i)])) <= thr_px)
      in.push_back(i);
  return in;
}

Eigen::Matrix3d to_eigen3(const cv::Mat& m) {
  Eigen::Matrix3d E;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) E(i, j) = m.at<double>(i, j);
  return E;
}

Eigen::Vector3d to_eigen_vec(const cv::Mat& m) {
  return Eigen::Vector3d(m.at<double>(0), m.at<double>(1), m.at<double>(2));
}

void set_inliers(InitResult* res, const std::vector<int>& idx) {
  std::fill(res->inlier.begin(), res->inlier.end(), uint8_t{0});
  for (int i : idx) res->inlier[static_cast<size_t>(i)] = 1;
  res->inliers = static_cast<int>(idx.size());
}

bool enough_inliers(size_t inliers, const InitResult& res, const InitOptions& o) {
  return static_cast<int>(inliers) >= o.min_inliers &&
         static_cast<double>(inliers) >= o.min_inlier_ratio * static_cast<double>(res.matches);
}

// Median parallax of idx after the best pure rotation, degrees.
double rotation_free_parallax(const Rays& r, const std::vector<int>& idx) {
  return median_of(angles_deg(r.f0, r.f1, idx, fit_rotation_rays(r.f0, r.f1, idx)));
}

// Planar scene test. If a homography explains planar_ratio of the inliers,
// the 5-point solution may be the spurious twin of the true motion, so the
// physically valid decompositions of the homography decide: none -> keep E's
// motion; one -> use it (*M replaced); two distinct ones -> the one whose
// normal is nearest a hint within planar_hint_max_deg, else ambiguous (false).
bool resolve_planar(Motion* M, const Rays& r, const std::vector<int>& in, const InitOptions& o, double thr,
                    const Eigen::Vector3d* hint, InitResult* res) {
  std::vector<cv::Point2d> p0, p1;
  for (int i : in) {
    p0.emplace_back(r.m0[static_cast<size_t>(i)].x(), r.m0[static_cast<size_t>(i)].y());
    p1.emplace_back(r.m1[static_cast<size_t>(i)].x(), r.m1[static_cast<size_t>(i)].y());
  }
  // Only a homography explaining >= planar_ratio of the points matters, so
  // the RANSAC needs only the samples for that inlier ratio (14 at 0.8), not
  // the hundreds a non-planar scene would make it draw.
  const double all_in = std::pow(o.planar_ratio, 4);
  const int h_iters = all_in >= 1 ? 1
                                  : static_cast<int>(std::clamp(
                                        std::ceil(std::log(1 - o.ransac_confidence) / std::log(1 - all_in)), 1.0,
                                        static_cast<double>(o.ransac_max_iterations)));
  cv::Mat Hcv;
  try {
    Hcv = cv::findHomography(p0, p1, cv::RANSAC, thr, cv::noArray(), h_iters, o.ransac_confidence);
  } catch (const cv::Exception&) {
    return true;  // no homography: not treated as planar
  }
  if (Hcv.empty() || Hcv.rows != 3 || Hcv.cols != 3 || Hcv.type() != CV_64F) return true;
  const Eigen::Matrix3d H = to_eigen3(Hcv);
  if (!H.allFinite()) return true;
  // Inliers recounted with the returned (refined) H: OpenCV's RANSAC stops
  // after very few samples when nearly all points fit, and its mask then
  // reflects a noisy minimal-sample model.
  std::vector<int> hin;
  for (int i : in) {
    const Eigen::Vector3d q = H * r.m0[static_cast<size_t>(i)];
    if (std::abs(q.z()) < 1e-12) continue;
    if ((q.head<2>() / q.z() - r.m1[static_cast<size_t>(i)].head<2>()).norm() <= thr) hin.push_back(i);
  }
  res->homography_ratio = static_cast<double>(hin.size()) / static_cast<double>(in.size());
  if (res->homography_ratio < o.planar_ratio) return true;
  res->planar = true;

  std::vector<cv::Mat> Rs, ts, ns;
  try {
    cv::decomposeHomographyMat(Hcv, cv::Mat::eye(3, 3, CV_64F), Rs, ts, ns);
  } catch (const cv::Exception&) {
    return false;  // planar but undecidable
  }
  std::vector<Motion> valid;
  for (size_t s = 0; s < Rs.size(); ++s) {
    Motion C;
    C.R = to_eigen3(Rs[s]);
    const Eigen::Vector3d t = to_eigen_vec(ts[s]);
    if (!C.R.allFinite() || !t.allFinite() || t.norm() < 1e-9) continue;  // rotation-only solution
    C.t = t.normalized();
    if (count_in_front(C, r, hin) < o.planar_visible_ratio * static_cast<double>(hin.size())) continue;
    bool dup = false;
    for (const Motion& v : valid) dup = dup || same_motion(v, C);
    if (dup) continue;
    valid.push_back(C);
    res->plane_normals_c0.push_back(to_eigen_vec(ns[s]).normalized());
  }
  if (valid.size() >= 2) {
    if (!hint || valid.size() != 2) return false;
    const double a0 = ray_angle_deg(*hint, res->plane_normals_c0[0]);
    const double a1 = ray_angle_deg(*hint, res->plane_normals_c0[1]);
    const size_t k = a0 <= a1 ? 0 : 1;
    if (std::min(a0, a1) > o.planar_hint_max_deg || a0 == a1) return false;
    valid = {valid[k]};
  }
  if (valid.size() == 1) {
    *M = valid[0];
    res->planar_resolved = true;
  }
  return true;
}

}  // namespace

void InitOptions::validate() const {
  require(min_matches >= 8, "min_matches", "must be >= 8");
  require(std::isfinite(min_median_parallax_deg) && min_median_parallax_deg >= 0 && min_median_parallax_deg < 90,
          "min_median_parallax_deg", "must be in [0, 90) degrees");
  require(std::isfinite(min_rotation_free_parallax_deg) && min_rotation_free_parallax_deg >= 0 &&
              min_rotation_free_parallax_deg < 90,
          "min_rotation_free_parallax_deg", "must be in [0, 90) degrees");
  require(std::isfinite(min_rotation_free_parallax_noise_ratio) && min_rotation_free_parallax_noise_ratio >= 0,
          "min_rotation_free_parallax_noise_ratio", "must be >= 0");
  require(max_direction_std_deg > 0, "max_direction_std_deg", "must be > 0 degrees");
  require(max_rotation_std_deg > 0, "max_rotation_std_deg", "must be > 0 degrees");
  require(planar_max_direction_std_deg > 0, "planar_max_direction_std_deg", "must be > 0 degrees");
  require(std::isfinite(ransac_threshold_px) && ransac_threshold_px > 0, "ransac_threshold_px", "must be > 0 pixels");
  require(ransac_confidence > 0 && ransac_confidence < 1, "ransac_confidence", "must be in (0, 1)");
  require(ransac_max_iterations >= 1, "ransac_max_iterations", "must be >= 1");
  require(min_inliers >= 8, "min_inliers", "must be >= 8");
  require(min_inlier_ratio >= 0 && min_inlier_ratio <= 1, "min_inlier_ratio", "must be in [0, 1]");
  require(std::isfinite(max_reprojection_px) && max_reprojection_px > 0, "max_reprojection_px", "must be > 0 pixels");
  require(std::isfinite(min_point_parallax_deg) && min_point_parallax_deg >= 0 && min_point_parallax_deg < 90,
          "min_point_parallax_deg", "must be in [0, 90) degrees");
  require(min_triangulated_ratio >= 0 && min_triangulated_ratio <= 1, "min_triangulated_ratio", "must be in [0, 1]");
  require(max_pose_ambiguity >= 0 && max_pose_ambiguity <= 1, "max_pose_ambiguity", "must be in [0, 1]");
  require(planar_ratio > 0 && planar_ratio <= 1, "planar_ratio", "must be in (0, 1]");
  require(planar_visible_ratio > 0 && planar_visible_ratio <= 1, "planar_visible_ratio", "must be in (0, 1]");
  require(planar_hint_max_deg > 0 && planar_hint_max_deg < 90, "planar_hint_max_deg", "must be in (0, 90) degrees");
  require(std::isfinite(fx) && fx > 0, "fx", "must be > 0 pixels");
  require(std::isfinite(fy) && fy > 0, "fy", "must be > 0 pixels");
  require(scale == ScaleNormalisation::MedianDepth || scale == ScaleNormalisation::Baseline, "scale",
          "unknown ScaleNormalisation");
}

const char* to_string(InitStatus s) {
  switch (s) {
    case InitStatus::Ok: return "Ok";
    case InitStatus::InvalidInput: return "InvalidInput";
    case InitStatus::TooFewMatches: return "TooFewMatches";
    case InitStatus::TooLittleParallax: return "TooLittleParallax";
    case InitStatus::EssentialFailed: return "EssentialFailed";
    case InitStatus::TooFewInliers: return "TooFewInliers";
    case InitStatus::AmbiguousPose: return "AmbiguousPose";
    case InitStatus::BadTriangulation: return "BadTriangulation";
  }
  return "Unknown";
}

double median_parallax_deg(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1,
                           const Eigen::Quaterniond& q_c0_c1) {
  const Rays r = make_rays(xn0, xn1);
  const double qn = q_c0_c1.norm();
  if (!q_c0_c1.coeffs().allFinite() || qn < 1e-9) return 0;
  return median_of(angles_deg(r.f0, r.f1, r.valid, q_c0_c1.normalized().toRotationMatrix()));
}

Eigen::Quaterniond fit_rotation_only(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1) {
  const Rays r = make_rays(xn0, xn1);
  return Eigen::Quaterniond(fit_rotation_rays(r.f0, r.f1, r.valid)).normalized();
}

double rotation_free_parallax_deg(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1) {
  const Rays r = make_rays(xn0, xn1);
  return median_of(angles_deg(r.f0, r.f1, r.valid, fit_rotation_rays(r.f0, r.f1, r.valid)));
}

InitResult initialize_two_view(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1,
                               const InitOptions& o, const Eigen::Vector3d* plane_normal_c0) {
  o.validate();
  InitResult res;
  if (xn0.size() != xn1.size()) {
    res.status = InitStatus::InvalidInput;
    return res;
  }
  res.inlier.assign(xn0.size(), 0);
  const Rays r = make_rays(xn0, xn1);
  res.matches = static_cast<int>(r.valid.size());
  if (res.matches < o.min_matches) {
    res.status = InitStatus::TooFewMatches;
    return res;
  }

  // 1. Cheap "not yet": can a pure rotation explain the matches?
  res.rotation_free_parallax_deg = rotation_free_parallax(r, r.valid);
  if (res.rotation_free_parallax_deg < o.min_rotation_free_parallax_deg) {
    res.status = InitStatus::TooLittleParallax;
    return res;
  }

  // 2. Essential matrix, 5-point RANSAC on normalised points (focal 1).
  const double f = 0.5 * (o.fx + o.fy);
  const double thr = o.ransac_threshold_px / f;
  std::vector<cv::Point2d> p0, p1;
  p0.reserve(r.valid.size());
  p1.reserve(r.valid.size());
  for (int i : r.valid) {
    p0.emplace_back(xn0[static_cast<size_t>(i)].x(), xn0[static_cast<size_t>(i)].y());
    p1.emplace_back(xn1[static_cast<size_t>(i)].x(), xn1[static_cast<size_t>(i)].y());
  }
  const cv::Mat K = cv::Mat::eye(3, 3, CV_64F);
  cv::Mat mask, Ecv;
  try {  // OpenCV reports degenerate input (e.g. all points equal) by throwing
    Ecv = cv::findEssentialMat(p0, p1, K, cv::RANSAC, o.ransac_confidence, thr, o.ransac_max_iterations, mask);
  } catch (const cv::Exception&) {
    Ecv.release();
  }
  if (Ecv.empty() || Ecv.cols != 3 || Ecv.rows < 3 || Ecv.type() != CV_64F || mask.empty()) {
    res.status = InitStatus::EssentialFailed;
    return res;
  }
  Ecv = Ecv.rowRange(0, 3).clone();  // several stacked solutions only for exactly 5 points
  if (!to_eigen3(Ecv).allFinite() || to_eigen3(Ecv).norm() < 1e-12) {
    res.status = InitStatus::EssentialFailed;
    return res;
  }
  std::vector<int> in;
  for (size_t k = 0; k < r.valid.size(); ++k)
    if (mask.at<uchar>(static_cast<int>(k))) in.push_back(r.valid[k]);
  set_inliers(&res, in);
  if (!enough_inliers(in.size(), res, o)) {
    res.status = InitStatus::TooFewInliers;
    return res;
  }

  // 3. Degeneracy guard on the inliers (independent of the motion).
  res.rotation_free_parallax_deg = rotation_free_parallax(r, in);
  if (res.rotation_free_parallax_deg < o.min_rotation_free_parallax_deg) {
    res.status = InitStatus::TooLittleParallax;
    return res;
  }

  // 4. The 4 decompositions of E: OpenCV's recoverPose picks by cheirality;
  //    we recount all four to demand a clear winner, and the same one.
  std::vector<cv::Point2d> q0, q1;  // the inliers only: recoverPose triangulates every point it is given
  for (int i : in) {
    q0.emplace_back(xn0[static_cast<size_t>(i)].x(), xn0[static_cast<size_t>(i)].y());
    q1.emplace_back(xn1[static_cast<size_t>(i)].x(), xn1[static_cast<size_t>(i)].y());
  }
  cv::Mat Rcv, tcv, R1, R2, tdec;
  try {
    cv::recoverPose(Ecv, q0, q1, K, Rcv, tcv);
    cv::decomposeEssentialMat(Ecv, R1, R2, tdec);
  } catch (const cv::Exception&) {
    res.status = InitStatus::EssentialFailed;
    return res;
  }
  if (Rcv.rows != 3 || Rcv.cols != 3 || tcv.total() != 3 || R1.rows != 3 || R2.rows != 3 || tdec.total() != 3) {
    res.status = InitStatus::EssentialFailed;
    return res;
  }
  const Eigen::Vector3d td = to_eigen_vec(tdec).normalized();
  const Motion cand[4] = {{to_eigen3(R1), td}, {to_eigen3(R1), -td}, {to_eigen3(R2), td}, {to_eigen3(R2), -td}};
  int best = 0, counts[4];
  for (int c = 0; c < 4; ++c) {
    counts[c] = count_in_front(cand[c], r, in);
    if (counts[c] > counts[best]) best = c;
  }
  int second = 0;
  for (int c = 0; c < 4; ++c)
    if (c != best) second = std::max(second, counts[c]);
  res.pose_ambiguity = counts[best] > 0 ? static_cast<double>(second) / counts[best] : 1.0;
  Motion motion{to_eigen3(Rcv), to_eigen_vec(tcv).normalized()};
  if (!motion.R.allFinite() || !motion.t.allFinite()) {
    res.status = InitStatus::EssentialFailed;
    return res;
  }
  const bool clear = res.pose_ambiguity <= o.max_pose_ambiguity &&
                     (motion.R - cand[best].R).norm() < 1e-9 && motion.t.dot(cand[best].t) > 0.999;

  // 5. Planar scene: the homography's decompositions decide (may replace the motion).
  if (!resolve_planar(&motion, r, in, o, thr, plane_normal_c0, &res)) {
    res.status = InitStatus::AmbiguousPose;
    return res;
  }

  // 6. Parallax with the motion's rotation ("not yet" before "ambiguous": a
  //    camera that barely moved gives no clear winner either).
  res.median_parallax_deg = median_of(angles_deg(r.f0, r.f1, in, motion.R.transpose()));
  if (res.median_parallax_deg < o.min_median_parallax_deg) {
    res.status = InitStatus::TooLittleParallax;
    return res;
  }
  if (!res.planar_resolved && !clear) {
    res.status = InitStatus::AmbiguousPose;
    return res;
  }

  // 7. Refine on the inliers and re-select them with the refined model.
  if (o.refine) {
    for (int pass = 0; pass < 2; ++pass) {
      refine_motion(&motion, r, in, f, 0.5 * o.ransac_threshold_px);
      in = select_inliers(motion, r, f, o.ransac_threshold_px);
    }
    set_inliers(&res, in);
    if (!enough_inliers(in.size(), res, o)) {
      res.status = InitStatus::TooFewInliers;
      return res;
    }
  }

  // 8. Parallax again with the refined rotation and the final inliers.
  res.median_parallax_deg = median_of(angles_deg(r.f0, r.f1, in, motion.R.transpose()));
  res.rotation_free_parallax_deg = rotation_free_parallax(r, in);
  if (res.median_parallax_deg < o.min_median_parallax_deg ||
      res.rotation_free_parallax_deg < o.min_rotation_free_parallax_deg) {
    res.status = InitStatus::TooLittleParallax;
    return res;
  }

  // 9. Is the motion determined well enough? At small baselines a noisy E can
  //    pass the parallax gates with a wrong translation; its covariance tells.
  //    And the parallax no rotation explains must stand clear of the noise
  //    (pure rotation leaves ~1.7 sigma of it).
  motion_std(motion, r, in, f, &res);
  const double rotation_free_px = res.rotation_free_parallax_deg / kRadToDeg * f;
  const double max_direction_std_deg = res.planar_resolved ? o.planar_max_direction_std_deg : o.max_direction_std_deg;
  if (!(res.direction_std_deg <= max_direction_std_deg) || !(res.rotation_std_deg <= o.max_rotation_std_deg) ||
      rotation_free_px < o.min_rotation_free_parallax_noise_ratio * res.noise_px) {
    res.status = InitStatus::TooLittleParallax;
    return res;
  }

  // 10. Triangulate the inliers (unit baseline) and check them.
  TriangulationOptions to;
  to.min_parallax_deg = o.min_point_parallax_deg;
  to.max_reprojection_px = o.max_reprojection_px;
  to.fx = o.fx;
  to.fy = o.fy;
  to.min_depth = 0;
  to.max_depth = std::numeric_limits<double>::infinity();
  const SE3 T_c1_c0{Eigen::Quaterniond(motion.R).normalized(), motion.t};
  const SE3 T_c0_c1 = T_c1_c0.inverse();
  std::vector<Eigen::Vector3d> pts;
  std::vector<int> idx;
  int low_parallax = 0;
  for (int i : in) {
    Eigen::Vector3d p;
    const TriangulationStatus s =
        triangulate(SE3{}, xn0[static_cast<size_t>(i)], T_c0_c1, xn1[static_cast<size_t>(i)], to, &p);
    if (s == TriangulationStatus::Ok) {
      pts.push_back(p);
      idx.push_back(i);
    } else if (s == TriangulationStatus::TooLittleParallax) {
      ++low_parallax;
    }
  }
  const double checked = static_cast<double>(in.size()) - low_parallax;
  if (static_cast<int>(pts.size()) < o.min_inliers || checked <= 0 ||
      static_cast<double>(pts.size()) < o.min_triangulated_ratio * checked) {
    res.status = InitStatus::BadTriangulation;
    return res;
  }

  // 11. Scale.
  double s = 1;
  if (o.scale == ScaleNormalisation::MedianDepth) {
    std::vector<double> z;
    z.reserve(pts.size());
    for (const Eigen::Vector3d& p : pts) z.push_back(p.z());
    const double zm = median_of(z);
    if (!(zm > 0) || !std::isfinite(zm)) {
      res.status = InitStatus::BadTriangulation;
      return res;
    }
    s = 1 / zm;
  }
  double sq = 0;
  for (size_t k = 0; k < pts.size(); ++k) {
    const Eigen::Vector3d& p0c = pts[k];
    const Eigen::Vector3d p1c = T_c1_c0 * p0c;
    const Eigen::Vector2d& a = xn0[static_cast<size_t>(idx[k])];
    const Eigen::Vector2d& b = xn1[static_cast<size_t>(idx[k])];
    const Eigen::Vector2d r0(o.fx * (p0c.x() / p0c.z() - a.x()), o.fy * (p0c.y() / p0c.z() - a.y()));
    const Eigen::Vector2d r1(o.fx * (p1c.x() / p1c.z() - b.x()), o.fy * (p1c.y() / p1c.z() - b.y()));
    sq += r0.squaredNorm() + r1.squaredNorm();
    pts[k] *= s;
  }
  res.rms_reprojection_px = std::sqrt(sq / (2.0 * static_cast<double>(pts.size())));
  res.scale_normaliser = s;
  res.T_c0_c1 = SE3{T_c0_c1.q, s * T_c0_c1.p};
  res.points_c0 = std::move(pts);
  res.match = std::move(idx);
  res.status = InitStatus::Ok;
  return res;
}

}  // namespace bitvo
