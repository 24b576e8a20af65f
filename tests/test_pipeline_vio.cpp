// BIT-VIO end to end (tools/pipeline/vio_run.hpp): simulator -> emulated
// SCAMP-5 front end -> BIT-VO -> iterated EKF with the simulated IMU, scored
// against the ground truth as evo would. Also: the screening of bad IMU
// samples (counted exactly), the repair of broken VO covariances, the
// moving-start initialisation and determinism. The full A..H table is in
// docs/results.md (bitvio run).
#include <catch2/catch.hpp>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "pipeline/faults.hpp"
#include "pipeline/vio_run.hpp"
#include "sim/suite.hpp"

namespace {

sim::Sequence make_sequence(const std::string& spec, double duration_s = 0, uint64_t texture_seed = 1) {
  sim::SequenceOptions so;
  so.duration_s = duration_s > 0 ? duration_s : sim::path_from_spec(spec)->duration();
  so.textures.seed = texture_seed;
  return sim::Sequence(sim::path_from_spec(spec), so);
}

pipeline::VioRunResult run(const std::string& spec, double duration_s = 0, const pipeline::VioRunOptions& o = {}) {
  sim::Sequence seq = make_sequence(spec, duration_s);
  pipeline::SimSource src(seq, spec);
  return pipeline::run_vio(src, o);
}

bool all_finite(const eval::Trajectory& t) {
  for (const eval::Pose& p : t)
    if (!p.p_w_b.allFinite() || !p.q_w_b.coeffs().allFinite()) return false;
  return true;
}

// Corrupts the IMU of another source: NaN samples, spikes, duplicated
// stamps and one gap, each at known sample indices (never adjacent), and
// counts what it did.
class FaultySource final : public pipeline::FrameSource {
 public:
  explicit FaultySource(pipeline::FrameSource& in) : in_(in) {}
  bool next(pipeline::SourceFrame& f) override {
    if (!in_.next(f)) return false;
    std::vector<fusion::ImuSample> out;
    for (const fusion::ImuSample& s : f.imu) {
      const size_t k = index_++;
      if (k >= 1200 && k < 1224) {  // a 60 ms gap (24 samples at 400 Hz): over EkfOptions::max_imu_gap_s
        gap_dropped_ = true;
        continue;
      }
      fusion::ImuSample c = s;
      if (k > 200 && k % 97 == 0) {
        c.acc.x() = std::numeric_limits<double>::quiet_NaN();
        ++nan_;
      } else if (k > 200 && k % 151 == 0) {
        c.acc += Eigen::Vector3d(0, 0, 120.0);  // a jump far beyond max_acc_jump_m_s2, for one sample
        ++spikes_;
      }
      out.push_back(c);
      if (k > 200 && k % 173 == 0 && k % 97 != 0 && k % 151 != 0) {
        out.push_back(c);  // the same stamp twice
        ++dups_;
      }
    }
    f.imu = std::move(out);
    return true;
  }
  size_t size() const override { return in_.size(); }
  dataset::PinholeRadTan camera() const override { return in_.camera(); }
  std::string name() const override { return in_.name(); }
  std::optional<pipeline::ImuInfo> imu() const override { return in_.imu(); }
  size_t nan_ = 0, spikes_ = 0, dups_ = 0;
  bool gap_dropped_ = false;

 private:
  pipeline::FrameSource& in_;
  size_t index_ = 0;
};

// BIT-VO as it was until 2026-12-25: map points matched within 4 px, tracks
// within 3 px of their last position, a planar start never decided by votes,
// starving promotions on the newest ray.
// Its points then slipped to neighbouring checkerboard corners, and the
// rotation errors, off-scale poses and scale collapses that the filter's
// defences below are tested on came from those slips (docs/bitvo.md). The
// cases keep them, with the 0.2 s relative interval they were found at.
pipeline::VioRunOptions slipping_bitvo(pipeline::VioRunOptions o = {}) {
  o.relative_interval_s = 0.2;
  bitvo::OdometryOptions& b = o.vo.odometry;
  b.match.radius_px = 4.0;
  b.track_match.radius_px = 3.0;
  b.predict_tracks = false;
  b.planar_votes = 0;
  b.starving_promote_on_earlier_rays = false;
  b.init.planar_max_direction_std_deg = b.init.max_direction_std_deg;
  return o;
}

// One sequence of the suite under source faults, with the refit after
// refit_outliers off-scale gated poses (0: never).
pipeline::VioRunResult run_faulty(const char* name, const pipeline::SourceFaultOptions& so, int refit_outliers,
                                  pipeline::VioRunOptions o = {}) {
  sim::Sequence seq = make_sequence(name);
  pipeline::SimSource sim_src(seq, name);
  pipeline::FaultySource src(sim_src, so);
  o.scale_refit_outliers = refit_outliers;
  return pipeline::run_vio(src, o);
}
}  // namespace

