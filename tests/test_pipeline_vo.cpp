// BIT-VO end to end through the emulated focal plane (tools/pipeline/):
// simulator -> SCAMP-5 emulator running the BIT-VO front end -> readout ->
// bitvo::Odometry, scored as evo would (Sim(3)-aligned ATE). The issue's
// target is an ATE RMSE of at most 3 % of the path length with no tracking
// loss; the full A..H table is in docs/bitvo.md.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <optional>

#include "bitvo/types.hpp"
#include "dataset/camera.hpp"
#include "pipeline/vo_run.hpp"
#include "sim/suite.hpp"

namespace {

pipeline::VoRunResult run(const std::string& name, const pipeline::VoRunOptions& o = {}, uint64_t texture_seed = 1) {
  sim::SequenceOptions so;
  so.duration_s = sim::path_from_spec(name)->duration();
  so.textures.seed = texture_seed;
  sim::Sequence seq(sim::path_from_spec(name), so);
  pipeline::SimSource src(seq, name);
  return pipeline::run_vo(src, o);
}

}  // namespace

void check_suite(const std::string& name) {
  const pipeline::VoRunResult r = run(name);
  REQUIRE(r.ate_sim3.has_value());
  INFO(name << ": ATE " << r.ate_sim3->ate_trans_m.rmse << " m over " << r.ate_sim3->pairs << " poses, path "
            << r.path_length_m << " m, lost " << r.lost << ", maps " << r.maps << ", first pose after " << r.first_pose_s
            << " s");
  CHECK(r.ate_sim3->ate_trans_m.rmse <= 0.03 * r.path_length_m);
  CHECK(r.lost == 0);
  CHECK(r.maps == 1);
}

TEST_CASE("BIT-VO on suite F (half circle, zigzag) through the emulated front end: ATE <= 3 % of the path, no loss",
          "[pipeline][vo]") {
  check_suite("F");
}

TEST_CASE("BIT-VO on suite E (90-degree turn) through the emulated front end: ATE <= 3 % of the path, no loss",
          "[pipeline][vo]") {
  check_suite("E");
}

TEST_CASE("BIT-VO on suite G (S-curve) through the emulated front end: ATE <= 3 % of the path, no loss",
          "[pipeline][vo]") {
  check_suite("G");
}

TEST_CASE("BIT-VO on suite C (straight) through the emulated front end: ATE <= 3 % of the path, no loss",
          "[pipeline][vo]") {
  check_suite("C");
}

TEST_CASE("BIT-VO on suite A in the room of texture seed 2: a planar start and no slipping points, within 3 %",
          "[pipeline][vo]") {
  // A wall fills A's view, so the start is a plane's (decided by the normal
  // that stays put), and its 5 cm checkerboards put alike corners 3 px
  // apart. With the radii of before 2026-12-25 (map points within 4 px,
  // tracks within 3 px of their last position) the points slipped from corner
  // to corner and A ended at 7.7 % (docs/bitvo.md).
  const pipeline::VoRunResult r = run("A", {}, 2);
  REQUIRE(r.ate_sim3.has_value());
  INFO("ATE " << r.ate_sim3->ate_trans_m.rmse << " m, path " << r.path_length_m << " m, lost " << r.lost << ", maps "
              << r.maps << ", first pose after " << r.first_pose_s << " s");
  CHECK(r.ate_sim3->ate_trans_m.rmse <= 0.03 * r.path_length_m);
  CHECK(r.lost == 0);
  CHECK(r.maps == 1);
}

