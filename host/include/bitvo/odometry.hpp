// BIT-VO on the host (issue 5, docs/bitvo.md): monocular visual odometry on
// what the focal plane reads out, corners and a binary edge map, never
// intensities.
//
// Each frame:
//  1. BIT descriptors of the corners (bitvo/descriptor.hpp); pixels to
//     undistorted normalised coordinates through a per-pixel table (corners
//     are integer pixels).
//  2. Map-to-frame matching: the map points seen lately are projected with a
//     constant-velocity motion prior and matched within a small radius
//     (bitvo/matcher.hpp); a wider radius is tried when too few match.
//  3. Tracking: the Huber-robust pose of the matched points with its 6x6
//     covariance (bitvo/pose_optimizer.hpp).
//  4. Frame-to-frame tracks of the corners that match no map point, looked
//     for where the tracked motion moves them (predict_tracks). Tracks
//     start at keyframes and record their position at every keyframe they
//     pass; once the rays at the first and the latest keyframe are far
//     enough apart (rotation compensated), the track is triangulated over
//     all its keyframes (bitvo/triangulation.hpp) and becomes a map point
//     observed by them, so bundle adjustment constrains it from birth.
//  5. Keyframes when the tracked share falls, the baseline grows relative to
//     the scene depth, or too many frames have passed; each keyframe runs a
//     small local bundle adjustment (bitvo/bundle_adjust.hpp) over the last
//     keyframes (the oldest two held fixed: gauge and scale), and points
//     that keep failing are culled.
// Initialisation tracks the corners of a reference frame (moved by the
// image's rotation) until the 5-point algorithm (bitvo/initializer.hpp)
// accepts the two views; a plane's two motions are told apart by the normal
// that stays put over the attempts (planar_votes). After
// `max_lost_frames` frames without a pose, the map is dropped and BIT-VO
// re-initialises; the new map is anchored where the motion model puts the
// new reference frame and scaled to the scene depth seen from there, so the
// trajectory goes on (status Lost, then
// Initializing, then Tracking again, with a new map_id).
//
// Conventions (bitvo/types.hpp): v the vision frame (the first camera's
// frame for the first map, arbitrary scale), T_v_c the camera pose; the
// covariance is of [dp; dtheta] with p = p_hat + dp (v frame, map units) and
// q = q_hat * Exp(dtheta) (camera frame, rad). Timestamps int64_t ns.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <vector>

#include "bitvo/bundle_adjust.hpp"
#include "bitvo/descriptor.hpp"
#include "bitvo/initializer.hpp"
#include "bitvo/matcher.hpp"
#include "bitvo/pose_optimizer.hpp"
#include "bitvo/triangulation.hpp"
#include "bitvo/types.hpp"
#include "dataset/camera.hpp"
#include "readout/sensor_frame.hpp"