TEST_CASE("BIT-VIO on suite F: metric, below BIT-VO, and far smoother", "[pipeline][vio]") {
  sim::Sequence seq = make_sequence("F");
  pipeline::SimSource src(seq, "F");
  std::vector<pipeline::VioFrame> frames;
  const pipeline::VioRunOptions o;
  const pipeline::VioRunResult r = pipeline::run_vio(src, o, [&](const pipeline::VioFrame& f) { frames.push_back(f); });
  REQUIRE(r.init == pipeline::VioInit::Still);
  REQUIRE(r.vo.ate_sim3.has_value());
  REQUIRE(r.bitvio_se3.has_value());
  REQUIRE(r.imu_only_se3.has_value());
  const double L = r.vo.path_length_m;
  INFO("BIT-VO Sim(3) " << r.vo.ate_sim3->ate_trans_m.rmse << " m, BIT-VIO SE(3) " << r.bitvio_se3->ate_trans_m.rmse
                        << " m, IMU-only " << r.imu_only_se3->ate_trans_m.rmse << " m, path " << L << " m, jitter "
                        << r.jitter_bitvo_m << " / " << r.jitter_bitvio_m << " m, lambda " << r.lambda_initial << " -> "
                        << r.lambda_final << ", updates " << r.updates << ", NIS " << r.mean_nis);
  CHECK(r.bitvio_se3->ate_trans_m.rmse < r.vo.ate_sim3->ate_trans_m.rmse);
  CHECK(r.bitvio_se3->ate_trans_m.rmse < r.imu_only_se3->ate_trans_m.rmse);
  // Like for like: over only the frames where BIT-VO has a pose.
  REQUIRE(r.bitvio_se3_on_bitvo_frames.has_value());
  CHECK(r.bitvio_se3_on_bitvo_frames->pairs == r.vo.estimate.size());
  CHECK(r.bitvio_se3_on_bitvo_frames->ate_trans_m.rmse < r.vo.ate_sim3->ate_trans_m.rmse);
  // The target: 1 % of the path (SE(3)); measured 0.53 % on F (docs/results.md).
  CHECK(r.bitvio_se3->ate_trans_m.rmse <= 0.01 * L);
  CHECK(r.jitter_bitvio_m * 5 <= r.jitter_bitvo_m);
  CHECK(r.updates >= 10);
  CHECK(r.mean_nis > 1.0);
  CHECK(r.mean_nis < 20.0);
  CHECK(r.warnings.total() - r.warnings.vo_outliers == 0);
  CHECK(all_finite(r.bitvio));
  // The report's figures are those of the written trajectories: one pose per
  // frame from the filter's start.
  CHECK(r.bitvio.size() == r.imu_only.size());
  CHECK(r.bitvio_se3->pairs == r.bitvio.size());

  // The published pose takes each correction over output_smoothing_s: its
  // offset from the filter's pose decays exactly exponentially between
  // updates, and it does not jump where the filter does.
  const double tau = o.output_smoothing_s;
  REQUIRE(tau > 0);
  CHECK(r.jitter_bitvio_m * 5 <= r.jitter_bitvio_filter_m);
  size_t decays = 0, jumps = 0;
  for (size_t k = 1; k < frames.size(); ++k) {
    const pipeline::VioFrame &a = frames[k - 1], &b = frames[k];
    if (!a.valid || !b.valid) continue;
    const Eigen::Vector3d off_a = a.T_w_c.p_w_b - a.T_w_c_filter.p_w_b, off_b = b.T_w_c.p_w_b - b.T_w_c_filter.p_w_b;
    const double dt = static_cast<double>(b.T_w_c.t_ns - a.T_w_c.t_ns) * 1e-9;
    const Eigen::Vector3d step_filter = b.T_w_c_filter.p_w_b - a.T_w_c_filter.p_w_b;
    if (!b.updated) {
      ++decays;
      REQUIRE((off_b - std::exp(-dt / tau) * off_a).norm() <= 1e-9);
      continue;
    }
    // At an update, the published step is the filter's motion without the
    // correction: under 1 cm at the suite's speeds, and under half the
    // filter's own step where that shows a jump (over 5 mm).
    const double step = (b.T_w_c.p_w_b - a.T_w_c.p_w_b).norm();
    CHECK(step < 0.01);
    if (step_filter.norm() > 0.005) {
      ++jumps;
      CHECK(step < 0.5 * step_filter.norm());
    }
  }
  CHECK(decays > 1000);
  CHECK(jumps >= 3);
  double max_off = 0;
  for (const pipeline::VioFrame& f : frames)
    if (f.valid) max_off = std::max(max_off, (f.T_w_c.p_w_b - f.T_w_c_filter.p_w_b).norm());
  INFO("largest offset " << max_off << " m, jumps over 5 mm " << jumps);
  CHECK(max_off < 0.05);
}

TEST_CASE("BIT-VIO on gyro-aided BIT-VO: suite B in the room of texture seed 2 within 1.5 % of the path", "[pipeline][vio]") {
  // With unaided BIT-VO the filter gates most of B's relative poses there
  // (their rotation errors pair with sideways translation) and ends at
  // 7.4 % of the path (docs/results.md); the gyro prior removes that pairing.
  sim::Sequence seq = make_sequence("B", 0, 2);
  pipeline::SimSource src(seq, "B");
  pipeline::VioRunOptions o;
  o.vo.gyro_aided = true;
  const pipeline::VioRunResult r = pipeline::run_vio(src, o);
  REQUIRE(r.bitvio_se3.has_value());
  INFO("BIT-VIO SE(3) " << r.bitvio_se3->ate_trans_m.rmse << " m, path " << r.vo.path_length_m << " m, updates "
                        << r.updates << ", gyro frames " << r.vo.gyro_frames << " of " << r.vo.tracked);
  REQUIRE(r.bitvio_se3->ate_trans_m.rmse <= 0.015 * r.vo.path_length_m);
  REQUIRE(r.vo.gyro_frames + 1 == r.vo.tracked);
  REQUIRE(r.vo.gyro_faults == 0);
  REQUIRE(r.updates >= 10);
  REQUIRE(all_finite(r.bitvio));
}

