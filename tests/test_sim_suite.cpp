// Combined trajectories and the A..H suite (sim/suite.hpp, docs/simulator.md).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

#include "sim/imu.hpp"
#include "sim/sequence.hpp"
#include "sim/suite.hpp"

namespace {

struct Stats {
  double length = 0, max_speed = 0, max_acc = 0, max_omega = 0, max_acc_jump = 0, max_omega_jump = 0;
  bool inside = true;
};

// Walks the path at 1 kHz (independent of its 200 Hz samples and 20 Hz knots).
Stats walk(const sim::Path& p) {
  Stats s;
  const double T = p.duration(), dt = 1e-3;
  sim::State prev = p.at(0);
  for (double t = dt; t <= T; t += dt) {
    const sim::State st = p.at(t);
    s.length += (st.p_w_b - prev.p_w_b).norm();
    s.max_speed = std::max(s.max_speed, st.v_w.norm());
    s.max_acc = std::max(s.max_acc, st.a_w.norm());
    s.max_omega = std::max(s.max_omega, st.omega_b.norm());
    s.max_acc_jump = std::max(s.max_acc_jump, (st.a_w - prev.a_w).norm());
    s.max_omega_jump = std::max(s.max_omega_jump, (st.omega_b - prev.omega_b).norm());
    s.inside = s.inside && std::abs(st.p_w_b.x()) < 2.7 && std::abs(st.p_w_b.y()) < 2.7 && st.p_w_b.z() > 0.3 && st.p_w_b.z() < 2.7;
    prev = st;
  }
  return s;
}

}  // namespace

TEST_CASE("suite A..H: hand-held lengths and speeds, smooth, inside the room", "[sim][suite]") {
  const auto all = sim::suite();
  REQUIRE(all.size() == 8);
  for (size_t i = 0; i < all.size(); ++i) {
    const sim::SuiteEntry& e = all[i];
    INFO(e.name << ": " << e.description);
    CHECK(e.name == std::string(1, static_cast<char>('A' + i)));
    const auto path = sim::make_chain(e.chain);
    const Stats s = walk(*path);
    CHECK(s.length >= 1.7);
    CHECK(s.length <= 2.6);
    // Still for rest_s, then the constant-speed walk delayed by half the ramp.
    CHECK(path->duration() == Approx(0.5 + sim::chain_length(e.chain) / e.chain.speed + 0.3).epsilon(1e-9));
    CHECK(s.max_speed < 0.8);   // hand-held walking speeds
    CHECK(s.max_acc < 4.0);     // m/s^2
    CHECK(s.max_omega < 3.0);   // rad/s
    // Continuity: over 1 ms nothing jumps. The steepest change is G's switch
    // from a left to a right turn, a yaw rate step of 1.25 rad/s that the
    // spline spreads over about 0.05 s (0.025 rad/s per ms).
    CHECK(s.max_acc_jump < 0.05);
    CHECK(s.max_omega_jump < 0.03);
    CHECK(s.inside);
  }
  CHECK_THROWS_WITH(sim::suite_entry("I"), Catch::Contains("A to H"));
}

TEST_CASE("chains: segments join with continuous heading; specs parse", "[sim][suite]") {
  sim::ChainOptions c;
  sim::Segment a;
  a.kind = sim::SegmentKind::Straight;
  a.length_m = 1.0;
  sim::Segment b;
  b.kind = sim::SegmentKind::Arc;
  b.radius_m = 0.5;
  b.length_m = 0.5 * M_PI / 2;  // quarter turn left
  c.segments = {a, b, a};
  c.wobble = 0;
  const auto p = sim::make_chain(c);
  const double T = p->duration();
  REQUIRE(T == Approx(sim::chain_length(c) / 0.5));
  // Independent geometry: straight 1 m along +x, quarter circle left of radius 0.5, 1 m along +y.
  const Eigen::Vector3d end = p->at(T).p_w_b;
  CHECK(end.x() == Approx(-1.0 + 1.0 + 0.5).margin(2e-3));
  CHECK(end.y() == Approx(0.5 + 1.0).margin(2e-3));
  const Eigen::Vector3d mid = p->at((1.0 + 0.25 * M_PI * 0.5) / 0.5).p_w_b;  // half way round the arc
  CHECK((mid.head<2>() - Eigen::Vector2d(-1.0 + 1.0 + 0.5 * std::sin(M_PI / 4), 0.5 - 0.5 * std::cos(M_PI / 4))).norm() < 3e-3);
  // The camera (body z) looks along the heading: +y at the end, with no wobble.
  CHECK((p->at(T - 0.5).q_w_b * Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitY()).norm() < 0.02);

  // ChainLook::Fixed: on the suite's circle the camera keeps facing +x (wobble 0.03 rad only).
  const auto A = sim::make_chain(sim::suite_entry("A").chain);
  for (double t = 0; t < A->duration(); t += 0.1)
    CHECK((A->at(t).q_w_b * Eigen::Vector3d::UnitZ()).dot(Eigen::Vector3d::UnitX()) > std::cos(0.1));

  CHECK(sim::path_from_spec("circle")->duration() == INFINITY);
  CHECK(sim::path_from_spec("C")->duration() == Approx(0.5 + 4.0 + 0.3).epsilon(0.01));
  const auto combo = sim::path_from_spec("straight+circle+zigzag");
  CHECK(combo->duration() == Approx((1.0 + 2 * M_PI * 0.4 + 1.0) / 0.5).epsilon(0.01));
  CHECK_THROWS_WITH(sim::path_from_spec("straight+spiral"), Catch::Contains("spiral") && Catch::Contains("A to H"));
  CHECK_THROWS_WITH(sim::path_from_spec("I"), Catch::Contains("unknown trajectory 'I'"));
  CHECK_THROWS_WITH(sim::path_from_spec("file:"), Catch::Contains("file:PATH"));
  CHECK_THROWS(sim::path_from_spec("file:/nonexistent/traj.txt"));
  c.segments[1].radius_m = 0.0;
  CHECK_THROWS_WITH(sim::make_chain(c), Catch::Contains("segments[1].radius_m"));
}

