// Monocular two-view initialisation of BIT-VO (docs/bitvo_init.md): the
// relative pose of two frames and the first map points from matched corners.
//
// Conventions (those of bitvo/types.hpp):
// - Inputs are undistorted normalised coordinates xn = (X/Z, Y/Z) of matched
//   corners; xn0[i] (frame 0) matches xn1[i] (frame 1).
// - Frame 0 is the origin of the vision frame v: T_c0_c1 maps points of the
//   second camera into the first (its translation is the second camera's
//   centre in c0), points_c0 are in c0.
// - Pixel thresholds are in pixels of an ideal pinhole with fx, fy; where a
//   single focal is needed (the epipolar RANSAC) f = (fx + fy) / 2.
// - Parallax of a match: the angle between its ray in c0 and its ray in c1
//   rotated into c0 (rotation compensated), degrees.
// - Monocular scale is arbitrary; ScaleNormalisation says how it is fixed.
// - Deterministic: the same input gives the same result bit for bit. OpenCV's
//   RANSAC (findEssentialMat, findHomography) seeds its own local cv::RNG
//   with a constant on every call and never touches cv::theRNG(); everything
//   else here is deterministic arithmetic.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "bitvo/types.hpp"

namespace bitvo {

enum class ScaleNormalisation {
  MedianDepth,  // the median z of the initial points in c0 is 1
  Baseline,     // |T_c0_c1.p| = 1
};

struct InitOptions {
  // Valid (finite) matches needed to try at all. Count.
  int min_matches = 50;
  // Median parallax of the epipolar inliers, rotation compensated with the
  // estimated R, needed; degrees. 1 deg is ~4.5 px of translation-induced
  // motion at fx 257, ~5x the ray noise at 0.5-1 px.
  double min_median_parallax_deg = 1.0;
  // Median parallax left after the best pure rotation (fit_rotation_only)
  // needed, degrees: the degeneracy guard against pure rotation, checked on
  // all matches before the RANSAC (cheap early "not yet") and on the inliers
  // after. A pure rotation leaves only noise: ~0.2 deg at 0.5 px, ~0.4 deg at
  // 1 px. Also rejects motions a rotation nearly mimics (sideways translation
  // in front of a wall), whose pose is ill-conditioned.
  double min_rotation_free_parallax_deg = 0.5;
  // The same in units of the measured noise (InitResult::noise_px, the robust
  // std of the epipolar residuals): rotation-free parallax [px at f] >= this
  // ratio times noise_px. Pure rotation gives ~1.7; wrong small-baseline
  // motions that slip through at 1-1.5 px noise ~2.5-3.7. Dimensionless.
  double min_rotation_free_parallax_noise_ratio = 4.0;
  // The refined motion's standard deviations (Gauss-Newton covariance of the
  // epipolar residuals at their robustly estimated noise) allowed: translation
  // direction and rotation of T_c0_c1, degrees. A well-conditioned start has
  // ~0.5 deg and ~0.2 deg; beyond these the motion is "not yet" known.
  double max_direction_std_deg = 1.0;
  double max_rotation_std_deg = 0.5;
  // The direction gate when the motion is a homography's (planar_resolved):
  // points on a plane constrain the epipolar fit the std comes from only
  // weakly, so it reads 1.5 to 2.2 deg where the wall of suite A starts well
  // (docs/bitvo.md). Degrees.
  double planar_max_direction_std_deg = 2.5;
  // Epipolar RANSAC threshold on the Sampson distance, pixels. Sampson error
  // is ~N(0, sigma) for pixel noise sigma: 2 px is 4 sigma at 0.5 px, 2 sigma at 1 px.
  double ransac_threshold_px = 2.0;
  double ransac_confidence = 0.999;   // probability in (0, 1)
  // RANSAC samples at most (count). 500 reach the confidence for up to ~57 %
  // outliers; a call on garbage matches costs ~500 x 0.2 ms.
  int ransac_max_iterations = 500;
  // Epipolar inliers needed (count, and fraction of the valid matches).
  int min_inliers = 40;
  double min_inlier_ratio = 0.4;
  // Triangulated points: max reprojection error in each view (pixels) and min
  // parallax of a single point (degrees; lower ones are dropped, not failed).
  double max_reprojection_px = 2.0;
  double min_point_parallax_deg = 0.5;
  // Fraction of the epipolar inliers that must triangulate in front of both
  // cameras within max_reprojection_px (low-parallax drops excluded).
  double min_triangulated_ratio = 0.8;
  // Pose ambiguity: among the 4 decompositions of E, the runner-up's count of
  // points in front of both cameras over the winner's must be at most this.
  double max_pose_ambiguity = 0.7;
  // Planar scene test: if a homography explains at least this fraction of
  // the epipolar inliers (transfer error within ransac_threshold_px), the
  // motion is taken from its decompositions (the 5-point solution of a plane
  // can be the wrong one of two): a decomposition is physically valid if at
  // least planar_visible_ratio of those points triangulate in front of both
  // cameras; two distinct valid ones -> AmbiguousPose, one -> used. Fractions.
  double planar_ratio = 0.8;
  double planar_visible_ratio = 0.95;
  // With a plane_normal_c0 hint (initialize_two_view), the valid
  // decomposition whose normal is within this angle of it, and nearer than
  // the other's, is used instead of AmbiguousPose. Degrees, in (0, 90).
  double planar_hint_max_deg = 10.0;
  // Refine R, t on the inliers (Levenberg-Marquardt on the Sampson error)
  // and re-select the inliers with the refined model.
  bool refine = true;
  double fx = 257.27;  // pixels, default sensor (256x256)
  double fy = 258.0;   // pixels
  ScaleNormalisation scale = ScaleNormalisation::MedianDepth;
  void validate() const;  // throws std::invalid_argument naming the field
};

enum class InitStatus {
  Ok,
  InvalidInput,       // xn0 and xn1 differ in size
  TooFewMatches,      // fewer than min_matches finite matches
  TooLittleParallax,  // "not yet": too little parallax (min_median_parallax_deg, min_rotation_free_parallax_deg,
                      // min_rotation_free_parallax_noise_ratio) or the motion not yet determined well enough
                      // (max_direction_std_deg, max_rotation_std_deg)
  EssentialFailed,    // OpenCV found no essential matrix
  TooFewInliers,      // epipolar inliers below min_inliers or min_inlier_ratio
  AmbiguousPose,      // no clear winner among the motions consistent with the data
  BadTriangulation,   // too few points in front of both cameras with small reprojection
};

const char* to_string(InitStatus s);

struct InitResult {
  InitStatus status = InitStatus::TooFewMatches;
  SE3 T_c0_c1;                            // second camera in the first's frame (identity unless Ok)
  std::vector<Eigen::Vector3d> points_c0;  // triangulated points, c0 frame, normalised scale (empty unless Ok)
  std::vector<int> match;                  // index into xn0/xn1 of each point of points_c0
  std::vector<uint8_t> inlier;             // per input match: 1 if an epipolar inlier of the final model
  int matches = 0;                         // finite input matches
  int inliers = 0;                         // epipolar inliers of the final model (count of inlier == 1)
  double median_parallax_deg = 0;          // over the inliers, rotation compensated with the estimated R
  double rotation_free_parallax_deg = 0;   // same, compensated with the best pure rotation instead (over all
                                           // matches if the pre-check stopped it)
  double noise_px = 0;                     // robust std of the inliers' epipolar residuals (>= 0.3)
  double rotation_std_deg = 0;             // predicted std of the rotation of T_c0_c1
  double direction_std_deg = 0;            // predicted std of the direction of T_c0_c1.p
  double pose_ambiguity = 0;               // runner-up / winner cheirality count among E's 4 poses
                                           // (not a gate when planar_resolved)
  double homography_ratio = 0;             // fraction of the inliers a homography explains
  bool planar = false;                     // homography_ratio >= planar_ratio: the planar test ran
  bool planar_resolved = false;            // the motion is the homography's unique valid decomposition
  // The plane normals (c0 frame, unit, away from c0: n . X > 0 on the plane) of the homography's valid
  // decompositions, when the planar test ran; two of them make the pose
  // ambiguous unless a plane_normal_c0 hint picks one.
  std::vector<Eigen::Vector3d> plane_normals_c0;
  double rms_reprojection_px = 0;          // over points_c0 and both views
  // Factor applied to the unit-baseline reconstruction: points_c0 and
  // T_c0_c1.p are scale_normaliser times their |t| = 1 values, so
  // |T_c0_c1.p| = scale_normaliser (1 for ScaleNormalisation::Baseline).
  double scale_normaliser = 0;
};

// The two-view initialisation. Matches with a non-finite coordinate are
// ignored (inlier 0). Fills the diagnostics reached before a failure. Order
// of the checks: matches; rotation-free parallax of all matches (cheap);
// 5-point RANSAC (cv::findEssentialMat) and its inliers; rotation-free
// parallax of the inliers; cv::recoverPose and our count of E's 4 poses;
// planar test (homography); parallax with the motion's rotation; clear
// winner; refinement and re-selection of the inliers; parallax again;
// predicted accuracy and noise-relative parallax; triangulation; scale.
// ~5-6 ms CPU for 200 matches (docs/bitvo_init.md), 0.05 ms when the
// pre-check says "not yet".
// plane_normal_c0: optional unit normal of the scene plane in c0, known from
// elsewhere (bitvo::Odometry takes the one that stays put over several
// attempts on the same reference: the twin's turns with the motion); it
// decides between two valid decompositions of a planar scene.
InitResult initialize_two_view(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1,
                               const InitOptions& o, const Eigen::Vector3d* plane_normal_c0 = nullptr);

// Cheap per-frame pre-checks (no RANSAC, O(n)).
// Median over the finite matches of the angle between the ray of xn0 and the
// ray of xn1 rotated by q_c0_c1 (identity: raw ray angles; a gyro rotation
// compensates the camera's turn), degrees; 0 if there is no finite match.
double median_parallax_deg(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1,
                           const Eigen::Quaterniond& q_c0_c1 = Eigen::Quaterniond::Identity());
// The rotation R_c0_c1 that best explains the matches as a pure rotation:
// least squares on the unit rays (Kabsch), refitted three times on the matches
// within 3x the median angle to shed outliers. Identity without 2 finite matches.
Eigen::Quaterniond fit_rotation_only(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1);
// median_parallax_deg after fit_rotation_only: the parallax no pure rotation explains.
double rotation_free_parallax_deg(const std::vector<Eigen::Vector2d>& xn0, const std::vector<Eigen::Vector2d>& xn1);

}  // namespace bitvo
