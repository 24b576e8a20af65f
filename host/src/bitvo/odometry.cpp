#include "bitvo/odometry.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>

namespace bitvo {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;
constexpr double kMaskOut = std::numeric_limits<double>::quiet_NaN();  // matcher: takes part in nothing

// unit_ is chosen again only once the scene depth has drifted this far from
// it: within it the solvers stay conditioned and the options' depth limits
// (1e-3 to 1e3 of the unit) clear of the scene, and each change perturbs the
// solvers' rounding, which this tracker amplifies (with 16, 60 s of `curve`
// at 50 FPS lost track after a change at 28 s; with 64 it keeps its map).
constexpr double kUnitBand = 64;
// Unambiguous wide matches needed to fit the image's rotation while initialising (flow_rotation).
constexpr int kMinFlowMatches = 20;

bool finite_cov(const Eigen::Matrix<double, 6, 6>& c) { return c.allFinite() && c.diagonal().minCoeff() > 0; }

}  // namespace

const char* to_string(TrackingStatus s) {
  switch (s) {
    case TrackingStatus::Initializing: return "initializing";
    case TrackingStatus::Initialized: return "initialized";
    case TrackingStatus::Tracking: return "tracking";
    case TrackingStatus::Lost: return "lost";
    case TrackingStatus::BadFrame: return "bad_frame";
    case TrackingStatus::BadTimestamp: return "bad_timestamp";
  }
  return "?";
}

void OdometryOptions::validate() const {
  auto need = [](bool ok, const char* what) {
    if (!ok) throw std::invalid_argument(std::string("OdometryOptions: ") + what);
  };
  need(camera.width > 0 && camera.height > 0 && camera.fx > 0 && camera.fy > 0, "camera must have a positive size and focal lengths");
  need(wide_radius_px >= match.radius_px && wide_radius_px <= 64, "wide_radius_px must be in [match.radius_px, 64]");
  need(min_inliers >= 6, "min_inliers must be >= 6");
  need(max_lost_frames >= 1, "max_lost_frames must be >= 1");
  need(first_map_depth > 0 && std::isfinite(first_map_depth), "first_map_depth must be > 0");
  need(init_every_frames >= 1, "init_every_frames must be >= 1");
  need(init_max_frames >= 2, "init_max_frames must be >= 2");
  need(init_flow_radius_px >= track_match.radius_px && init_flow_radius_px <= 64,
       "init_flow_radius_px must be in [track_match.radius_px, 64]");
  need(planar_twin_min_deg > 0 && planar_twin_min_deg < 90, "planar_twin_min_deg must be in (0, 90)");
  need(planar_normal_tol_deg > 0 && planar_normal_tol_deg < planar_twin_min_deg,
       "planar_normal_tol_deg must be in (0, planar_twin_min_deg)");
  need(planar_votes >= 0, "planar_votes must be >= 0");
  need(new_point_min_parallax_deg > 0 && new_point_min_parallax_deg < 90, "new_point_min_parallax_deg must be in (0, 90)");
  need(starving_inliers >= min_inliers, "starving_inliers must be >= min_inliers");
  need(starving_parallax_deg > 0 && starving_parallax_deg <= new_point_min_parallax_deg,
       "starving_parallax_deg must be in (0, new_point_min_parallax_deg]");
  need(gyro_starving_parallax_deg > 0 && gyro_starving_parallax_deg <= new_point_min_parallax_deg,
       "gyro_starving_parallax_deg must be in (0, new_point_min_parallax_deg]");
  need(kf_min_tracked_share > 0 && kf_min_tracked_share <= 1, "kf_min_tracked_share must be in (0, 1]");
  need(kf_baseline_ratio > 0, "kf_baseline_ratio must be > 0");
  need(kf_max_frames >= 1, "kf_max_frames must be >= 1");
  need(ba_window >= 3, "ba_window must be >= 3");
  need(max_map_points >= 50, "max_map_points must be >= 50");
  need(point_max_misses >= 1, "point_max_misses must be >= 1");
  need(track_max_misses >= 0, "track_max_misses must be >= 0");
  need(max_tracks >= 1, "max_tracks must be >= 1");
  need(local_map_frames >= 1, "local_map_frames must be >= 1");
  descriptor.validate();
  match.validate();
  track_match.validate();
  pose.validate();
  init.validate();
  triangulation.validate();
  ba.validate();
}