TEST_CASE("gyro-aided BIT-VO's relative poses: the translation conditioned on the gyro's rotation is consistent with the truth",
          "[pipeline][vio]") {
  // With the rotation fixed by the gyro, the points' rotation-translation
  // ambiguity is not in the translation's error: its marginal covariance
  // claims directions wider than they are, with a coupling to rotation that
  // the errors lack. Conditioned on the rotation
  // (fusion::condition_on_rotation, VioRunOptions::condition_gyro_poses) the
  // NEES of the relative poses the filter is given is near its 2 dof at the
  // gyro-aided variance factor 2, and some 40x lower unconditioned. The
  // rotation's stays far below its 3 dof on purpose: its error is the
  // gyro's, which the filter already holds.
  pipeline::VioRunOptions o;
  o.vo.gyro_aided = true;
  REQUIRE(o.condition_gyro_poses);  // the default
  REQUIRE(o.gyro_vo_covariance_scale == 2.0);
  const pipeline::VioRunResult c = run("B", 0, o);
  // The gyro-aided factor, not the unaided one, scales these poses: at twice
  // it the NEES falls to about half (the scale noise is added after).
  o.gyro_vo_covariance_scale = 4.0;
  o.vo_covariance_scale = 1000.0;
  const pipeline::VioRunResult c4 = run("B", 0, o);
  o = pipeline::VioRunOptions{};
  o.vo.gyro_aided = true;
  o.condition_gyro_poses = false;
  const pipeline::VioRunResult u = run("B", 0, o);
  const pipeline::RelativeNees &nc = c.relative_nees, &nu = u.relative_nees, &n4 = c4.relative_nees;
  INFO("conditioned: " << nc.poses << " poses, direction " << nc.direction << ", rotation " << nc.rotation
                       << "; unconditioned: " << nu.poses << " poses, direction " << nu.direction
                       << "; factor 4: " << n4.poses << " poses, direction " << n4.direction);
  REQUIRE(n4.poses >= 12);
  REQUIRE(n4.direction > 0.4 * nc.direction);
  REQUIRE(n4.direction < 0.6 * nc.direction);
  REQUIRE(nc.poses >= 12);
  REQUIRE(nu.poses >= 12);
  REQUIRE(nc.direction > 0.8);
  REQUIRE(nc.direction < 4.5);
  REQUIRE(nu.direction < 0.4);
  REQUIRE(nc.rotation < 0.1);
  REQUIRE(c.warnings.vo_covariance_rejected == 0);
}

TEST_CASE("BIT-VIO: bad IMU samples are counted exactly, repaired or dropped, and the run stays sound",
          "[pipeline][vio]") {
  const double duration = 4.0;
  const pipeline::VioRunResult clean = run("C", duration);
  sim::Sequence seq = make_sequence("C", duration);
  pipeline::SimSource inner(seq, "C");
  FaultySource src(inner);
  const pipeline::VioRunResult r = pipeline::run_vio(src, pipeline::VioRunOptions{});
  REQUIRE(src.gap_dropped_);
  REQUIRE(src.nan_ > 5);
  REQUIRE(src.spikes_ > 5);
  REQUIRE(src.dups_ > 5);
  CHECK(r.warnings.imu_nonfinite == src.nan_);
  CHECK(r.warnings.imu_spikes == src.spikes_);
  CHECK(r.warnings.imu_out_of_order == src.dups_);
  // A NaN sample removes one of the 2.5 ms steps (5 ms: no gap); the 60 ms hole is one gap.
  CHECK(r.warnings.imu_gaps == 1);
  CHECK(r.warnings.filter_failures == 0);
  CHECK(all_finite(r.bitvio));
  CHECK(all_finite(r.imu_only));
  REQUIRE(clean.bitvio_se3.has_value());
  REQUIRE(r.bitvio_se3.has_value());
  INFO("clean " << clean.bitvio_se3->ate_trans_m.rmse << " m, with faults " << r.bitvio_se3->ate_trans_m.rmse << " m");
  CHECK(r.bitvio_se3->ate_trans_m.rmse < 1.5 * clean.bitvio_se3->ate_trans_m.rmse + 0.005);
}

TEST_CASE("BIT-VIO: broken VO covariances are repaired or rejected, with a count", "[pipeline][vio]") {
  pipeline::VioWarnings w;
  fusion::Matrix6d S = fusion::Matrix6d::Identity() * 1e-4;
  S(0, 1) = 2e-5;  // asymmetric
  std::optional<fusion::Matrix6d> r = pipeline::repair_pose_covariance(S, 2.0, &w);
  REQUIRE(r);
  CHECK(((*r) - r->transpose()).norm() == 0.0);
  CHECK((*r)(0, 1) == Approx(2.0 * 1e-5));  // the mean of the two, scaled
  CHECK(w.vo_covariance_repaired == 1);
  // Indefinite: the negative eigenvalue is clamped, the positive ones kept.
  fusion::Matrix6d N = fusion::Matrix6d::Identity();
  N(5, 5) = -1.0;
  r = pipeline::repair_pose_covariance(N, 1.0, &w);
  REQUIRE(r);
  Eigen::SelfAdjointEigenSolver<fusion::Matrix6d> es(*r);
  CHECK(es.eigenvalues().minCoeff() > 0);
  CHECK(es.eigenvalues().maxCoeff() == Approx(1.0));
  CHECK((*r)(0, 0) == Approx(1.0));
  CHECK(w.vo_covariance_repaired == 2);
  // A valid one passes unchanged (times the scale) and is not counted.
  r = pipeline::repair_pose_covariance(fusion::Matrix6d::Identity(), 3.0, &w);
  REQUIRE(r);
  CHECK(((*r) - 3.0 * fusion::Matrix6d::Identity()).norm() == 0.0);
  CHECK(w.vo_covariance_repaired == 2);
  // Non-finite or without any positive direction: rejected.
  fusion::Matrix6d bad = fusion::Matrix6d::Identity();
  bad(2, 2) = std::numeric_limits<double>::infinity();
  CHECK_FALSE(pipeline::repair_pose_covariance(bad, 1.0, &w));
  CHECK_FALSE(pipeline::repair_pose_covariance(-fusion::Matrix6d::Identity(), 1.0, &w));
  CHECK(w.vo_covariance_rejected == 2);
  // The map's unit does not matter: a map 1e-9 the size (translation
  // variances 1e-18 of the rotation's) is as valid, and is not clamped up to
  // the rotation's eigenvalues.
  fusion::Matrix6d tiny = fusion::Matrix6d::Identity() * 1e-4;
  tiny.topLeftCorner<3, 3>() *= 1e-18;
  tiny(0, 1) = tiny(1, 0) = 0.5e-22;
  r = pipeline::repair_pose_covariance(tiny, 1.0, &w);
  REQUIRE(r);
  CHECK(((*r) - tiny).norm() == 0.0);
  CHECK(w.vo_covariance_repaired == 2);
  // ... and its repair keeps the unit: an indefinite rotation block is clamped,
  // the translation left at its own size.
  tiny(5, 5) = -1e-4;
  r = pipeline::repair_pose_covariance(tiny, 1.0, &w);
  REQUIRE(r);
  CHECK(w.vo_covariance_repaired == 3);
  CHECK((*r)(0, 0) == Approx(1e-22));
  CHECK((*r)(5, 5) > 0);
  CHECK((*r)(5, 5) < 1e-12);
}