TEST_CASE("suite: IMU from a chain integrates back to the path", "[sim][suite]") {
  const auto path = sim::make_chain(sim::suite_entry("F").chain);
  sim::ImuOptions o;
  o.noise = false;
  const auto imu = sim::simulate_imu(*path, 0.0, path->duration(), o);
  // Strapdown integration (midpoint) from the true initial state.
  sim::State s0 = path->at(0);
  Eigen::Vector3d p = s0.p_w_b, v = s0.v_w;
  Eigen::Quaterniond q = s0.q_w_b;
  const double dt = 1.0 / o.rate_hz;
  for (size_t k = 0; k + 1 < imu.size(); ++k) {
    const Eigen::Vector3d w = 0.5 * (imu[k].gyro + imu[k + 1].gyro);
    const Eigen::Quaterniond q1 = (q * Eigen::Quaterniond(Eigen::AngleAxisd(w.norm() * dt, w.normalized()))).normalized();
    const Eigen::Vector3d a = 0.5 * (q * imu[k].acc + q1 * imu[k + 1].acc) + o.gravity;
    p += v * dt + 0.5 * a * dt * dt;
    v += a * dt;
    q = q1;
  }
  const sim::State s1 = path->at(imu.back().t);
  CHECK((p - s1.p_w_b).norm() < 0.01);  // over 5.8 s: the rest, the ramp, 5 s at 0.45 m/s
  CHECK(q.angularDistance(s1.q_w_b) < 2e-3);
}

namespace {

// Smootherstep, the ramp's speed profile, written out independently of the library.
double smootherstep(double x) { return x * x * x * (x * (x * 6.0 - 15.0) + 10.0); }

sim::ChainOptions without_start(sim::ChainOptions c) {
  c.rest_s = 0;
  c.ramp_s = 0;
  return c;
}

}  // namespace