Odometry::Odometry(const OdometryOptions& o)
    : opt_(o), anchor_scale_(o.first_map_depth) {
  opt_.validate();
  set_kf_depth(opt_.first_map_depth);
  const double fx = opt_.camera.fx, fy = opt_.camera.fy;
  opt_.pose.fx = opt_.init.fx = opt_.triangulation.fx = opt_.ba.fx = fx;
  opt_.pose.fy = opt_.init.fy = opt_.triangulation.fy = opt_.ba.fy = fy;
  const int W = opt_.camera.width, H = opt_.camera.height;
  xn_table_.resize(static_cast<size_t>(W) * static_cast<size_t>(H));
  for (int r = 0; r < H; ++r)
    for (int c = 0; c < W; ++c)
      xn_table_[static_cast<size_t>(r) * static_cast<size_t>(W) + static_cast<size_t>(c)] =
          opt_.camera.unproject(Eigen::Vector2d(c, r)).head<2>();
}

int Odometry::map_points() const {
  int n = 0;
  for (const Point& p : points_) n += p.alive;
  return n;
}

Eigen::Vector2d Odometry::xn_of(const Eigen::Vector2d& px) const {
  const int c = static_cast<int>(px.x()), r = static_cast<int>(px.y());
  return xn_table_[static_cast<size_t>(r) * static_cast<size_t>(opt_.camera.width) + static_cast<size_t>(c)];
}

SE3 Odometry::predict(int64_t t_ns) const {
  if (!have_velocity_) return T_last_;
  const double dt = static_cast<double>(t_ns - t_last_ns_) * 1e-9;
  return T_last_ * SE3{exp_so3(v_rot_ * dt), v_trans_ * dt};
}

void Odometry::set_last_pose(const SE3& T) {
  T_last_ = T;
  t_last_ns_ = t_frame_ns_;
  gyro_q_ = Eigen::Quaterniond::Identity();
  gyro_var_ = 0;
  gyro_ok_ = true;
}

FrameStats Odometry::process(const readout::SensorFrame& f, const RotationIncrement* gyro) {
  const auto start = std::chrono::steady_clock::now();
  FrameStats s;
  s.t_ns = f.t_ns;
  auto finish = [&]() {
    s.map_id = map_id_;
    s.map_points = map_points();
    s.keyframes = keyframes();
    s.tracks = static_cast<int>(phase_ == Phase::Initializing ? ref_tracks_.size() : tracks_.size());
    s.time_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
    return s;
  };
  if (have_stamp_ && f.t_ns <= last_t_ns_) {
    s.status = TrackingStatus::BadTimestamp;
    s.T_v_c = T_last_;
    gyro_ok_ = false;  // the increments no longer line up with the frames
    return finish();
  }
  if (gyro && std::isfinite(gyro->sigma_rad) && gyro->sigma_rad > 0 && gyro->q_cprev_c.coeffs().allFinite() &&
      gyro->q_cprev_c.norm() > 1e-12) {
    gyro_q_ = (gyro_q_ * gyro->q_cprev_c.normalized()).normalized();
    gyro_var_ += gyro->sigma_rad * gyro->sigma_rad;
  } else {
    gyro_ok_ = false;
  }
  have_stamp_ = true;
  last_t_ns_ = f.t_ns;
  ++frame_;
  s.corners = static_cast<int>(f.corners.size());

  kp_px_.clear();
  kp_xn_.clear();
  kp_desc_.clear();
  if (f.width == opt_.camera.width && f.height == opt_.camera.height) {
    for (const Keypoint& k : describe(f, opt_.descriptor)) {
      if (!k.valid) continue;
      kp_px_.push_back(k.px);
      kp_desc_.push_back(k.desc);
      kp_xn_.push_back(xn_of(k.px));
    }
  }
  s.keypoints = static_cast<int>(kp_px_.size());
  if (s.keypoints < 6) {
    // A dead frame (black, saturated) says nothing: tracking counts it lost;
    // initialisation keeps its reference, whose tracks resume in the next
    // frame (clearing it made one black frame in 20 block initialisation).
    if (phase_ == Phase::Tracking) lost(s, predict(f.t_ns));
    s.status = TrackingStatus::BadFrame;
    return finish();
  }
  t_frame_ns_ = f.t_ns;
  if (phase_ == Phase::Initializing)
    try_initialize(s);
  else
    track(s);
  return finish();
}