namespace bitvo {

struct OdometryOptions {
  // The sensor's camera; fx, fy of pose, init, triangulation and ba are set
  // from it by Odometry (their own values are ignored).
  dataset::PinholeRadTan camera = dataset::seed_sensor_camera();
  DescriptorOptions descriptor;
  // Both radii stay below the 3 px between the corners of the suite's 5 cm
  // checkerboards seen from 4 m: the rotation-invariant descriptors of those
  // corners are alike, so a wider radius lets a point slip to its neighbour
  // whenever FAST misses it for a frame, and the slips add up to drift
  // (with 4 and 3 px, half of suite A's points on texture seed 2 had slipped
  // 2.4 px by the time they were mapped: docs/bitvo.md).
  MatchOptions match = [] {
    MatchOptions m;  // map-to-frame matching around the motion prior
    m.radius_px = 2.5;  // px: the prior is within a few tenths of a pixel at 300 FPS
    m.ratio_test = true;
    m.mutual_best = true;
    return m;
  }();
  // Frame-to-frame matching of tracks around their predicted position (the
  // last one moved with the tracked motion at the scene depth), so the radius
  // only covers the corners' one-pixel jitter (integer positions); no ratio test.
  MatchOptions track_match = [] {
    MatchOptions m;
    m.radius_px = 1.5;
    return m;
  }();
  // Tracks are looked for where the tracked motion (initialising: the image's
  // rotation, init_flow_radius_px) moves them; false: at their last position,
  // as until 2026-12-25 (an ablation; the tests of the filter's defences use
  // it, with the radii of then, for the failures they need).
  bool predict_tracks = true;
  double wide_radius_px = 12.0;        // px, retry radius when fewer than 2 min_inliers map matches
  // The depth limits of pose, triangulation and ba (min_depth, max_depth) are
  // in units of the scene depth (a power of 2 within a factor 64 of its
  // median), not of the map.
  PoseOptions pose;
  InitOptions init;
  TriangulationOptions triangulation = [] {
    TriangulationOptions t;
    t.min_parallax_deg = 0.5;  // deg: the promotion thresholds below decide; this only refuses near-parallel rays
    return t;
  }();
  BAOptions ba = [] {
    BAOptions b;
    // Iterations, not time, bound it (a time budget would make runs differ);
    // the time limit is only a safety net.
    b.max_time_s = 1.0;
    b.max_iterations = 5;
    return b;
  }();
  int min_inliers = 12;                // a frame with fewer pose inliers is lost, >= 6
  int max_lost_frames = 10;            // consecutive lost frames before re-initialisation, >= 1
  int init_every_frames = 3;           // frames between 5-point attempts while initialising, >= 1
  int init_max_frames = 600;           // frames before the reference frame is renewed, >= 2
  // While initialising, the reference's tracks are predicted by the image's
  // rotation, fitted to their unambiguous matches within this radius: the
  // most a corner moves in a frame at the lowest frame rate served (50 FPS).
  double init_flow_radius_px = 6.0;    // px, in [track_match.radius_px, 64]
  // A plane seen from two views has two valid motions (InitStatus::AmbiguousPose);
  // a wall filling the view makes it the common start. Over the attempts on one
  // reference the true plane normal (reference camera frame) stays put while
  // the twin's turns with the motion. An attempt's candidate normal is used
  // (as the hint of initialize_two_view) once at least planar_votes earlier
  // attempts with at most half its rotation-free parallax had a normal within
  // planar_normal_tol_deg of it and both their normals beyond
  // planar_twin_min_deg of the other candidate, and none voted the other way.
  double planar_normal_tol_deg = 5.0;  // deg, in (0, planar_twin_min_deg)
  double planar_twin_min_deg = 15.0;   // deg, < 90
  int planar_votes = 3;                // >= 0; 0: never (a planar start stays AmbiguousPose)
  double new_point_min_parallax_deg = 2.0;  // deg, rotation-compensated ray angle that promotes a track
  // When the map runs short (fewer pose inliers than starving_inliers), tracks
  // are promoted from starving_parallax_deg: noisier points beat losing track.
  // In a turn the view renews within a second and the visible map falls to a
  // few dozen points unless new ones come in early (30 lost scale on suite E).
  int starving_inliers = 100;               // >= min_inliers
  double starving_parallax_deg = 1.0;       // deg, in (0, new_point_min_parallax_deg]
  // The same while tracking with the gyro's rotation (FrameStats::gyro_prior):
  // the keyframes' rotations then hold, so the rotation-compensated angle is
  // right at smaller angles, and a turn's map refills sooner (unaided, 0.5
  // does not help: docs/bitvo.md).
  double gyro_starving_parallax_deg = 0.5;  // deg, in (0, new_point_min_parallax_deg]
  // A track is triangulated from all its keyframe rays; promoted on the same
  // rays, it is picked for the noise that widens its angle, so its depth
  // comes out short, and in a turn, where the map is all new points, the
  // scale shrinks. While tracking with the gyro's rotation the angle is
  // judged without the newest ray (promotion one keyframe later). Unaided,
  // the delay starves suite A's map (9 % on texture seed 1: docs/bitvo.md),
  // except at the starving angle, where the newest ray's noise is the
  // largest share of the angle: judged without it there, suite G's map no
  // longer shrinks by 15 % after its turn (starving_promote_on_earlier_rays).
  bool gyro_promote_on_earlier_rays = true;
  bool starving_promote_on_earlier_rays = true;
  double kf_min_tracked_share = 0.6;   // keyframe when inliers / inliers at the last keyframe drop below, (0, 1]
  double kf_baseline_ratio = 0.05;     // keyframe when baseline / median depth exceeds, > 0
  int kf_max_frames = 20;              // keyframe at least every this many frames, >= 1
  int ba_window = 12;                  // keyframes kept and bundle-adjusted, >= 3
  int max_map_points = 2000;           // oldest points are dropped beyond it, >= 50
  // Map units: the median scene depth the first map is scaled to (later maps
  // continue the previous one's scale), > 0. Only the unit of the output.
  double first_map_depth = 1.0;
  int point_max_misses = 8;            // consecutive frames a visible point may go unmatched, >= 1
  int track_max_misses = 5;            // consecutive frames a track may go unmatched (FAST flickers), >= 0
  // Unmapped tracks kept, >= 1. Tracks that never gain parallax fill the list;
  // a full list spawns nothing new at keyframes and the map stops growing
  // (at 1,500 with 1,300 corners a frame, suite A lost its scale).
  int max_tracks = 2500;
  int local_map_frames = 90;           // points not seen for this many frames are not projected, >= 1
  void validate() const;               // throws std::invalid_argument naming the field
};

enum class TrackingStatus {
  Initializing,  // no map yet (collecting parallax); no pose
  Initialized,   // this frame made the map (two-view init); pose valid
  Tracking,      // pose valid
  Lost,          // too few inliers; pose is the motion prediction, not valid
  BadFrame,      // no usable corners or no edge map; pose not valid
  BadTimestamp   // not after the previous frame's stamp: ignored
};
const char* to_string(TrackingStatus s);

struct FrameStats {
  int64_t t_ns = 0;
  TrackingStatus status = TrackingStatus::Initializing;
  bool pose_valid = false;
  SE3 T_v_c;                                                       // camera in the vision frame
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();  // [dp; dtheta]
  int map_id = 0;              // increments at every (re-)initialisation
  int corners = 0;             // corners read out
  int keypoints = 0;           // of which with a valid descriptor
  int map_matches = 0;         // map-to-frame matches
  int inliers = 0;             // pose inliers
  int track_matches = 0;       // frame-to-frame matches of unmapped tracks
  int tracks = 0;              // unmapped corner tracks alive after the frame
  int new_points = 0;          // map points created this frame
  int rejected_points = 0;     // tracks with enough parallax whose triangulation failed its checks
  int map_points = 0;          // map size after the frame
  int keyframes = 0;           // keyframes of the current map
  bool keyframe = false;       // this frame became a keyframe
  double rms_px = 0;           // pose reprojection RMS over the inliers
  // Median depth of the visible map seen from the last keyframe (map units,
  // along the camera's z); 0 without a pose. What a rotation error about x or
  // y trades against sideways translation (fusion::add_ambiguity_noise).
  double scene_depth = 0;
  bool gyro_prior = false;     // tracking used the gyro's rotation (Odometry::process)
  double time_us = 0;          // host time spent on the frame (steady clock)
  InitStatus init_status = InitStatus::TooFewMatches;  // while initialising: the last attempt's verdict
};

// The camera's rotation from the previous frame's stamp to this frame's, as a
// gyro measures it (gyro-aided tracking): q_cprev_c maps this frame's camera
// into the previous frame's; sigma_rad is the std of its error per axis.
struct RotationIncrement {
  Eigen::Quaterniond q_cprev_c = Eigen::Quaterniond::Identity();
  double sigma_rad = 0;  // rad, > 0 and finite, else the increment counts as missing
};

class Odometry {
 public:
  explicit Odometry(const OdometryOptions& o = {});
  // With `gyro` on every frame, tracking adds the rotation since the last
  // tracked pose (the increments chained, their variances summed) as a prior
  // (bitvo::RotationPrior): the map alone weakly tells a rotation from the
  // sideways translation it mimics (docs/bitvo.md). A frame without one (or
  // with an invalid one) breaks the chain until the next tracked pose.
  FrameStats process(const readout::SensorFrame& f, const RotationIncrement* gyro = nullptr);
  const OdometryOptions& options() const { return opt_; }
  int map_points() const;
  int keyframes() const { return static_cast<int>(kfs_.size()); }

