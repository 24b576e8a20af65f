// The sequence simulator's first slice (host/include/sim/, docs/simulator.md).
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <opencv2/features2d.hpp>
#include <random>
#include <stdexcept>
#include <vector>

#include "sim/imu.hpp"
#include "sim/render.hpp"
#include "sim/trajectory.hpp"

namespace {

std::vector<sim::TrajectoryParams> all_kinds() {
  std::vector<sim::TrajectoryParams> v;
  for (sim::Kind k : {sim::Kind::Circle, sim::Kind::Straight, sim::Kind::Curve, sim::Kind::Zigzag})
    for (sim::Look l : {sim::Look::Travel, sim::Look::Centre}) {
      sim::TrajectoryParams p;
      p.kind = k;
      p.look = l;
      p.heading = 0.3;
      v.push_back(p);
    }
  return v;
}

Eigen::Vector3d log_so3(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

Eigen::Matrix3d Rq(const Eigen::Quaterniond& q) { return q.toRotationMatrix(); }

}  // namespace

TEST_CASE("trajectory derivatives match numerical differences", "[sim]") {
  const double h = 1e-5;
  for (const auto& p : all_kinds()) {
    const sim::Trajectory tr(p);
    INFO(sim::kind_name(p.kind) << " look " << static_cast<int>(p.look));
    for (double t : {0.0, 0.37, 1.1, 2.5, 3.9}) {
      const sim::State s = tr.at(t), sm = tr.at(t - h), sp = tr.at(t + h);
      const Eigen::Vector3d v_num = (sp.p_w_b - sm.p_w_b) / (2 * h);
      const Eigen::Vector3d a_num = (sp.v_w - sm.v_w) / (2 * h);
      const Eigen::Vector3d a_num2 = (sp.p_w_b - 2 * s.p_w_b + sm.p_w_b) / (h * h);
      const Eigen::Vector3d w_num = log_so3(Rq(sm.q_w_b).transpose() * Rq(sp.q_w_b)) / (2 * h);
      REQUIRE((v_num - s.v_w).norm() < 1e-7);
      REQUIRE((a_num - s.a_w).norm() < 1e-6);
      REQUIRE((a_num2 - s.a_w).norm() < 1e-2);
      REQUIRE((w_num - s.omega_b).norm() < 1e-6);
    }
  }
}

TEST_CASE("trajectories have handheld scale and the documented orientation", "[sim]") {
  for (const auto& p : all_kinds()) {
    const sim::Trajectory tr(p);
    double len = 0;
    for (int i = 0; i < 400; ++i) len += (tr.at((i + 1) * 0.01).p_w_b - tr.at(i * 0.01).p_w_b).norm();
    CHECK(len > 1.7);  // 4 s at 0.5 m/s: about 2 m
    CHECK(len < 2.6);
    const sim::State s = tr.at(1.0);
    const Eigen::Vector3d fwd = s.q_w_b * Eigen::Vector3d::UnitZ();  // camera/body z
    const Eigen::Vector3d dir = p.look == sim::Look::Travel ? s.v_w : Eigen::Vector3d(p.look_at - s.p_w_b);
    CHECK(fwd.dot(dir.normalized()) > std::cos(0.1));  // within the wobble
  }
  REQUIRE(sim::parse_kind("zigzag") == sim::Kind::Zigzag);
  REQUIRE_THROWS(sim::parse_kind("spiral"));
}

TEST_CASE("noise-free IMU equals the analytic measurement and integrates to the true position", "[sim]") {
  for (const auto& p : all_kinds()) {
    const sim::Trajectory tr(p);
    sim::ImuOptions o;
    o.noise = false;
    const double t0 = 0.5;
    const auto imu = sim::simulate_imu(tr, t0, t0 + 1.0, o);
    REQUIRE(imu.size() == 401);
    const sim::State s5 = tr.at(imu[5].t);
    const Eigen::Vector3d acc_true = Rq(s5.q_w_b).transpose() * (s5.a_w - Eigen::Vector3d(0, 0, -9.81));
    REQUIRE((imu[5].acc - acc_true).norm() < 1e-12);
    REQUIRE((imu[5].gyro - s5.omega_b).norm() < 1e-12);

    // Trapezoidal strapdown integration from the true initial state.
    const sim::State s0 = tr.at(t0);
    Eigen::Matrix3d R = Rq(s0.q_w_b);
    Eigen::Vector3d v = s0.v_w, pos = s0.p_w_b;
    const Eigen::Vector3d g = o.gravity;
    for (size_t k = 0; k + 1 < imu.size(); ++k) {
      const double dt = imu[k + 1].t - imu[k].t;
      const Eigen::Vector3d w = 0.5 * (imu[k].gyro + imu[k + 1].gyro);
      const Eigen::Matrix3d R1 = R * Eigen::AngleAxisd(w.norm() * dt, w.norm() > 0 ? Eigen::Vector3d(w.normalized()) : Eigen::Vector3d::UnitX()).toRotationMatrix();
      const Eigen::Vector3d a = 0.5 * (R * imu[k].acc + R1 * imu[k + 1].acc) + g;
      pos += v * dt + 0.5 * a * dt * dt;
      v += a * dt;
      R = R1;
    }
    const sim::State s1 = tr.at(t0 + 1.0);
    INFO(sim::kind_name(p.kind));
    REQUIRE((pos - s1.p_w_b).norm() < 2e-3);
    REQUIRE((v - s1.v_w).norm() < 5e-3);
  }
}

TEST_CASE("IMU noise statistics and determinism", "[sim]") {
  sim::TrajectoryParams p;
  p.kind = sim::Kind::Straight;
  p.wobble = 0;  // constant true measurement
  const sim::Trajectory tr(p);
  sim::ImuOptions o;
  o.seed = 42;
  const auto imu = sim::simulate_imu(tr, 0.0, 100.0, o);  // 40001 samples
  const double dt = 1.0 / o.rate_hz;
  Eigen::Vector3d gyro_true, acc_true;
  sim::ideal_imu(tr.at(0), o.gravity, &acc_true, &gyro_true);
  double sg = 0, sa = 0;
  for (const auto& m : imu) {
    sg += (m.gyro - m.bias_gyro - gyro_true).squaredNorm();
    sa += (m.acc - m.bias_acc - acc_true).squaredNorm();
  }
  const double n = 3.0 * static_cast<double>(imu.size());
  REQUIRE(std::sqrt(sg / n) == Approx(o.params.gyro_noise_density / std::sqrt(dt)).epsilon(0.02));
  REQUIRE(std::sqrt(sa / n) == Approx(o.params.acc_noise_density / std::sqrt(dt)).epsilon(0.02));
  // Bias random walk: increments have std rw * sqrt(dt).
  double sb = 0;
  for (size_t k = 1; k < imu.size(); ++k) sb += (imu[k].bias_gyro - imu[k - 1].bias_gyro).squaredNorm();
  REQUIRE(std::sqrt(sb / (3.0 * static_cast<double>(imu.size() - 1))) ==
          Approx(o.params.gyro_random_walk * std::sqrt(dt)).epsilon(0.02));
  const auto again = sim::simulate_imu(tr, 0.0, 1.0, o);
  for (size_t k = 0; k < again.size(); ++k) REQUIRE(again[k].gyro == imu[k].gyro);
  o.seed = 43;
  REQUIRE(sim::simulate_imu(tr, 0.0, 1.0, o)[3].gyro != imu[3].gyro);
}

TEST_CASE("IMU turn-on biases: drawn per seed with the given spread and the noise samples unchanged", "[sim]") {
  sim::TrajectoryParams p;
  p.kind = sim::Kind::Straight;
  const sim::Trajectory tr(p);
  sim::ImuOptions o;
  o.seed = 7;
  o.bias_acc0 = Eigen::Vector3d(0.01, -0.02, 0.03);
  const auto plain = sim::simulate_imu(tr, 0.0, 1.0, o);
  o.bias_acc0_sigma = 0.05;
  o.bias_gyro0_sigma = 0.003;
  const auto drawn = sim::simulate_imu(tr, 0.0, 1.0, o);
  REQUIRE(drawn.size() == plain.size());
  const Eigen::Vector3d da = drawn[0].bias_acc - plain[0].bias_acc, dg = drawn[0].bias_gyro - plain[0].bias_gyro;
  REQUIRE(da.norm() > 0);
  REQUIRE(dg.norm() > 0);
  // Only the turn-on offset differs: white noise and bias walk are the same draws.
  for (size_t k = 0; k < drawn.size(); ++k) {
    REQUIRE((drawn[k].acc - plain[k].acc - da).norm() < 1e-12);
    REQUIRE((drawn[k].gyro - plain[k].gyro - dg).norm() < 1e-12);
    REQUIRE((drawn[k].bias_acc - plain[k].bias_acc - da).norm() < 1e-12);
  }
  Eigen::Vector3d a0, g0;
  sim::initial_biases(o, &a0, &g0);
  REQUIRE((a0 - drawn[0].bias_acc).norm() < 1e-15);
  REQUIRE((g0 - drawn[0].bias_gyro).norm() < 1e-15);

  // Over many seeds: zero mean about bias_*0, per-axis std sigma, axes uncorrelated.
  const int n = 4000;
  Eigen::Vector3d ma = Eigen::Vector3d::Zero(), mg = Eigen::Vector3d::Zero();
  Eigen::Matrix3d Sa = Eigen::Matrix3d::Zero(), Sg = Eigen::Matrix3d::Zero();
  for (int s = 0; s < n; ++s) {
    o.seed = static_cast<uint64_t>(1000 + s);
    sim::initial_biases(o, &a0, &g0);
    const Eigen::Vector3d ea = a0 - o.bias_acc0;
    ma += ea;
    mg += g0;
    Sa += ea * ea.transpose();
    Sg += g0 * g0.transpose();
  }
  ma /= n;
  mg /= n;
  Sa /= n;
  Sg /= n;
  const double se = 1.0 / std::sqrt(static_cast<double>(n));  // standard error in units of sigma
  for (int i = 0; i < 3; ++i) {
    REQUIRE(std::abs(ma[i]) < 4 * se * 0.05);
    REQUIRE(std::abs(mg[i]) < 4 * se * 0.003);
    REQUIRE(std::sqrt(Sa(i, i)) == Approx(0.05).epsilon(0.05));
    REQUIRE(std::sqrt(Sg(i, i)) == Approx(0.003).epsilon(0.05));
    for (int j = 0; j < i; ++j) {
      REQUIRE(std::abs(Sa(i, j)) / (0.05 * 0.05) < 4 * se);
      REQUIRE(std::abs(Sg(i, j)) / (0.003 * 0.003) < 4 * se);
    }
  }

  o.bias_acc0_sigma = -0.1;
  REQUIRE_THROWS_AS(sim::simulate_imu(tr, 0.0, 1.0, o), std::invalid_argument);
  o.bias_acc0_sigma = 0;
  o.bias_gyro0_sigma = std::nan("");
  REQUIRE_THROWS_AS(sim::simulate_imu(tr, 0.0, 1.0, o), std::invalid_argument);
}

TEST_CASE("renderer: walls, determinism, texture and speed", "[sim]") {
  const sim::Renderer r;
  Eigen::Matrix3d R0;  // camera z -> world x, camera x -> -y, camera y -> -z
  R0 << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  const Eigen::Quaterniond q(R0);
  const Eigen::Vector3d centre(0, 0, 1.5);
  const Eigen::Vector2d mid(127.44, 128.17);
  REQUIRE(r.wall_at_pixel(centre, q, mid) == sim::Wall::XMax);
  REQUIRE(r.wall_at_pixel(centre, q, Eigen::Vector2d(128, 255)) == sim::Wall::XMax);
  double t = 0;
  REQUIRE(r.trace(centre, Eigen::Vector3d(0, 0, -1), &t) == sim::Wall::ZMin);
  REQUIRE(t == Approx(1.5));
  REQUIRE(r.trace(Eigen::Vector3d(2.9, 0, 1.5), Eigen::Vector3d(0, -1, 0)) == sim::Wall::YMin);
  REQUIRE(r.trace(Eigen::Vector3d(2.9, 0, 1.5), Eigen::Vector3d(-1, 0, 2)) == sim::Wall::ZMax);
  REQUIRE_THROWS(r.render(Eigen::Vector3d(4, 0, 1), q));

  const dataset::GreyImage a = r.render(centre, q), b = r.render(centre, q);
  REQUIRE(a.rows == 256);
  REQUIRE(a.cols == 256);
  REQUIRE(a.data == b.data);
  REQUIRE(sim::Renderer().render(centre, q).data == a.data);  // same texture seed, same image
  REQUIRE(sim::Renderer(sim::Room{}, sim::default_camera(), 2).render(centre, q).data != a.data);

  sim::TrajectoryParams p;
  p.look = sim::Look::Centre;
  const sim::Trajectory tr(p);
  for (double tt : {0.0, 1.3, 3.0}) {
    const dataset::GreyImage img = r.render(sim::camera_pose(tr.at(tt).pose()));
    const auto [mn, mx] = std::minmax_element(img.data.begin(), img.data.end());
    REQUIRE(static_cast<int>(*mx) - static_cast<int>(*mn) > 100);
    const cv::Mat m(img.rows, img.cols, CV_8UC1, const_cast<uint8_t*>(img.data.data()));
    std::vector<cv::KeyPoint> kp;
    cv::FAST(m, kp, 20, true);
    INFO("t " << tt << " corners " << kp.size());
    REQUIRE(kp.size() > 50);
  }

  // Camera pose: T_w_c = T_w_b * T_b_c.
  const sim::State s = tr.at(0.7);
  const eval::Pose c = sim::camera_pose(s.pose());
  REQUIRE((c.p_w_b - (s.p_w_b + s.q_w_b * Eigen::Vector3d(0.006, 0.04, 0.07))).norm() < 1e-12);

  // Speed.
  dataset::GreyImage img;
  const int n = 600;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < n; ++i) {
    const eval::Pose pc = sim::camera_pose(tr.at(i / 300.0).pose());
    r.render(pc.p_w_b, pc.q_w_b, img);
  }
  const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  WARN("sim::Renderer: " << n / sec << " frames/s at 256x256");
}