void Odometry::start_reference() {
  ref_tracks_.clear();
  for (size_t i = 0; i < kp_px_.size(); ++i) {
    Track t;
    t.px = kp_px_[i];
    t.xq = t.xn0 = t.xn = kp_xn_[i];
    t.desc = kp_desc_[i];
    t.kp = static_cast<int>(i);
    ref_tracks_.push_back(t);
  }
  ref_frame_ = frame_;
  ref_t_ns_ = t_frame_ns_;
  planar_attempts_.clear();
}

const Eigen::Vector3d* Odometry::voted_normal(const InitResult& r) const {
  const auto angle_to = [](const Eigen::Vector3d& n, const PlanarAttempt& a) {
    return std::min(ray_angle_deg(n, a.n[0]), ray_angle_deg(n, a.n[1]));
  };
  int votes[2] = {0, 0};
  for (const PlanarAttempt& a : planar_attempts_) {
    if (a.parallax_deg > 0.5 * r.rotation_free_parallax_deg) continue;
    for (int i = 0; i < 2; ++i)
      if (angle_to(r.plane_normals_c0[static_cast<size_t>(i)], a) < opt_.planar_normal_tol_deg &&
          angle_to(r.plane_normals_c0[static_cast<size_t>(1 - i)], a) > opt_.planar_twin_min_deg)
        ++votes[i];
  }
  for (int i = 0; i < 2; ++i)
    if (opt_.planar_votes > 0 && votes[i] >= opt_.planar_votes && votes[1 - i] == 0)
      return &r.plane_normals_c0[static_cast<size_t>(i)];
  return nullptr;
}

void Odometry::try_initialize(FrameStats& s) {
  s.status = TrackingStatus::Initializing;
  s.init_status = last_init_status_;
  if (ref_tracks_.empty()) {
    start_reference();
    return;
  }
  std::vector<uint8_t> taken(kp_px_.size(), 0);
  s.track_matches = follow(ref_tracks_, taken);
  if (static_cast<int>(ref_tracks_.size()) < opt_.init.min_matches || frame_ - ref_frame_ > opt_.init_max_frames) {
    s.init_status = last_init_status_ = InitStatus::TooFewMatches;
    start_reference();
    return;
  }
  if ((frame_ - ref_frame_) % opt_.init_every_frames != 0) return;
  std::vector<Eigen::Vector2d> xn0, xn1;
  std::vector<size_t> fresh;  // tracks seen in this frame: only they describe the current view
  for (size_t i = 0; i < ref_tracks_.size(); ++i)
    if (ref_tracks_[i].misses == 0) fresh.push_back(i);
  if (static_cast<int>(fresh.size()) < opt_.init.min_matches) return;
  for (size_t i : fresh) {
    xn0.push_back(ref_tracks_[i].xn0);
    xn1.push_back(ref_tracks_[i].xn);
  }
  InitResult r = initialize_two_view(xn0, xn1, opt_.init);
  if (r.status == InitStatus::AmbiguousPose && r.plane_normals_c0.size() == 2) {
    planar_attempts_.push_back({r.rotation_free_parallax_deg, {r.plane_normals_c0[0], r.plane_normals_c0[1]}});
    if (const Eigen::Vector3d* n = voted_normal(r)) {  // a second attempt, only while a vote holds
      const Eigen::Vector3d hint = *n;
      r = initialize_two_view(xn0, xn1, opt_.init, &hint);
    }
  }
  s.init_status = last_init_status_ = r.status;
  if (r.status != InitStatus::Ok) return;

  // The map: the reference camera at the anchor, points scaled to anchor_scale_.
  drop_map();
  const double k = anchor_scale_;
  const SE3 T0 = anchor_, T1 = anchor_ * SE3{r.T_c0_c1.q, k * r.T_c0_c1.p};
  Keyframe kf0{next_kf_id_++, T0, {}}, kf1{next_kf_id_++, T1, {}};
  std::vector<uint8_t> used(kp_px_.size(), 0);
  std::vector<Eigen::Vector3d> P;
  std::vector<Eigen::Vector2d> X;
  for (size_t i = 0; i < r.points_c0.size(); ++i) {
    const size_t j = fresh[static_cast<size_t>(r.match[i])];
    Point p;
    p.p_v = anchor_ * (k * r.points_c0[i]);
    p.desc = ref_tracks_[j].desc;
    p.last_frame = frame_;
    const int id = static_cast<int>(points_.size());
    points_.push_back(p);
    kf0.obs.emplace_back(id, ref_tracks_[j].xn0);
    kf1.obs.emplace_back(id, ref_tracks_[j].xn);
    if (ref_tracks_[j].kp >= 0) used[static_cast<size_t>(ref_tracks_[j].kp)] = 1;
    P.push_back(p.p_v);
    X.push_back(ref_tracks_[j].xn);
  }
  kfs_ = {kf0, kf1};
  ref_tracks_.clear();
  phase_ = Phase::Tracking;
  ++map_id_;
  lost_ = 0;
  const double dt = static_cast<double>(t_frame_ns_ - ref_t_ns_) * 1e-9;
  const SE3 d = T0.inverse() * T1;
  v_rot_ = log_so3(d.q) / dt;
  v_trans_ = d.p / dt;
  have_velocity_ = true;
  set_last_pose(T1);
  inliers_at_kf_ = static_cast<int>(P.size());
  last_kf_frame_ = frame_;
  set_kf_depth(median_depth(T1));
  s.status = TrackingStatus::Initialized;
  s.pose_valid = true;
  s.scene_depth = kf_depth_;
  s.T_v_c = T1;
  s.inliers = static_cast<int>(P.size());
  Eigen::Matrix<double, 6, 6> cov;
  if (pose_covariance(P, X, std::vector<uint8_t>(P.size(), 1), T1, opt_.pose.fx, opt_.pose.fy, opt_.pose.pixel_sigma_px,
                      opt_.pose.min_depth * unit_, &cov))
    s.covariance = cov;
  tracks_.clear();
  spawn_tracks(used);
}