 private:
  struct Point {
    Eigen::Vector3d p_v = Eigen::Vector3d::Zero();
    uint64_t desc = 0;
    int misses = 0;
    int64_t last_frame = 0;
    bool alive = true;
  };
  struct Track {  // an unmapped corner followed frame to frame
    // px: where it is looked for next (its last match, moved with the
    // camera's motion while tracking); xq: the same point undistorted
    // normalised; xn0, xn: its first and last matched observation.
    Eigen::Vector2d px, xq, xn0, xn;
    uint64_t desc = 0;
    int length = 1;
    int misses = 0;  // consecutive frames without a match
    int kp = -1;     // its keypoint in the current frame, -1 if unmatched
    std::vector<std::pair<int64_t, Eigen::Vector2d>> kf_obs;  // (keyframe id, xn) at each keyframe passed
  };
  struct Keyframe {
    int64_t id = 0;
    SE3 T_v_c;
    std::vector<std::pair<int, Eigen::Vector2d>> obs;  // (point, xn)
  };
  enum class Phase { Initializing, Tracking };

  Eigen::Vector2d xn_of(const Eigen::Vector2d& px) const;
  void start_reference();
  void try_initialize(FrameStats& s);
  void track(FrameStats& s);
  // Returns the matches; T_c_cprev is this frame's camera from the last
  // tracked one's, the tracks' last frame.
  int update_tracks(const std::vector<uint8_t>& used, const SE3& T_c_cprev);
  // Matches tracks to the current keypoints not in `taken` (which gains the
  // matched ones); unmatched tracks are kept for up to track_max_misses
  // frames. Each track is first moved by T_c_cprev at the scene depth
  // kf_depth_, or without one by flow_rotation (else it is looked for at its
  // last position): corners of a checkerboard a few pixels apart look alike,
  // so a track must be looked for where it is, in a small radius. Returns the
  // number of matches.
  int follow(std::vector<Track>& tracks, std::vector<uint8_t>& taken, const SE3* T_c_cprev = nullptr);
  // Without a pose (initialising): the rotation that moves the tracks (their
  // query positions qpx, descriptors qd) onto their unambiguous matches
  // within init_flow_radius_px, as a T_c_cprev; none with too few of them.
  std::optional<SE3> flow_rotation(const std::vector<Track>& tracks, const std::vector<Eigen::Vector2d>& qpx,
                                   const std::vector<uint64_t>& qd, const std::vector<Eigen::Vector2d>& train) const;
  void promote_tracks(FrameStats& s);
  void spawn_tracks(const std::vector<uint8_t>& used);
  const Keyframe* keyframe_by_id(int64_t id) const;
  void add_keyframe(const SE3& T, const std::vector<std::pair<int, int>>& inlier_pairs, FrameStats& s);
  void local_ba();
  double median_depth(const SE3& T) const;
  void drop_map();
  SE3 predict(int64_t t_ns) const;
  void compact_points();
  void lost(FrameStats& s, const SE3& T_pred);
  void set_kf_depth(double d);  // and unit_ when kf_depth_ has left its band