TEST_CASE("pipeline: the same sequence gives bit-identical trajectories pipelined and on one thread", "[pipeline][vo]") {
  sim::SequenceOptions so;
  so.duration_s = 2.8;  // C starts still (0.5 s) and BIT-VO's first pose comes at 1.94 s
  auto once = [&](bool pipelined) {
    sim::Sequence seq(sim::path_from_spec("C"), so);
    pipeline::SimSource src(seq, "C");
    pipeline::VoRunOptions o;
    o.stages.pipelined = pipelined;
    return pipeline::run_vo(src, o);
  };
  const pipeline::VoRunResult a = once(true), b = once(false);
  CHECK(a.pipelined);
  CHECK_FALSE(b.pipelined);
  REQUIRE(a.estimate.size() == b.estimate.size());
  REQUIRE(a.estimate.size() > 100);
  for (size_t i = 0; i < a.estimate.size(); ++i) {
    REQUIRE(a.estimate[i].t_ns == b.estimate[i].t_ns);
    REQUIRE(a.estimate[i].p_w_b == b.estimate[i].p_w_b);
    REQUIRE(a.estimate[i].q_w_b.coeffs() == b.estimate[i].q_w_b.coeffs());
  }
}

TEST_CASE("BIT-VO with the native bundle adjustment follows Ceres' DENSE_SCHUR through suite C", "[pipeline][vo]") {
  // The native solver takes Ceres' steps (tests/test_bitvo_pose.cpp checks
  // one solve); here a whole run, whose every keyframe's adjustment feeds the
  // next frames: the trajectories must agree to rounding, not merely both be
  // good, and so must the run's decisions (which frames have a pose, the maps).
  sim::SequenceOptions so;
  so.duration_s = 4.0;  // first pose at 1.94 s, then a keyframe every 20 frames at most
  auto once = [&](bitvo::BALinearSolver solver) {
    sim::Sequence seq(sim::path_from_spec("C"), so);
    pipeline::SimSource src(seq, "C");
    pipeline::VoRunOptions o;
    o.odometry.ba.linear_solver = solver;
    return pipeline::run_vo(src, o);
  };
  const pipeline::VoRunResult a = once(bitvo::BALinearSolver::Native), b = once(bitvo::BALinearSolver::DenseSchur);
  REQUIRE(a.estimate.size() == b.estimate.size());
  REQUIRE(a.estimate.size() > 500);
  REQUIRE(a.maps == b.maps);
  double extent = 0, apart = 0, apart_deg = 0;
  for (size_t i = 0; i < a.estimate.size(); ++i) {
    REQUIRE(a.estimate[i].t_ns == b.estimate[i].t_ns);
    extent = std::max(extent, (b.estimate[i].p_w_b - b.estimate[0].p_w_b).norm());
    apart = std::max(apart, (a.estimate[i].p_w_b - b.estimate[i].p_w_b).norm());
    apart_deg = std::max(apart_deg, a.estimate[i].q_w_b.angularDistance(b.estimate[i].q_w_b) * 180.0 / M_PI);
  }
  WARN("native against DENSE_SCHUR on C: largest difference " << apart << " over an extent of " << extent
                                                                << " (map units), " << apart_deg << " deg");
  REQUIRE(extent > 0.1);
  REQUIRE(apart <= 1e-6 * extent);
  REQUIRE(apart_deg <= 1e-5);
  // And so the same ATE, to rounding.
  REQUIRE(a.ate_sim3.has_value());
  REQUIRE(b.ate_sim3.has_value());
  CHECK(std::abs(a.ate_sim3->ate_trans_m.rmse - b.ate_sim3->ate_trans_m.rmse) <= 1e-6 * b.ate_sim3->ate_trans_m.rmse);
}