void Odometry::track(FrameStats& s) {
  const SE3 T_pred = predict(t_frame_ns_);
  const SE3 T_c_v = T_pred.inverse();
  std::vector<Eigen::Vector2d> qpx;
  std::vector<uint64_t> qd;
  std::vector<int> qpt;
  const double W = opt_.camera.width, H = opt_.camera.height;
  for (size_t i = 0; i < points_.size(); ++i) {
    const Point& p = points_[i];
    if (!p.alive || frame_ - p.last_frame > opt_.local_map_frames) continue;
    Eigen::Vector2d uv;
    if (!opt_.camera.project(T_c_v * p.p_v, &uv)) continue;
    if (uv.x() < kPatchRadius || uv.y() < kPatchRadius || uv.x() > W - 1 - kPatchRadius || uv.y() > H - 1 - kPatchRadius)
      continue;
    qpx.push_back(uv);
    qd.push_back(p.desc);
    qpt.push_back(static_cast<int>(i));
  }
  std::vector<Match> m = match_in_radius(qpx, qd, kp_px_, kp_desc_, opt_.match);
  if (static_cast<int>(m.size()) < 2 * opt_.min_inliers) {
    MatchOptions wide = opt_.match;
    wide.radius_px = opt_.wide_radius_px;
    std::vector<Match> m2 = match_in_radius(qpx, qd, kp_px_, kp_desc_, wide);
    if (m2.size() > m.size()) m = std::move(m2);
  }
  s.map_matches = static_cast<int>(m.size());
  const double u = unit_;  // solved in units of the scene depth (see unit_)
  std::vector<Eigen::Vector3d> P;
  std::vector<Eigen::Vector2d> X;
  for (const Match& x : m) {
    P.push_back(points_[static_cast<size_t>(qpt[static_cast<size_t>(x.query)])].p_v / u);
    X.push_back(kp_xn_[static_cast<size_t>(x.train)]);
  }
  SE3 T_start{T_pred.q, T_pred.p / u};
  RotationPrior rot;
  const bool use_gyro = gyro_ok_ && gyro_var_ > 0;
  if (use_gyro) {
    rot.q_v_c = (T_last_.q * gyro_q_).normalized();
    rot.sigma_rad = std::sqrt(gyro_var_);
    T_start.q = rot.q_v_c;  // the gyro predicts the rotation better than constant velocity
  }
  PoseResult pr = optimize_pose(P, X, T_start, opt_.pose, use_gyro ? &rot : nullptr);
  pr.T_v_c.p *= u;
  pr.covariance.topRows<3>() *= u;  // [dp; dtheta]: dp is in units of u
  pr.covariance.leftCols<3>() *= u;
  const bool ok = (pr.status == PoseStatus::Ok || pr.status == PoseStatus::NotConverged) && pr.inliers >= opt_.min_inliers &&
                  finite_cov(pr.covariance) && pr.T_v_c.p.allFinite() && pr.T_v_c.q.coeffs().allFinite();
  // Every projected point is a chance to be seen: count misses, reset on inlier matches.
  std::vector<uint8_t> matched(qpt.size(), 0);
  for (const Match& x : m) matched[static_cast<size_t>(x.query)] = 1;
  if (!ok) {
    lost(s, T_pred);
    return;
  }
  s.status = TrackingStatus::Tracking;
  s.pose_valid = true;
  s.gyro_prior = use_gyro;
  s.scene_depth = kf_depth_;
  s.T_v_c = pr.T_v_c;
  s.covariance = pr.covariance;
  s.inliers = pr.inliers;
  s.rms_px = pr.rms_px;
  lost_ = 0;

  std::vector<uint8_t> used(kp_px_.size(), 0);
  std::vector<std::pair<int, int>> inlier_pairs;  // (point, keypoint)
  for (size_t i = 0; i < m.size(); ++i) {
    Point& p = points_[static_cast<size_t>(qpt[static_cast<size_t>(m[i].query)])];
    if (pr.inlier[i]) {
      p.desc = kp_desc_[static_cast<size_t>(m[i].train)];  // follow the descriptor's slow change
      p.misses = 0;
      p.last_frame = frame_;
      used[static_cast<size_t>(m[i].train)] = 1;
      inlier_pairs.emplace_back(qpt[static_cast<size_t>(m[i].query)], m[i].train);
    } else {
      ++p.misses;
    }
  }
  for (size_t i = 0; i < qpt.size(); ++i)
    if (!matched[i]) ++points_[static_cast<size_t>(qpt[i])].misses;
  for (Point& p : points_)
    if (p.alive && p.misses > opt_.point_max_misses) p.alive = false;

  // Motion model from the last tracked pose.
  const double dt = static_cast<double>(t_frame_ns_ - t_last_ns_) * 1e-9;
  if (dt > 0) {
    const SE3 d = T_last_.inverse() * pr.T_v_c;
    v_rot_ = log_so3(d.q) / dt;
    v_trans_ = d.p / dt;
    have_velocity_ = true;
  }
  const SE3 T_c_cprev = pr.T_v_c.inverse() * T_last_;
  set_last_pose(pr.T_v_c);

  s.track_matches = update_tracks(used, T_c_cprev);

  const double share = inliers_at_kf_ > 0 ? static_cast<double>(pr.inliers) / inliers_at_kf_ : 0.0;
  const double baseline = (pr.T_v_c.p - kfs_.back().T_v_c.p).norm() / kf_depth_;
  if (share < opt_.kf_min_tracked_share || baseline > opt_.kf_baseline_ratio || frame_ - last_kf_frame_ >= opt_.kf_max_frames)
    add_keyframe(pr.T_v_c, inlier_pairs, s);
}