TEST_CASE("suite: a still start, then a smooth speed ramp", "[sim][suite]") {
  const Eigen::Vector3d g(0.0, 0.0, -9.81);
  const double dt = 1e-3;
  for (const sim::SuiteEntry& e : sim::suite()) {
    INFO(e.name << ": " << e.description);
    REQUIRE(e.chain.rest_s == 0.5);
    REQUIRE(e.chain.ramp_s == 0.6);
    CHECK(e.description.find("starts still (0.5 s), speed ramp 0.6 s") != std::string::npos);
    const double rest = e.chain.rest_s, ramp = e.chain.ramp_s;
    const auto path = sim::make_chain(e.chain);
    const auto plain = sim::make_chain(without_start(e.chain));  // constant speed from t = 0

    // The rest: exactly still, and the ideal IMU reads -R^T g and no rate.
    const sim::State s0 = path->at(0.0);
    double worst_v = 0, worst_w = 0, worst_a = 0, worst_move = 0, worst_acc = 0;
    for (double t = 0; t <= rest; t += dt) {
      const sim::State st = path->at(t);
      worst_v = std::max(worst_v, st.v_w.norm());
      worst_a = std::max(worst_a, st.a_w.norm());
      worst_w = std::max(worst_w, st.omega_b.norm());
      worst_move = std::max({worst_move, (st.p_w_b - s0.p_w_b).norm(), st.q_w_b.angularDistance(s0.q_w_b)});
    }
    sim::ImuOptions io;
    io.noise = false;
    const auto imu = sim::simulate_imu(*path, 0.0, rest, io);
    REQUIRE(imu.size() == 201);  // 400 Hz over 0.5 s, both ends
    const Eigen::Vector3d f_rest = -(s0.q_w_b.toRotationMatrix().transpose() * g);
    double worst_gyro = 0;
    for (const sim::ImuSample& m : imu) {
      worst_acc = std::max(worst_acc, (m.acc - f_rest).norm());
      worst_gyro = std::max(worst_gyro, m.gyro.norm());
    }
    CHECK(worst_v < 1e-9);
    CHECK(worst_a < 1e-9);
    CHECK(worst_w < 1e-9);
    CHECK(worst_move < 1e-12);
    CHECK(worst_acc < 1e-9);
    CHECK(worst_gyro < 1e-9);
    CHECK(f_rest.norm() == Approx(9.81));
    // The rest starts where the constant-speed walk starts.
    CHECK((s0.p_w_b - plain->at(0.0).p_w_b).norm() < 1e-12);

    // After the ramp: the constant-speed walk, half a ramp later (the ramp
    // covers speed * ramp / 2, the integral of smootherstep being 1/2).
    double worst_after = 0, worst_speed = 0;
    for (double t = rest + ramp; t <= path->duration(); t += 0.01) {
      const sim::State a = path->at(t), b = plain->at(t - rest - 0.5 * ramp);
      worst_after = std::max({worst_after, (a.p_w_b - b.p_w_b).norm(), (a.v_w - b.v_w).norm(), (a.a_w - b.a_w).norm(),
                              (a.omega_b - b.omega_b).norm(), a.q_w_b.angularDistance(b.q_w_b)});
      worst_speed = std::max(worst_speed, std::abs(a.v_w.norm() - b.v_w.norm()));
    }
    CHECK(worst_after < 1e-9);
    CHECK(worst_speed < 1e-9);

    // During the ramp: velocity = smootherstep(x) times the walk's, where the
    // walk has got to the integral of smootherstep (trapezoid at 1 ms). The
    // acceleration and rate change continuously: |da/dt| <= 3 |S'| |a_walk| / ramp
    // + |j_walk| + |S''| |v_walk| / ramp^2 and |d omega/dt| <= |S'| |w_walk| / ramp
    // + |w'_walk| (chain rule on a = S^2 a_walk + S' v_walk / ramp,
    // omega = S omega_walk), with max |S'| = 15/8 and max |S''| = 10 / sqrt(3).
    const Stats ws = walk(*plain);
    const double s1_max = 15.0 / 8.0, s2_max = 10.0 / std::sqrt(3.0);
    const double acc_bound = dt * (3.0 * s1_max * ws.max_acc / ramp + ws.max_acc_jump / dt + s2_max * ws.max_speed / (ramp * ramp));
    const double omega_bound = dt * (s1_max * ws.max_omega / ramp + ws.max_omega_jump / dt);
    INFO("bounds per ms: acc " << acc_bound << " m/s^2, rate " << omega_bound << " rad/s");
    double tau = 0, worst_vel = 0, worst_acc_jump = 0, worst_omega_jump = 0;
    sim::State prev = path->at(rest - 0.01);
    for (double t = rest - 0.01 + dt; t <= rest + ramp + 0.01; t += dt) {
      const double x0 = std::clamp((t - dt - rest) / ramp, 0.0, 1.0), x1 = std::clamp((t - rest) / ramp, 0.0, 1.0);
      tau += 0.5 * dt * (smootherstep(x0) + smootherstep(x1));
      const sim::State st = path->at(t), w = plain->at(std::min(tau, plain->duration()));
      worst_vel = std::max(worst_vel, (st.v_w - smootherstep(x1) * w.v_w).norm());
      worst_acc_jump = std::max(worst_acc_jump, (st.a_w - prev.a_w).norm());
      worst_omega_jump = std::max(worst_omega_jump, (st.omega_b - prev.omega_b).norm());
      prev = st;
    }
    CHECK(worst_vel < 1e-6);  // the trapezoid's error on tau, times the walk's acceleration
    CHECK(worst_acc_jump < 1.05 * acc_bound);
    CHECK(worst_omega_jump < 1.05 * omega_bound);
    // And the ramp really accelerates: at its middle (the walk 5/64 of a ramp
    // in) the tangential acceleration is about S'(1/2) / ramp times the walk's speed.
    const sim::State mid = path->at(rest + 0.5 * ramp);
    CHECK(mid.a_w.dot(mid.v_w.normalized()) ==
          Approx(s1_max / ramp * plain->at(ramp * 5.0 / 64.0).v_w.norm()).epsilon(0.02));
    CHECK(path->at(rest + ramp).v_w.norm() == Approx(plain->at(0.5 * ramp).v_w.norm()).epsilon(1e-9));
  }
  // The straight walk, C: its speed rises from 0 through 0.25 m/s (S(1/2) = 1/2) to 0.5 m/s over the ramp.
  const auto C = sim::make_chain(sim::suite_entry("C").chain);
  CHECK(C->at(0.5).v_w.norm() < 1e-12);
  CHECK(C->at(0.5 + 0.3).v_w.norm() == Approx(0.25).margin(2e-3));
  for (double t = 1.1; t <= 4.5; t += 0.1) CHECK(C->at(t).v_w.norm() == Approx(0.5).margin(2e-3));
}