TEST_CASE("BIT-VIO: a sequence that starts moving never starts the filter on a wrong scale", "[pipeline][vio]") {
  // A '+' chain starts at full speed: no still start, so the pipeline tries
  // the visual-inertial alignment (fusion/vi_align.hpp) on BIT-VO's poses.
  // BIT-VO's scale wanders by tens of percent within a second, which the
  // alignment's constant-scale model cannot explain: it must say so
  // (NotObservable) rather than start the filter, or, if it starts, agree with
  // BIT-VO's own Sim(3) scale. (On exact poses it recovers lambda to 0.1 %:
  // tests/test_fusion_vi_align.cpp.)
  const pipeline::VioRunResult r = run("zigzag+straight", 4.0);
  REQUIRE(r.vo.ate_sim3.has_value());
  REQUIRE(r.align_status.has_value());
  INFO("alignment: " << fusion::to_string(*r.align_status) << ", lambda " << r.lambda_initial << ", BIT-VO Sim(3) scale "
                     << r.vo.ate_sim3->alignment.s);
  CHECK(r.init != pipeline::VioInit::Still);
  if (r.init == pipeline::VioInit::Aligned) {
    CHECK(r.lambda_initial * r.vo.ate_sim3->alignment.s == Approx(1.0).epsilon(0.3));
  } else {
    CHECK(r.init == pipeline::VioInit::None);
    CHECK(*r.align_status == fusion::ViAlignStatus::NotObservable);
    CHECK(r.bitvio.empty());
  }
  CHECK(all_finite(r.bitvio));
}

TEST_CASE("BIT-VIO: a still start averages the IMU until the motion begins", "[pipeline][vio]") {
  // Every suite entry rests for 0.5 s, then ramps up smoothly. The filter
  // starts on the first 0.3 s (so the published poses begin there, as with
  // a fixed window), then restarts from the whole rest before the ramp: the
  // window ends still_guard_s (0.1 s) before the span where the motion
  // shows, so between 0.3 and 0.5 s from the first sample. A fixed window
  // (still_max_window_s = still_window_s) stays at 0.3 s.
  pipeline::VioRunOptions fixed;
  fixed.still_max_window_s = fixed.still_window_s;
  const pipeline::VioRunResult a = run("C", 1.5), f = run("C", 1.5, fixed);
  REQUIRE(a.init == pipeline::VioInit::Still);
  REQUIRE(f.init == pipeline::VioInit::Still);
  INFO("still window " << a.still_window_s << " s, fixed " << f.still_window_s << " s");
  CHECK(a.still_window_s > 0.35);
  CHECK(a.still_window_s < 0.5 - 0.05);
  CHECK(f.still_window_s == Approx(0.3).margin(0.0026));  // within a 400 Hz sample
  CHECK(a.filter_start_s == Approx(f.filter_start_s));
  // One published pose per frame from the first start, in both.
  REQUIRE(!a.bitvio.empty());
  CHECK(a.bitvio.size() == f.bitvio.size());
  CHECK(a.bitvio.front().t_ns == f.bitvio.front().t_ns);
  CHECK(all_finite(a.bitvio));
  // The restart moves the resting pose by less than a millimetre.
  for (size_t k = 0; k < a.bitvio.size() && a.bitvio[k].t_ns < 500000000; ++k)
    CHECK((a.bitvio[k].p_w_b - a.bitvio.front().p_w_b).norm() < 1e-3);
  // A still period longer than still_max_window_s ends the window there.
  pipeline::VioRunOptions capped;
  capped.still_max_window_s = 0.35;
  CHECK(run("C", 1.5, capped).still_window_s == Approx(0.35).margin(0.0026));
  // What the longer average buys: the gyro bias and tilt errors fall as
  // 1 / sqrt(window), and dead reckoning's error with them. Over the whole
  // of C (IMU seed 1) IMU-only measured 1.5 cm against 3.3 cm with the fixed
  // window; on IMU seed 2 every suite entry improved too (docs/results.md).
  const pipeline::VioRunResult la = run("C"), lf = run("C", 0, fixed);
  REQUIRE(la.imu_only_se3.has_value());
  REQUIRE(lf.imu_only_se3.has_value());
  INFO("IMU-only " << la.imu_only_se3->ate_trans_m.rmse << " m, fixed window " << lf.imu_only_se3->ate_trans_m.rmse << " m");
  CHECK(la.imu_only_se3->ate_trans_m.rmse < 0.7 * lf.imu_only_se3->ate_trans_m.rmse);
  // BIT-VIO over C: 0.98 % of the path measured (1.09 % without the relative
  // scale sigma). The 1 % target is checked on the whole suite by
  // cli_bitvio_suite; here, where the sanitizers run too, a looser bound.
  REQUIRE(la.bitvio_se3.has_value());
  CHECK(la.bitvio_se3->ate_trans_m.rmse <= 0.0125 * la.vo.path_length_m);
  pipeline::VioRunOptions bad;
  bad.still_max_window_s = 0.2;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("still_max_window_s"));
  bad = pipeline::VioRunOptions{};
  bad.still_guard_s = -1;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("still_guard_s"));
  bad = pipeline::VioRunOptions{};
  bad.still_onset_sigmas = 0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("still_onset_sigmas"));
  bad = pipeline::VioRunOptions{};
  bad.relative_scale_sigma = -0.1;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("relative_scale_sigma"));
  bad = pipeline::VioRunOptions{};
  bad.extrinsic_translation_sigma = 0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("extrinsic_translation_sigma"));
}