void Odometry::lost(FrameStats& s, const SE3& T_pred) {
  s.status = TrackingStatus::Lost;
  s.pose_valid = false;
  s.T_v_c = T_pred;
  if (++lost_ < opt_.max_lost_frames) return;
  // Re-initialise: the next map starts where the motion model puts this frame
  // (the new reference), at the scene depth seen from there.
  anchor_ = T_pred;
  anchor_scale_ = median_depth(T_pred);
  drop_map();
  phase_ = Phase::Initializing;
  have_velocity_ = false;
  lost_ = 0;
  start_reference();
}

void Odometry::drop_map() {
  points_.clear();
  tracks_.clear();
  kfs_.clear();
}

std::optional<SE3> Odometry::flow_rotation(const std::vector<Track>& tracks, const std::vector<Eigen::Vector2d>& qpx,
                                           const std::vector<uint64_t>& qd,
                                           const std::vector<Eigen::Vector2d>& train) const {
  MatchOptions wide = opt_.track_match;
  wide.radius_px = opt_.init_flow_radius_px;
  wide.ratio_test = true;  // only the unambiguous matches say how the image moved
  wide.mutual_best = true;
  const std::vector<Match> m = match_in_radius(qpx, qd, train, kp_desc_, wide);
  if (static_cast<int>(m.size()) < kMinFlowMatches) return std::nullopt;
  std::vector<Eigen::Vector2d> from, to;
  for (const Match& x : m) {
    from.push_back(tracks[static_cast<size_t>(x.query)].xq);
    to.push_back(kp_xn_[static_cast<size_t>(x.train)]);
  }
  // fit_rotation_only gives q_prev_cur (ray_prev = q * ray_cur); the tracks move by its inverse.
  return SE3{fit_rotation_only(from, to).conjugate(), Eigen::Vector3d::Zero()};
}