// The AVX2 path (eight pixels at a time, gathers) against the plain loop,
// bit for bit: random poses anywhere in the room, axis-aligned views (ray
// components below 1e-12 on the wide camera's centre column, so an axis is
// skipped), a wide-angle distorted camera whose width is not a multiple of 8,
// and motion-blur accumulation.
TEST_CASE("renderer: the vector path gives the scalar loop's images bit for bit", "[sim]") {
  if (!__builtin_cpu_supports("avx2")) WARN("no AVX2 on this CPU: render() is the scalar loop itself here");
  dataset::PinholeRadTan wide;
  wide.width = 75;
  wide.height = 41;
  wide.fx = wide.fy = 30;
  wide.cx = 37;
  wide.cy = 20;
  wide.k1 = -0.2;
  wide.k2 = 0.03;
  wide.p1 = 1e-3;
  const sim::TextureOptions tex{5, {}, 0.5, 1.0};
  const sim::Room room;
  const sim::Renderer renderers[2] = {sim::Renderer(room, sim::default_camera(), tex), sim::Renderer(room, wide, tex)};
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> ux(room.x_min + 0.01, room.x_max - 0.01), uy(room.y_min + 0.01, room.y_max - 0.01),
      uz(room.z_min + 0.01, room.z_max - 0.01);
  std::normal_distribution<double> n01;
  size_t differing = 0, images = 0, pixels = 0;
  dataset::GreyImage fast, ref;
  for (const sim::Renderer& r : renderers)
    for (int i = 0; i < 60; ++i) {
      const Eigen::Vector3d p(ux(rng), uy(rng), uz(rng));
      Eigen::Quaterniond q(n01(rng), n01(rng), n01(rng), n01(rng));
      if (i % 6 == 0) {  // 90-degree multiples about the axes: rays along the room's axes
        const double k = std::numbers::pi / 2;
        q = Eigen::AngleAxisd(k * (i % 4), Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(k * (i / 6 % 4), Eigen::Vector3d::UnitX());
      }
      q.normalize();
      r.render(p, q, fast);
      r.render_reference(p, q, ref);
      REQUIRE(fast.rows == ref.rows);
      REQUIRE(fast.cols == ref.cols);
      for (size_t k = 0; k < ref.data.size(); ++k) differing += fast.data[k] != ref.data[k];
      pixels += ref.data.size();
      ++images;
      if (i % 10 == 0) {  // accumulation with weight 1 is the unrounded image
        std::vector<float> acc;
        r.accumulate(p, q, 1.0f, acc);
        REQUIRE(acc.size() == ref.data.size());
        size_t off = 0;
        for (size_t k = 0; k < acc.size(); ++k)
          off += static_cast<uint8_t>(std::clamp(acc[k] + 0.5f, 0.0f, 255.0f)) != ref.data[k];
        CHECK(off == 0);
      }
    }
  INFO(images << " images, " << pixels << " pixels");
  CHECK(differing == 0);
}