TEST_CASE("BIT-VIO: a still start takes the accelerometer bias along gravity from the mean reading",
          "[pipeline][vio]") {
  // The same 1.5 s of C (same images, same IMU noise samples) with and
  // without a 0.2 m/s^2 accelerometer bias along gravity. The still start
  // reads it off |a_m| - |g|, so the IMU-only twins agree; left in, it would
  // drift 0.5 * 0.2 * 1.2^2 = 14 cm vertically by the end.
  const std::string spec = "C";
  auto run_with = [&](const Eigen::Vector3d& b_a) {
    sim::SequenceOptions so;
    so.duration_s = 1.5;
    so.imu.bias_acc0 = b_a;
    sim::Sequence seq(sim::path_from_spec(spec), so);
    pipeline::SimSource src(seq, spec);
    return pipeline::run_vio(src, {});
  };
  const Eigen::Vector3d up_b = sim::path_from_spec(spec)->at(0).q_w_b.conjugate() * Eigen::Vector3d::UnitZ();
  const pipeline::VioRunResult plain = run_with(Eigen::Vector3d::Zero()), biased = run_with(0.2 * up_b);
  REQUIRE(plain.init == pipeline::VioInit::Still);
  REQUIRE(biased.init == pipeline::VioInit::Still);
  REQUIRE(biased.imu_only.size() == plain.imu_only.size());
  REQUIRE(plain.imu_only.size() > 300);
  double worst = 0;
  for (size_t k = 0; k < plain.imu_only.size(); ++k)
    worst = std::max(worst, (biased.imu_only[k].p_w_b - plain.imu_only[k].p_w_b).norm());
  INFO("largest IMU-only difference " << worst << " m");
  REQUIRE(worst < 1e-3);
  // Its prior along gravity is still_acc_bias_sigma, validated like the rest.
  pipeline::VioRunOptions bad;
  bad.still_acc_bias_sigma = -1;
  REQUIRE_THROWS_WITH(bad.validate(), Catch::Contains("still_acc_bias_sigma"));
}

TEST_CASE("BIT-VIO with turn-on IMU biases drawn from the filter's prior: suite D within 1 % and below IMU-only",
          "[pipeline][vio]") {
  // Accelerometer 0.05 m/s^2 and gyro 0.003 rad/s per axis (the filter's
  // acc_bias_sigma and gyro_bias_sigma), drawn from IMU seed 1. Measured
  // (docs/results.md, "Turn-on IMU biases"): 0.43 % of the path, IMU-only
  // 1.9 cm; 1.03 % and 4.5 cm before the still start read the bias along
  // gravity.
  sim::SequenceOptions so;
  so.duration_s = sim::path_from_spec("D")->duration();
  so.imu.bias_acc0_sigma = 0.05;
  so.imu.bias_gyro0_sigma = 0.003;
  sim::Sequence seq(sim::path_from_spec("D"), so);
  Eigen::Vector3d b_a, b_g;
  sim::initial_biases(so.imu, &b_a, &b_g);
  REQUIRE(b_a.norm() > 0.02);  // a bias the filter has to deal with
  pipeline::SimSource src(seq, "D");
  const pipeline::VioRunResult r = pipeline::run_vio(src, {});
  REQUIRE(r.init == pipeline::VioInit::Still);
  REQUIRE(r.bitvio_se3.has_value());
  REQUIRE(r.imu_only_se3.has_value());
  const double vio = r.bitvio_se3->ate_trans_m.rmse, imu = r.imu_only_se3->ate_trans_m.rmse;
  INFO("BIT-VIO " << vio << " m, IMU-only " << imu << " m over " << r.vo.path_length_m << " m");
  REQUIRE(vio <= 0.01 * r.vo.path_length_m);
  REQUIRE(vio < imu);
  REQUIRE(imu < 0.03);
}

TEST_CASE("BIT-VIO: align_windows 2 waits for two disjoint alignment windows that agree", "[pipeline][vio]") {
  // `curve` starts at full speed with little acceleration (0.17 m/s^2), and
  // BIT-VO's slow errors bend a whole alignment window: on its first 5 s one
  // window passes the alignment's sigma test with a scale twice the true one
  // (docs/reliability.md). Taken alone (align_windows = 1, the default) it
  // starts the filter there; with 2 the next, disjoint window must agree.
  const pipeline::VioRunResult r1 = run("curve", 5.0);
  pipeline::VioRunOptions two;
  two.align_windows = 2;
  const pipeline::VioRunResult r2 = run("curve", 5.0, two);
  REQUIRE(r1.vo.ate_sim3.has_value());
  REQUIRE(r2.vo.ate_sim3.has_value());
  const double s_vo = r1.vo.ate_sim3->alignment.s;  // metres per vision unit, BIT-VO's own Sim(3) fit
  INFO("one window: init " << pipeline::to_string(r1.init) << ", lambda " << r1.lambda_initial << "; two: init "
                           << pipeline::to_string(r2.init) << ", lambda " << r2.lambda_initial << ", disagreements "
                           << r2.align_disagreements << "; BIT-VO Sim(3) scale " << s_vo);
  // The case still discriminates: one window starts on a scale far off.
  REQUIRE(r1.init == pipeline::VioInit::Aligned);
  REQUIRE(std::abs(std::log(r1.lambda_initial * s_vo)) > std::log(1.5));
  // Two windows: no start, or one on a scale within 30 % of BIT-VO's.
  CHECK(r2.init != pipeline::VioInit::Still);
  if (r2.init == pipeline::VioInit::Aligned) {
    CHECK(r2.lambda_initial * s_vo == Approx(1.0).epsilon(0.3));
  } else {
    CHECK(r2.bitvio.empty());
  }
  CHECK(all_finite(r2.bitvio));
  pipeline::VioRunOptions bad;
  bad.align_windows = 0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("align_windows"));
  bad = pipeline::VioRunOptions{};
  bad.align_agreement_sigmas = 0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("align_agreement_sigmas"));
}