int Odometry::follow(std::vector<Track>& tracks, std::vector<uint8_t>& taken, const SE3* T_c_cprev) {
  std::vector<Eigen::Vector2d> train = kp_px_;
  for (size_t i = 0; i < train.size(); ++i)
    if (taken[i]) train[i] = Eigen::Vector2d(kMaskOut, kMaskOut);
  std::vector<Eigen::Vector2d> qpx(tracks.size());
  std::vector<uint64_t> qd(tracks.size());
  for (size_t i = 0; i < tracks.size(); ++i) {
    qpx[i] = tracks[i].px;
    qd[i] = tracks[i].desc;
  }
  std::optional<SE3> move;
  if (opt_.predict_tracks) move = T_c_cprev ? std::optional<SE3>(*T_c_cprev) : flow_rotation(tracks, qpx, qd, train);
  if (move) {
    const double z = kf_depth_;  // a track's own depth is unknown; a rotation moves every depth alike
    for (size_t i = 0; i < tracks.size(); ++i) {
      Track& t = tracks[i];
      const Eigen::Vector3d X = *move * Eigen::Vector3d(z * t.xq.x(), z * t.xq.y(), z);
      Eigen::Vector2d uv;
      if (X.z() > 0 && opt_.camera.project(X, &uv)) {
        qpx[i] = t.px = uv;
        t.xq = X.head<2>() / X.z();
      }
    }
  }
  const std::vector<Match> m = match_in_radius(qpx, qd, train, kp_desc_, opt_.track_match);
  std::vector<int> hit(tracks.size(), -1);
  for (const Match& x : m) hit[static_cast<size_t>(x.query)] = x.train;
  std::vector<Track> next;
  next.reserve(tracks.size());
  for (size_t i = 0; i < tracks.size(); ++i) {
    Track& t = tracks[i];
    const int k = hit[i];
    if (k < 0) {
      t.kp = -1;
      if (++t.misses > opt_.track_max_misses) continue;
      next.push_back(std::move(t));
      continue;
    }
    t.px = kp_px_[static_cast<size_t>(k)];
    t.xq = t.xn = kp_xn_[static_cast<size_t>(k)];
    t.desc = kp_desc_[static_cast<size_t>(k)];
    t.kp = k;
    t.misses = 0;
    ++t.length;
    taken[static_cast<size_t>(k)] = 1;
    next.push_back(std::move(t));
  }
  tracks = std::move(next);
  return static_cast<int>(m.size());
}

int Odometry::update_tracks(const std::vector<uint8_t>& used, const SE3& T_c_cprev) {
  // Frame-to-frame matching of the unmapped tracks against the keypoints no map point took.
  kp_taken_ = used;
  return follow(tracks_, kp_taken_, &T_c_cprev);
}

void Odometry::spawn_tracks(const std::vector<uint8_t>& taken) {
  // New tracks start at a keyframe, from the keypoints nothing else claimed.
  const int64_t kf = kfs_.back().id;
  for (size_t i = 0; i < kp_px_.size() && tracks_.size() < static_cast<size_t>(opt_.max_tracks); ++i) {
    if (taken[i]) continue;
    Track t;
    t.px = kp_px_[i];
    t.xq = t.xn0 = t.xn = kp_xn_[i];
    t.desc = kp_desc_[i];
    t.kp = static_cast<int>(i);
    t.kf_obs.emplace_back(kf, kp_xn_[i]);
    tracks_.push_back(std::move(t));
  }
}

const Odometry::Keyframe* Odometry::keyframe_by_id(int64_t id) const {
  for (const Keyframe& k : kfs_)
    if (k.id == id) return &k;
  return nullptr;
}