TEST_CASE("gyro integration: the rotation between frames matches the simulator's truth", "[pipeline][vo]") {
  // Noise-free rates at 400 Hz along E's turn; the truth is the camera's
  // rotation between the frame stamps, q_c0_c1 = q_w_c0^-1 q_w_c1, and the
  // integrated IMU rotation is turned into the camera frame with q_i_c.
  sim::SequenceOptions so;
  so.duration_s = 4.0;
  so.imu.noise = false;
  sim::Sequence seq(sim::path_from_spec("E"), so);
  pipeline::SimSource src(seq, "E");
  const Eigen::Quaterniond q_i_c = src.imu()->q_i_c;
  pipeline::SourceFrame sf;
  std::optional<fusion::ImuSample> held;
  std::optional<pipeline::SourceFrame> last;
  double worst = 0, turned = 0;
  int frames = 0;
  while (src.next(sf)) {
    if (last) {
      const auto q =
          pipeline::integrate_gyro(held, sf.imu, sf.imu_next, last->t_ns, sf.t_ns, Eigen::Vector3d::Zero(), {});
      REQUIRE(q.has_value());
      const Eigen::Quaterniond q_c = q_i_c.conjugate() * *q * q_i_c;
      const Eigen::Quaterniond truth = last->gt_T_w_c->q_w_b.conjugate() * sf.gt_T_w_c->q_w_b;
      worst = std::max(worst, bitvo::log_so3(truth.conjugate() * q_c).norm());
      turned += bitvo::log_so3(truth).norm();
      ++frames;
    }
    for (const auto& m : sf.imu) held = m;
    last = sf;
  }
  INFO(frames << " frames, turned " << turned << " rad, worst error " << worst << " rad");
  REQUIRE(frames > 1000);
  REQUIRE(turned > 1.0);    // E turns by 90 degrees
  REQUIRE(worst < 3e-6);    // linear rates over 2.5 ms steps (holding each rate instead gave 1e-4)
}

TEST_CASE("gyro integration: a bad sample or no held rate gives none", "[pipeline][vo]") {
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  const fusion::ImuSample held{0, zero, Eigen::Vector3d(0.0, 0.0, 1.0)};
  const std::vector<fusion::ImuSample> good = {{2'000'000, zero, Eigen::Vector3d(0.0, 0.0, 3.0)}};
  const fusion::ImuSample next{4'000'000, zero, Eigen::Vector3d(0.0, 0.0, 5.0)};
  const pipeline::GyroLimits limits;  // 17 rad/s, jumps of 8 rad/s, gaps of 20 ms
  pipeline::GyroLimits wide_jump;
  wide_jump.max_jump_rad_s = 20.0;
  const Eigen::Vector3d bias(0, 0, 0.5);
  // About z, less the bias: the rate ramps from 1 at 0 ms to 3 at 2 ms (mean
  // 2 over 2 ms), then to 5 at 4 ms (over 2 to 3 ms, mean 3.5); without
  // `next`, 3 is held from 2 ms.
  const auto q = pipeline::integrate_gyro(held, good, next, 0, 3'000'000, bias, limits);
  REQUIRE(q.has_value());
  REQUIRE(bitvo::log_so3(*q).isApprox(Eigen::Vector3d(0, 0, 1.5 * 2e-3 + 3.0 * 1e-3), 1e-12));
  const auto held_only = pipeline::integrate_gyro(held, good, std::nullopt, 0, 3'000'000, bias, limits);
  REQUIRE(held_only.has_value());
  REQUIRE(bitvo::log_so3(*held_only).isApprox(Eigen::Vector3d(0, 0, 1.5 * 2e-3 + 2.5 * 1e-3), 1e-12));
  // From 1 ms (inside the first ramp: the rate there is 2, mean 2.5 to 2 ms).
  const auto late = pipeline::integrate_gyro(held, good, next, 1'000'000, 3'000'000, zero, limits);
  REQUIRE(bitvo::log_so3(*late).isApprox(Eigen::Vector3d(0, 0, 2.5 * 1e-3 + 3.5 * 1e-3), 1e-12));
  REQUIRE_FALSE(pipeline::integrate_gyro(std::nullopt, good, next, 0, 3'000'000, zero, limits).has_value());
  std::vector<fusion::ImuSample> bad = good;
  bad[0].gyro.x() = std::nan("");
  REQUIRE_FALSE(pipeline::integrate_gyro(held, bad, next, 0, 3'000'000, zero, limits).has_value());
  bad[0].gyro = Eigen::Vector3d(0.0, 0.0, 18.0);  // beyond the gyro's range
  REQUIRE_FALSE(pipeline::integrate_gyro(held, bad, next, 0, 3'000'000, zero, wide_jump).has_value());
  bad[0].gyro = Eigen::Vector3d(0.0, 10.0, 3.0);  // a spike: 10 rad/s off the held rate
  REQUIRE_FALSE(pipeline::integrate_gyro(held, bad, next, 0, 3'000'000, zero, limits).has_value());
  // A stretch without samples longer than max_gap_s: none.
  pipeline::GyroLimits short_gap;
  short_gap.max_gap_s = 0.0015;  // the 2 ms between held and the sample
  REQUIRE_FALSE(pipeline::integrate_gyro(held, good, next, 0, 3'000'000, zero, short_gap).has_value());
  REQUIRE_FALSE(pipeline::integrate_gyro(held, good, next, 2'000'000, 3'000'000, zero, short_gap).has_value());
  short_gap.max_gap_s = 0.0025;  // 2 ms pieces pass
  REQUIRE(pipeline::integrate_gyro(held, good, next, 0, 3'000'000, zero, short_gap).has_value());
  // A bad `next` is left out: the last rate is held instead.
  const fusion::ImuSample spiked_next{4'000'000, zero, Eigen::Vector3d(0.0, 0.0, 15.0)};
  const auto no_next = pipeline::integrate_gyro(held, good, spiked_next, 0, 3'000'000, bias, limits);
  REQUIRE(bitvo::log_so3(*no_next).isApprox(bitvo::log_so3(*held_only), 1e-12));
  REQUIRE_THROWS_AS(pipeline::VoRunner(dataset::seed_sensor_camera(),
                                       [] {
                                         pipeline::VoRunOptions o;
                                         o.gyro_aided = true;
                                         return o;
                                       }(),
                                       std::nullopt),
                    std::invalid_argument);
}