TEST_CASE("BIT-VIO: a moving start that its first poses refute is aligned afresh", "[pipeline][vio]") {
  // On 20 s of `curve` the first window to pass the alignment (at 2.66 s)
  // has lambda 1.7 times the true one with a 10 % sigma, and a tilt
  // claimed to 1.4 mrad. BIT-VO's poses after it are gated off-scale; a scale
  // refit then fits lambda against the velocity that alignment set, and the
  // run ends tens of metres off. With align_refute_poses (default 5) the
  // refit trigger, coming before 5 fused poses, realigns instead.
  const pipeline::VioRunResult r = run("curve", 20.0, slipping_bitvo());
  pipeline::VioRunOptions never = slipping_bitvo();
  never.align_refute_poses = 0;
  const pipeline::VioRunResult r0 = run("curve", 20.0, never);
  REQUIRE(r.bitvio_se3.has_value());
  REQUIRE(r0.bitvio_se3.has_value());
  const double L = r.vo.path_length_m;
  INFO("refuted " << r.alignments_refuted << ", realignments " << r.realignments << ", ATE "
                  << r.bitvio_se3->ate_trans_m.rmse << " m; never refuted: ATE " << r0.bitvio_se3->ate_trans_m.rmse
                  << " m; path " << L << " m");
  // The case still discriminates: without the rule the run is lost.
  REQUIRE(r0.alignments_refuted == 0);
  REQUIRE(r0.bitvio_se3->ate_trans_m.rmse > 0.5 * L);
  CHECK(r.init == pipeline::VioInit::Aligned);
  CHECK(r.alignments_refuted >= 1);
  CHECK(r.realignments >= 1);
  CHECK(r.bitvio_se3->ate_trans_m.rmse < 0.15 * L);  // measured 9.7 % (BIT-VO alone: 4.1 % after a Sim(3) fit)
  CHECK(all_finite(r.bitvio));
  pipeline::VioRunOptions bad;
  bad.align_refute_poses = -1;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("align_refute_poses"));
}

TEST_CASE("BIT-VIO: off-scale poses right after a moving start refute the alignment instead of refitting lambda",
          "[pipeline][vio]") {
  // 5 s of `curve`: the filter starts aligned and fuses from about 3 s;
  // BIT-VO's positions scaled by 0.4 from 50 ms after its first fused pose
  // make the next poses off-scale. Before 5 fused poses that refutes the alignment (the filter
  // waits for a new one); with align_refute_poses 0 it refits lambda. (The
  // 20-s case above measures the benefit; this one is short enough for the
  // sanitizer run.)
  pipeline::VioRunOptions o = slipping_bitvo();
  const pipeline::VioRunResult clean = run("curve", 5.0, o);
  REQUIRE(clean.fusion_start_s > 0);
  o.vo_faults.scale_step_s = clean.fusion_start_s + 0.05;  // within the first 5 fused poses
  o.vo_faults.scale_step_factor = 0.4;
  const pipeline::VioRunResult r = run("curve", 5.0, o);
  o.align_refute_poses = 0;
  const pipeline::VioRunResult r0 = run("curve", 5.0, o);
  INFO("refuted " << r.alignments_refuted << ", refits " << r.warnings.scale_refits << ", updates " << r.updates
                  << "; never refuted: refits " << r0.warnings.scale_refits);
  REQUIRE(r.init == pipeline::VioInit::Aligned);
  CHECK(r.alignments_refuted == 1);
  CHECK(r.warnings.scale_refits == 0);
  CHECK(r0.alignments_refuted == 0);
  CHECK(r0.warnings.scale_refits >= 1);
  CHECK(all_finite(r.bitvio));
}

TEST_CASE("BIT-VIO: the ambiguity noise keeps BIT-VO's coupled rotation errors out of the tilt", "[pipeline][vio]") {
  // Suite B in the room of texture seed 2. BIT-VO's relative rotations are
  // 0.1 to 1.5 degrees off (its covariance says 0.06), with the sideways
  // translation a rotation trades against at the scene depth. Without a
  // term for that the gate rejects all but 2 poses, and one that passes
  // after 1 s without an update (19 % short) pulls the filter away: 7 % of
  // the path, 11 times IMU-only (docs/results.md). With ambiguity_sigma_rad
  // 0.01 the poses fit their covariance and the filter stays metric.
  auto run_b = [](double sigma) {
    sim::Sequence seq = make_sequence("B", 0, 2);
    pipeline::SimSource src(seq, "B");
    pipeline::VioRunOptions o = slipping_bitvo();
    o.ambiguity_sigma_rad = sigma;
    return pipeline::run_vio(src, o);
  };
  const pipeline::VioRunResult r0 = run_b(0.0), r = run_b(0.01);
  REQUIRE(r0.bitvio_se3.has_value());
  REQUIRE(r.bitvio_se3.has_value());
  REQUIRE(r.imu_only_se3.has_value());
  const double L = r.vo.path_length_m;
  INFO("without: " << r0.bitvio_se3->ate_trans_m.rmse << " m, " << r0.updates << " fused, " << r0.warnings.vo_outliers
                   << " gated; with: " << r.bitvio_se3->ate_trans_m.rmse << " m, " << r.updates << " fused, "
                   << r.warnings.vo_outliers << " gated, NIS " << r.mean_nis << "; IMU-only "
                   << r.imu_only_se3->ate_trans_m.rmse << " m, path " << L << " m");
  CHECK(r0.warnings.vo_outliers >= 8);  // the case still shows the failure
  CHECK(r0.bitvio_se3->ate_trans_m.rmse > 3 * r.imu_only_se3->ate_trans_m.rmse);
  CHECK(r.warnings.vo_outliers <= 2);
  CHECK(r.updates >= 10);
  CHECK(r.mean_nis < 8.0);
  CHECK(r.bitvio_se3->ate_trans_m.rmse < 0.02 * L);
  CHECK(r.bitvio_se3->ate_trans_m.rmse < 0.4 * r0.bitvio_se3->ate_trans_m.rmse);
  CHECK(all_finite(r.bitvio));
}