TEST_CASE("chains: no still start is bit for bit the constant-speed walk; the start's options validate",
          "[sim][suite]") {
  sim::ChainOptions c;
  sim::Segment a;
  a.kind = sim::SegmentKind::Straight;
  a.length_m = 1.3;
  c.segments = {a};
  c.heading = 0.3;
  c.speed = 0.45;
  c.height_amplitude_m = 0.05;
  c.height_wavelength_m = 1.7;
  REQUIRE(c.rest_s == 0);
  REQUIRE(c.ramp_s == 0);
  // The samples by the old formula (arc length = speed * t), fitted the same way.
  const double T = 1.3 / 0.45;
  const auto n = static_cast<size_t>(std::ceil(T * 200.0));
  eval::Trajectory samples;
  for (size_t i = 0; i <= n; ++i) {
    const double t = T * static_cast<double>(i) / static_cast<double>(n), s = 0.45 * t;
    const Eigen::Vector3d dir(std::cos(0.3), std::sin(0.3), 0.0);
    eval::Pose p;
    p.t_ns = static_cast<int64_t>(std::llround(t * 1e9));
    p.p_w_b = Eigen::Vector3d(c.origin.x() + s * dir.x(), c.origin.y() + s * dir.y(),
                              c.origin.z() + 0.05 * std::sin(2.0 * M_PI * s / 1.7));
    Eigen::Vector3d unused;
    sim::look_orientation(dir, Eigen::Vector3d::Zero(), t, c.wobble, &p.q_w_b, &unused);
    samples.push_back(p);
  }
  sim::SplineOptions so;
  so.orientation = sim::SplineOrientation::FromSamples;
  const sim::SplinePath ref(samples, so);
  const auto path = sim::make_chain(c);
  REQUIRE(path->duration() == ref.duration());
  bool identical = true;
  for (double t = 0; t <= ref.duration(); t += 0.0071) {
    const sim::State x = path->at(t), y = ref.at(t);
    identical = identical && x.p_w_b == y.p_w_b && x.v_w == y.v_w && x.a_w == y.a_w && x.omega_b == y.omega_b &&
                x.q_w_b.coeffs() == y.q_w_b.coeffs();
  }
  CHECK(identical);
  CHECK(path->at(0.0).v_w.head<2>().norm() == Approx(0.45).epsilon(0.01));  // moving from the first instant

  // A chain shorter than its ramp's distance (speed * ramp / 2) ends during the ramp.
  sim::ChainOptions shortc;
  a.length_m = 0.1;
  shortc.segments = {a};
  shortc.wobble = 0;
  shortc.rest_s = 0.2;
  shortc.ramp_s = 0.6;  // 0.15 m at 0.5 m/s
  const auto sp = sim::make_chain(shortc);
  CHECK(sp->duration() > 0.2);
  CHECK(sp->duration() < 0.2 + 0.6);
  CHECK(sp->at(sp->duration()).p_w_b.x() == Approx(-1.0 + 0.1).margin(2e-3));
  CHECK(sp->at(sp->duration()).v_w.norm() < 0.5);
  CHECK_THROWS_AS(sp->at(sp->duration() + 1e-3), std::out_of_range);
  CHECK_THROWS_AS(sp->at(-1e-3), std::out_of_range);
  // A ramp without a rest starts still at t = 0.
  sim::ChainOptions ramp_only = shortc;
  ramp_only.rest_s = 0;
  CHECK(sim::make_chain(ramp_only)->at(0.0).v_w.norm() == 0.0);

  sim::ChainOptions bad = c;
  bad.rest_s = -0.1;
  CHECK_THROWS_WITH(sim::make_chain(bad), Catch::Contains("rest_s"));
  bad.rest_s = 0.5;
  bad.ramp_s = NAN;
  CHECK_THROWS_WITH(sim::make_chain(bad), Catch::Contains("ramp_s"));
  bad.ramp_s = 0.0;  // a rest without a ramp would step the speed
  CHECK_THROWS_WITH(sim::make_chain(bad), Catch::Contains("ramp_s must be > 0 when rest_s > 0"));
  bad.ramp_s = -1.0;
  CHECK_THROWS_WITH(sim::make_chain(bad), Catch::Contains("ramp_s"));
}