TEST_CASE("gyro-aided BIT-VO on suite A in the room of texture seed 2: ATE <= 2 % of the path", "[pipeline][vo]") {
  // Unaided, BIT-VO takes A's sideways motion in front of this room's wall
  // partly for rotation (7.7 % of the path, docs/bitvo.md); the gyro's
  // rotation prior removes the ambiguity (0.9 to 1.4 % with the gyro-aided
  // defaults measured so far).
  pipeline::VoRunOptions o;
  o.gyro_aided = true;
  const pipeline::VoRunResult r = run("A", o, 2);
  REQUIRE(r.ate_sim3.has_value());
  INFO("ATE " << r.ate_sim3->ate_trans_m.rmse << " m, path " << r.path_length_m << " m, gyro frames " << r.gyro_frames
              << " of " << r.tracked << ", faults " << r.gyro_faults);
  REQUIRE(r.ate_sim3->ate_trans_m.rmse <= 0.02 * r.path_length_m);
  REQUIRE(r.lost == 0);
  REQUIRE(r.gyro_faults == 0);
  REQUIRE(r.gyro_frames + 1 == r.tracked);  // every tracked frame but the first map's own
}

// In suite E's 90-degree turn the map runs short and is renewed within a
// second, so its scale rests on the points promoted in the turn.
void check_gyro_aided_turn(uint64_t texture_seed) {
  pipeline::VoRunOptions o;
  o.gyro_aided = true;
  const pipeline::VoRunResult r = run("E", o, texture_seed);
  REQUIRE(r.ate_sim3.has_value());
  INFO("ATE " << r.ate_sim3->ate_trans_m.rmse << " m, path " << r.path_length_m << " m");
  REQUIRE(r.ate_sim3->ate_trans_m.rmse <= 0.03 * r.path_length_m);
  REQUIRE(r.lost == 0);
  REQUIRE(r.maps == 1);
}

TEST_CASE("gyro-aided BIT-VO through suite E's turn in the room of texture seed 3: ATE <= 3 % of the path", "[pipeline][vo]") {
  // The starving map promotes from gyro_starving_parallax_deg (0.5 deg);
  // from 1 deg, before either gyro-aided promotion rule, this run ended at
  // 11 % (docs/bitvo.md).
  check_gyro_aided_turn(3);
}

TEST_CASE("gyro-aided BIT-VO through suite E's turn in the room of texture seed 2: ATE <= 3 % of the path", "[pipeline][vo]") {
  // Promoted on the rays it is triangulated from, a track's depth comes out
  // short and the turn's map shrinks: 4.7 % without
  // gyro_promote_on_earlier_rays (docs/bitvo.md).
  check_gyro_aided_turn(2);
}