TEST_CASE("BIT-VIO: a source without an IMU is refused by name", "[pipeline][vio]") {
  class NoImu final : public pipeline::FrameSource {
   public:
    bool next(pipeline::SourceFrame&) override { return false; }
    size_t size() const override { return 0; }
    dataset::PinholeRadTan camera() const override { return sim::default_camera(); }
    std::string name() const override { return "no-imu-seq"; }
    std::optional<pipeline::ImuInfo> imu() const override { return std::nullopt; }
  } src;
  CHECK_THROWS_WITH(pipeline::run_vio(src, pipeline::VioRunOptions{}), Catch::Contains("no-imu-seq") && Catch::Contains("no IMU"));
  pipeline::VioRunOptions bad;
  bad.relative_interval_s = 0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("relative_interval_s"));
  bad = pipeline::VioRunOptions{};
  bad.gyro_vo_covariance_scale = 0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("gyro_vo_covariance_scale"));
  bad = pipeline::VioRunOptions{};
  bad.imu_check.max_spike_run = 0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("max_spike_run"));
}

TEST_CASE("BIT-VIO: the same sequence gives bit-identical trajectories pipelined and on one thread", "[pipeline][vio]") {
  pipeline::VioRunOptions one_thread;
  one_thread.vo.stages.pipelined = false;
  const pipeline::VioRunResult a = run("D", 3.0), b = run("D", 3.0, one_thread);
  REQUIRE(a.bitvio.size() == b.bitvio.size());
  REQUIRE(a.updates > 0);
  for (size_t i = 0; i < a.bitvio.size(); ++i) {
    REQUIRE(a.bitvio[i].t_ns == b.bitvio[i].t_ns);
    REQUIRE(a.bitvio[i].p_w_b == b.bitvio[i].p_w_b);
    REQUIRE(a.bitvio[i].q_w_b.coeffs() == b.bitvio[i].q_w_b.coeffs());
  }
}

TEST_CASE("BIT-VIO: imu_noise replaces the source's IMU noise in the filter", "[pipeline][vio]") {
  sim::Sequence seq = make_sequence("D", 3.0);
  pipeline::SimSource src(seq, "D");
  const fusion::ImuNoiseParams own = src.imu()->noise;
  pipeline::VioRunOptions same, wider;
  same.imu_noise = own;  // the source's own: the same run to the bit
  wider.imu_noise = own;
  wider.imu_noise->acc_noise_density *= 10;
  wider.imu_noise->gyro_noise_density *= 10;
  const pipeline::VioRunResult a = run("D", 3.0), b = run("D", 3.0, same), c = run("D", 3.0, wider);
  REQUIRE(a.updates > 0);
  REQUIRE(a.bitvio.size() == b.bitvio.size());
  for (size_t i = 0; i < a.bitvio.size(); ++i) REQUIRE(a.bitvio[i].p_w_b == b.bitvio[i].p_w_b);
  // Ten times the white noise: the IMU-only prediction widens, so each
  // relative pose weighs more against it and the mean NIS falls.
  REQUIRE(c.updates > 0);
  CHECK(c.mean_nis < a.mean_nis);
  bool differs = a.bitvio.size() != c.bitvio.size();
  for (size_t i = 0; i < std::min(a.bitvio.size(), c.bitvio.size()) && !differs; ++i)
    differs = a.bitvio[i].p_w_b != c.bitvio[i].p_w_b;
  CHECK(differs);
  // Bad values are refused naming the option and the field.
  pipeline::VioRunOptions bad;
  bad.imu_noise = own;
  bad.imu_noise->gyro_noise_density = 0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("imu_noise") && Catch::Contains("gyro_noise_density"));
  bad.imu_noise = own;
  bad.imu_noise->acc_random_walk = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("imu_noise") && Catch::Contains("acc_random_walk"));
}