void Odometry::promote_tracks(FrameStats& s) {
  // At a keyframe: every track records its position; those with enough
  // parallax since their first keyframe are triangulated over all of them.
  Keyframe& now = kfs_.back();
  // Records at keyframes that left the window are never read again (their
  // poses are gone): dropped, else a track followed for minutes without
  // gaining parallax (a hovering camera) grows a record every keyframe.
  // Window ids are increasing, so "left" is "older than the first".
  const int64_t oldest = kfs_.front().id;
  for (Track& t : tracks_) std::erase_if(t.kf_obs, [oldest](const auto& o) { return o.first < oldest; });
  const double starving_deg = s.gyro_prior ? opt_.gyro_starving_parallax_deg : opt_.starving_parallax_deg;
  const bool starving = s.inliers < opt_.starving_inliers;
  const bool earlier_rays = (s.gyro_prior && opt_.gyro_promote_on_earlier_rays) ||
                            (starving && opt_.starving_promote_on_earlier_rays);
  const double min_deg = starving ? starving_deg : opt_.new_point_min_parallax_deg;
  const double cos_min = std::cos(min_deg * kDeg);
  const double u = unit_;
  std::vector<Track> keep;
  keep.reserve(tracks_.size());
  std::vector<SE3> poses;
  std::vector<Eigen::Vector2d> xns;
  std::vector<int64_t> ids;
  for (Track& t : tracks_) {
    if (t.misses > 0) {  // not seen in this keyframe: nothing to record
      keep.push_back(std::move(t));
      continue;
    }
    t.kf_obs.emplace_back(now.id, t.xn);
    poses.clear();
    xns.clear();
    ids.clear();
    for (const auto& [id, xn] : t.kf_obs)
      if (const Keyframe* k = keyframe_by_id(id)) {
        poses.push_back(SE3{k->T_v_c.q, k->T_v_c.p / u});  // in units of the scene depth (see unit_)
        xns.push_back(xn);
        ids.push_back(id);
      }
    if (poses.size() < 2) {  // its first keyframe left the window: start again from here
      t.kf_obs.assign(1, {now.id, t.xn});
      keep.push_back(std::move(t));
      continue;
    }
    const size_t judged = earlier_rays ? poses.size() - 2 : poses.size() - 1;  // the last ray the angle is judged on
    const Eigen::Vector3d r0 = (poses.front().q * Eigen::Vector3d(xns.front().x(), xns.front().y(), 1.0)).normalized();
    const Eigen::Vector3d r1 = (poses[judged].q * Eigen::Vector3d(xns[judged].x(), xns[judged].y(), 1.0)).normalized();
    if (judged == 0 || r0.dot(r1) > cos_min) {
      keep.push_back(std::move(t));
      continue;
    }
    Eigen::Vector3d p;
    const TriangulationStatus ts = triangulate_multiview(poses, xns, opt_.triangulation, &p);
    if (ts == TriangulationStatus::TooLittleParallax) {
      keep.push_back(std::move(t));
      continue;
    }
    if (ts != TriangulationStatus::Ok) {
      ++s.rejected_points;  // inconsistent rays: a wrong match, dropped
      continue;
    }
    Point np;
    np.p_v = p * u;
    np.desc = t.desc;
    np.last_frame = frame_;
    const int pid = static_cast<int>(points_.size());
    points_.push_back(np);
    for (size_t i = 0; i < ids.size(); ++i)
      for (Keyframe& k : kfs_)
        if (k.id == ids[i]) k.obs.emplace_back(pid, xns[i]);
    ++s.new_points;
  }
  tracks_ = std::move(keep);
  // Bound the map: the points not seen for longest go first.
  int alive = map_points();
  if (alive > opt_.max_map_points) {
    std::vector<std::pair<int64_t, size_t>> age;
    for (size_t i = 0; i < points_.size(); ++i)
      if (points_[i].alive) age.emplace_back(points_[i].last_frame, i);
    std::sort(age.begin(), age.end());
    for (size_t i = 0; i < age.size() && alive > opt_.max_map_points; ++i, --alive) points_[age[i].second].alive = false;
  }
}

void Odometry::add_keyframe(const SE3& T, const std::vector<std::pair<int, int>>& inlier_pairs, FrameStats& s) {
  Keyframe kf{next_kf_id_++, T, {}};
  for (const auto& [pt, kp] : inlier_pairs) kf.obs.emplace_back(pt, kp_xn_[static_cast<size_t>(kp)]);
  kfs_.push_back(std::move(kf));
  if (static_cast<int>(kfs_.size()) > opt_.ba_window) kfs_.erase(kfs_.begin());  // only the window is kept
  promote_tracks(s);
  local_ba();
  spawn_tracks(kp_taken_);
  s.keyframe = true;
  inliers_at_kf_ = s.inliers;
  last_kf_frame_ = frame_;
  set_kf_depth(median_depth(kfs_.back().T_v_c));
  compact_points();
}