  OdometryOptions opt_;
  std::vector<Eigen::Vector2d> xn_table_;  // per pixel (row-major), undistorted normalised
  Phase phase_ = Phase::Initializing;
  int map_id_ = 0;
  int64_t frame_ = 0;
  bool have_stamp_ = false;
  int64_t last_t_ns_ = 0;
  // Current frame's keypoints.
  std::vector<Eigen::Vector2d> kp_px_, kp_xn_;
  std::vector<uint64_t> kp_desc_;
  // Initialisation.
  std::vector<Track> ref_tracks_;
  int64_t ref_frame_ = 0, ref_t_ns_ = 0;
  int64_t t_frame_ns_ = 0;  // stamp of the frame being processed
  InitStatus last_init_status_ = InitStatus::TooFewMatches;
  struct PlanarAttempt {  // an AmbiguousPose attempt on the current reference
    double parallax_deg = 0;   // InitResult::rotation_free_parallax_deg
    Eigen::Vector3d n[2];      // the two valid plane normals, reference camera frame
  };
  std::vector<PlanarAttempt> planar_attempts_;
  // The normal the earlier attempts agree on (see planar_votes), or null.
  const Eigen::Vector3d* voted_normal(const InitResult& r) const;
  SE3 anchor_;              // pose of the next map's first camera
  double anchor_scale_;     // scene depth the next map is scaled to
  // Map.
  std::vector<Point> points_;
  std::vector<Track> tracks_;
  std::vector<Keyframe> kfs_;
  int64_t next_kf_id_ = 0;
  std::vector<uint8_t> kp_taken_;  // current keypoints claimed by a map point or a track
  int inliers_at_kf_ = 0;
  int64_t last_kf_frame_ = 0;
  double kf_depth_ = 1;  // median scene depth at the last keyframe, map units
  // A power of 2 within a factor 64 of kf_depth_. A monocular map's unit is
  // arbitrary and its scale drifts (docs/bitvo.md), so nothing may depend on
  // it: pose, triangulation and bundle adjustment are solved in units of
  // unit_ (Ceres' tolerances and trust region, the DLT's algebraic error and
  // the options' depth limits are not unit-free). A power of 2 rescales
  // exactly, so maps in units 2^k apart give the same bits. With limits in
  // map units every new point was refused once the map had shrunk to their
  // size, and a run of `curve` lost its map for good after 130 s.
  double unit_ = 1;
  // Motion model.
  bool have_velocity_ = false;
  SE3 T_last_;              // last tracked pose
  int64_t t_last_ns_ = 0;
  Eigen::Vector3d v_rot_ = Eigen::Vector3d::Zero(), v_trans_ = Eigen::Vector3d::Zero();  // per second
  // Gyro rotation since T_last_ (q_clast_c) and its variance, per axis (rad^2);
  // gyro_ok_ while every frame since brought an increment.
  Eigen::Quaterniond gyro_q_ = Eigen::Quaterniond::Identity();
  double gyro_var_ = 0;
  bool gyro_ok_ = false;
  void set_last_pose(const SE3& T);  // T_last_ and t_last_ns_, and restarts the gyro chain
  int lost_ = 0;
};

}  // namespace bitvo