TEST_CASE("BIT-VIO: VO poses that arrive late are fused at their own time", "[pipeline][vio][latency]") {
  // vo_latency_s: each pose reaches the filter 250 ms (75 frames) after its
  // frame, longer than the relative interval (0.15 s). The filter applies it
  // at its stamp from its buffer. Fusion of the map begins at the first pose
  // after the scale fit has arrived (the fit re-initialises the filter, so
  // older poses have left its history), at most the latency later than on
  // time; the poses still on their way at the end are fused after the last
  // frame.
  struct Attempt {
    int64_t frame_ns, pose_ns;
    fusion::UpdateStatus status;
  };
  auto run_with = [](double latency_s, std::vector<Attempt>* log, std::vector<int64_t>* vo_ns) {
    sim::Sequence seq = make_sequence("D");
    pipeline::SimSource src(seq, "D");
    pipeline::VioRunOptions o;
    o.vo_latency_s = latency_s;
    return pipeline::run_vio(src, o, [&](const pipeline::VioFrame& f) {
      if (f.vo.stats.pose_valid) vo_ns->push_back(f.vo.stats.t_ns);
      if (f.update) log->push_back({f.vo.stats.t_ns, f.update_pose_t_ns, *f.update});
    });
  };
  std::vector<Attempt> on_time, late;
  std::vector<int64_t> vo0, vo1;
  const pipeline::VioRunResult a = run_with(0.0, &on_time, &vo0);
  const pipeline::VioRunResult b = run_with(0.25, &late, &vo1);
  const int64_t latency_ns = 250'000'000, frame_ns = 3'333'334;
  const double interval_ns = pipeline::VioRunOptions{}.relative_interval_s * 1e9;
  REQUIRE(vo1 == vo0);  // BIT-VO itself is not affected
  REQUIRE(a.updates >= 10);
  for (const Attempt& x : on_time) CHECK(x.pose_ns == x.frame_ns);
  // Each late attempt: a pose of BIT-VO's, fused at the first frame at or
  // after its arrival, in stamp order, at least a relative interval apart.
  // Frames show at most a latency's worth of attempts fewer at each end:
  // fusion starts up to the latency later, and the last poses arrive after
  // the last frame.
  const size_t per_latency = static_cast<size_t>(std::ceil(static_cast<double>(latency_ns) / interval_ns));
  REQUIRE(late.size() + 2 * per_latency >= on_time.size());
  for (size_t i = 0; i < late.size(); ++i) {
    INFO("late attempt " << i);
    CHECK(std::binary_search(vo1.begin(), vo1.end(), late[i].pose_ns));
    CHECK(late[i].frame_ns >= late[i].pose_ns + latency_ns);
    CHECK(late[i].frame_ns < late[i].pose_ns + latency_ns + frame_ns);
    if (i > 0) CHECK(late[i].pose_ns - late[i - 1].pose_ns >= static_cast<int64_t>(interval_ns) - 1'000'000);
  }
  // Fused after the last frame: updates counts them, no frame shows them.
  size_t applied_in_frames = 0;
  for (const Attempt& x : late) applied_in_frames += x.status == fusion::UpdateStatus::Applied;
  CHECK(b.updates > applied_in_frames);
  CHECK(b.fusion_start_s >= a.fusion_start_s);
  CHECK(b.fusion_start_s <= a.fusion_start_s + 0.25 + 0.2 + 0.004);
  REQUIRE(all_finite(b.bitvio));
  CHECK(b.warnings.filter_failures == 0);
  REQUIRE(a.bitvio_se3);
  REQUIRE(b.bitvio_se3);
  INFO("BIT-VIO SE(3) on time " << a.bitvio_se3->ate_trans_m.rmse << " m, 250 ms late " << b.bitvio_se3->ate_trans_m.rmse);
  CHECK(b.bitvio_se3->ate_trans_m.rmse < 1.5 * a.bitvio_se3->ate_trans_m.rmse + 0.005);
}

TEST_CASE("BIT-VIO: a VO latency the filter cannot honour is refused by name", "[pipeline][vio][latency]") {
  pipeline::VioRunOptions o;
  o.vo_latency_s = -0.01;
  CHECK_THROWS_WITH(o.validate(), Catch::Contains("vo_latency_s"));
  o.vo_latency_s = o.ekf.buffer_s;  // the pose's time has left the history when it arrives
  CHECK_THROWS_WITH(o.validate(), Catch::Contains("vo_latency_s") && Catch::Contains("buffer_s"));
  o.vo_latency_s = 0.05;
  o.mode = pipeline::VioMode::Absolute;
  CHECK_THROWS_WITH(o.validate(), Catch::Contains("vo_latency_s") && Catch::Contains("relative"));
  o.mode = pipeline::VioMode::Relative;
  CHECK_NOTHROW(o.validate());
}

TEST_CASE("BIT-VIO: when BIT-VO's scale collapses in a turn (suite E, 5 % black frames), lambda is refitted",
          "[pipeline][vio][refit]") {
  // The black frames make BIT-VO lose most of its scale in E's turn (its
  // Sim(3) ATE 20 cm instead of 4): the filter gates those poses, and without
  // a refit the first one that passes its gate drags it away (docs/reliability.md).
  pipeline::SourceFaultOptions so;
  so.corrupt_share = 0.05;
  so.corrupt_kind = pipeline::ImageCorruption::Black;
  const pipeline::VioRunResult on = run_faulty("E", so, 3, slipping_bitvo());
  const pipeline::VioRunResult off = run_faulty("E", so, 0, slipping_bitvo());
  REQUIRE(on.bitvio_se3.has_value());
  REQUIRE(off.bitvio_se3.has_value());
  const double L = on.vo.path_length_m;
  INFO("SE(3) ATE with refit " << on.bitvio_se3->ate_trans_m.rmse << " m, without " << off.bitvio_se3->ate_trans_m.rmse
                                << " m, path " << L << " m; refits " << on.warnings.scale_refits << ", gated "
                                << on.warnings.vo_outliers << " / " << off.warnings.vo_outliers);
  CHECK(on.warnings.scale_refits >= 1);
  CHECK(off.warnings.scale_refits == 0);
  CHECK(on.bitvio_se3->ate_trans_m.rmse < 0.5 * off.bitvio_se3->ate_trans_m.rmse);
  CHECK(on.bitvio_se3->ate_trans_m.rmse < 0.025 * L);
  CHECK(all_finite(on.bitvio));
}

TEST_CASE("BIT-VIO: a refit does not strand the filter (suite F, stamp jitter)", "[pipeline][vio][refit]") {
  // Here the refit starts while BIT-VO's poses stay noisy; before a waiting
  // refit was kept from realigning the filter, F ended at 8.5 % of its path
  // (IMU-only dead reckoning, then a bad realignment after 3 s).
  pipeline::SourceFaultOptions so;
  so.frame_jitter_s = 300e-6;
  so.imu_jitter_s = 200e-6;
  const pipeline::VioRunResult on = run_faulty("F", so, 3, slipping_bitvo());
  REQUIRE(on.bitvio_se3.has_value());
  const double L = on.vo.path_length_m;
  INFO("SE(3) ATE " << on.bitvio_se3->ate_trans_m.rmse << " m, path " << L << " m; refits "
                    << on.warnings.scale_refits << ", given up " << on.warnings.scale_refit_fallbacks
                    << ", realignments " << on.realignments << ", poses fused " << on.updates);
  CHECK(on.warnings.scale_refits >= 1);
  CHECK(on.realignments == 0);
  CHECK(on.updates >= 4);
  CHECK(on.bitvio_se3->ate_trans_m.rmse < 0.02 * L);
  CHECK(all_finite(on.bitvio));
}