void Odometry::local_ba() {
  if (kfs_.size() < 3) return;
  const double u = unit_;
  std::vector<BAKeyframe> bk;
  std::vector<int> pt_index(points_.size(), -1);
  std::vector<BAPoint> bp;
  std::vector<int> bp_id;
  std::vector<BAObservation> obs;
  for (size_t k = 0; k < kfs_.size(); ++k) {
    bk.push_back(BAKeyframe{SE3{kfs_[k].T_v_c.q, kfs_[k].T_v_c.p / u}, k < 2});  // two fixed keyframes hold the gauge and the scale
    for (const auto& [pt, xn] : kfs_[k].obs) {
      if (pt < 0 || static_cast<size_t>(pt) >= points_.size() || !points_[static_cast<size_t>(pt)].alive) continue;
      int& idx = pt_index[static_cast<size_t>(pt)];
      if (idx < 0) {
        idx = static_cast<int>(bp.size());
        bp.push_back(BAPoint{points_[static_cast<size_t>(pt)].p_v / u, false});
        bp_id.push_back(pt);
      }
      obs.push_back(BAObservation{static_cast<int>(k), idx, xn});
    }
  }
  if (obs.size() < 20) return;
  // A point seen by one keyframe of the window has no depth there: hold it
  // (else it slides along its ray and drags the scale of the next poses).
  std::vector<int> nobs(bp.size(), 0);
  for (const BAObservation& o : obs) ++nobs[static_cast<size_t>(o.point)];
  for (size_t j = 0; j < bp.size(); ++j) bp[j].fixed = nobs[j] < 2;
  const BAResult r = bundle_adjust(bk, bp, obs, opt_.ba);
  if (r.status != BAStatus::Ok && r.status != BAStatus::BudgetReached) return;
  for (size_t k = 0; k < kfs_.size(); ++k) kfs_[k].T_v_c = SE3{bk[k].T_v_c.q, bk[k].T_v_c.p * u};
  std::vector<int> bad(bp.size(), 0), seen(bp.size(), 0);
  for (size_t i = 0; i < obs.size(); ++i) {
    ++seen[static_cast<size_t>(obs[i].point)];
    if (i < r.outlier.size() && r.outlier[i]) ++bad[static_cast<size_t>(obs[i].point)];
  }
  for (size_t j = 0; j < bp.size(); ++j) {
    Point& p = points_[static_cast<size_t>(bp_id[j])];
    if ((seen[j] >= 2 && 2 * bad[j] > seen[j]) || !bp[j].p_v.allFinite()) {
      p.alive = false;  // mostly inconsistent with the keyframes: culled
      continue;
    }
    p.p_v = bp[j].p_v * u;
  }
}

void Odometry::set_kf_depth(double d) {
  if (!(d > 0) || !std::isfinite(d)) return;  // median_depth() never gives one; kept as it was
  kf_depth_ = d;
  if (d > kUnitBand * unit_ || d * kUnitBand < unit_) unit_ = std::exp2(std::round(std::log2(d)));
}

double Odometry::median_depth(const SE3& T) const {
  const SE3 T_c_v = T.inverse();
  std::vector<double> z;
  for (const Point& p : points_)
    if (p.alive && frame_ - p.last_frame <= opt_.local_map_frames) {
      const double d = (T_c_v * p.p_v).z();
      if (d > 0 && std::isfinite(d)) z.push_back(d);
    }
  if (z.empty()) return anchor_scale_;
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
  return z[z.size() / 2];
}

void Odometry::compact_points() {
  // Dead points are removed and ids renumbered (keyframe observations follow),
  // so memory stays flat over long runs.
  std::vector<int> remap(points_.size(), -1);
  std::vector<Point> live;
  live.reserve(points_.size());
  for (size_t i = 0; i < points_.size(); ++i)
    if (points_[i].alive) {
      remap[i] = static_cast<int>(live.size());
      live.push_back(points_[i]);
    }
  for (Keyframe& kf : kfs_) {
    std::vector<std::pair<int, Eigen::Vector2d>> o;
    for (const auto& [pt, xn] : kf.obs)
      if (pt >= 0 && static_cast<size_t>(pt) < remap.size() && remap[static_cast<size_t>(pt)] >= 0)
        o.emplace_back(remap[static_cast<size_t>(pt)], xn);
    kf.obs = std::move(o);
  }
  points_ = std::move(live);
}

}  // namespace bitvo
