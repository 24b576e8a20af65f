// Trajectory evaluation against evo's published figure and independent
// constructions (known similarity transforms, hand-computed statistics).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

#include "eval/metrics.hpp"
#include "eval/trajectory.hpp"

namespace {
namespace fs = std::filesystem;

std::string ate_file(const char* name) {
  const fs::path p = fs::path(BITVIO_SOURCE_DIR) / ".." / "shared" / "data" / "ate" / name;
  INFO("evaluation fixtures expected in " << p.parent_path().string() << " (../shared/data beside the repository)");
  REQUIRE(fs::exists(p));
  return p.string();
}

std::string temp_file(const std::string& name, const std::string& text) {
  const fs::path p = fs::temp_directory_path() / ("bitvio_eval_" + name);
  std::ofstream(p) << text;
  return p.string();
}

eval::Trajectory random_walk(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, 0.05);
  eval::Trajectory t;
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  for (int i = 0; i < n; ++i) {
    p += Eigen::Vector3d(0.1 + g(rng), g(rng), 0.3 * g(rng));
    q = (q * Eigen::Quaterniond(Eigen::AngleAxisd(g(rng), Eigen::Vector3d(g(rng), 1, g(rng)).normalized()))).normalized();
    t.push_back({static_cast<int64_t>(i) * 50'000'000, p, q});
  }
  return t;
}
}  // namespace

eval::ReadOptions as_evo() {
  eval::ReadOptions o;
  o.keep_duplicate_stamps = true;  // the fixtures have some, and evo keeps them
  return o;
}

TEST_CASE("eval: reproduces evo's published ATE on TUM fr2/desk (SE(3), 0.008119 m)", "[eval]") {
  const auto gt = eval::read_trajectory(ate_file("fr2_desk_groundtruth.txt"), as_evo());
  const auto est = eval::read_trajectory(ate_file("fr2_desk_ORB.txt"), as_evo());
  CHECK(gt.format == eval::Format::Tum);
  const eval::EvalResult r = eval::evaluate(gt.poses, est.poses);
  INFO("pairs " << r.pairs << ", rmse " << r.ate_trans_m.rmse);
  CHECK(std::abs(r.ate_trans_m.rmse - 0.008119) <= 1e-6);
  CHECK(r.alignment.s == 1.0);
}

TEST_CASE("eval: the EuRoC V1_02 pair reads both formats and aligns with Sim(3)", "[eval]") {
  const auto gt = eval::read_trajectory(ate_file("V102_groundtruth.csv"), as_evo());
  const auto est = eval::read_trajectory(ate_file("V102.txt"), as_evo());
  CHECK(gt.format == eval::Format::EurocCsv);
  CHECK(est.format == eval::Format::Tum);
  eval::EvalOptions o;
  o.align = eval::Alignment::Sim3;
  const eval::EvalResult sim = eval::evaluate(gt.poses, est.poses, o);
  o.align = eval::Alignment::SE3;
  const eval::EvalResult se3 = eval::evaluate(gt.poses, est.poses, o);
  CHECK(sim.pairs > 100);
  CHECK(sim.ate_trans_m.rmse <= se3.ate_trans_m.rmse + 1e-12);  // more freedom cannot fit worse
  CHECK(sim.ate_trans_m.rmse < 0.5);
}

TEST_CASE("eval: a known similarity is recovered and leaves zero error", "[eval]") {
  const eval::Trajectory gt = random_walk(200, 1);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(3, -2, 0.5);
  const double s = 0.37;
  // est = the ground truth seen through the inverse similarity, with jittered stamps.
  eval::Trajectory est;
  for (const auto& p : gt) {
    eval::Pose e = p;
    e.t_ns += 3'000'000;  // 3 ms: within the 10 ms tolerance
    e.p_w_b = R.transpose() * (p.p_w_b - t) / s;
    e.q_w_b = Eigen::Quaterniond(R.transpose()) * p.q_w_b;
    est.push_back(e);
  }
  eval::EvalOptions o;
  o.align = eval::Alignment::Sim3;
  const eval::EvalResult r = eval::evaluate(gt, est, o);
  CHECK(r.pairs == gt.size());
  CHECK(r.alignment.s == Approx(s).epsilon(1e-9));
  CHECK((r.alignment.R - R).norm() < 1e-9);
  CHECK((r.alignment.t - t).norm() < 1e-9);
  CHECK(r.ate_trans_m.rmse < 1e-9);
  CHECK(r.ate_rot_deg.max < 1e-6);
  CHECK(r.rpe_trans_m.max < 1e-9);
  // SE(3) cannot undo the scale: the error is large.
  o.align = eval::Alignment::SE3;
  CHECK(eval::evaluate(gt, est, o).ate_trans_m.rmse > 1.0);
}

TEST_CASE("eval: statistics and association follow numpy and evo", "[eval]") {
  const eval::ErrorStats s = eval::stats_of({3, 1, 4, 1, 5});
  CHECK(s.mean == Approx(2.8));
  CHECK(s.median == Approx(3));
  CHECK(s.rmse == Approx(std::sqrt((9 + 1 + 16 + 1 + 25) / 5.0)));
  CHECK(s.std == Approx(std::sqrt(((0.2 * 0.2) + 1.8 * 1.8 * 2 + 1.2 * 1.2 + 2.2 * 2.2) / 5.0)));
  CHECK(s.min == 1);
  CHECK(s.max == 5);
  CHECK(eval::stats_of({1, 2, 3, 4}).median == Approx(2.5));
  // The shorter trajectory's stamps take the nearest of the longer one;
  // ties go to the earlier stamp; beyond the tolerance nothing pairs.
  eval::Trajectory a, b;
  const auto at = [](int64_t ms) {
    eval::Pose p;
    p.t_ns = ms * 1'000'000;
    return p;
  };
  for (int64_t t : {0, 10, 20, 30, 40}) a.push_back(at(t));
  for (int64_t t : {5, 26, 100}) b.push_back(at(t));
  const eval::Association m = eval::associate(a, b, 0.01);
  REQUIRE(m.est.size() == 2);
  CHECK(m.est == std::vector<size_t>{0, 1});
  CHECK(m.gt == std::vector<size_t>{0, 3});  // 5 ms: tie between 0 and 10 -> 0; 26 -> 30
}

TEST_CASE("eval: TUM writing round-trips and KITTI reads", "[eval]") {
  const eval::Trajectory t = random_walk(20, 2);
  const fs::path p = fs::temp_directory_path() / "bitvio_eval_roundtrip.tum";
  eval::write_tum(p.string(), t);
  const auto back = eval::read_trajectory(p.string());
  REQUIRE(back.poses.size() == t.size());
  for (size_t i = 0; i < t.size(); ++i) {
    CHECK(back.poses[i].t_ns == t[i].t_ns);
    CHECK((back.poses[i].p_w_b - t[i].p_w_b).norm() < 1e-8);
    CHECK(back.poses[i].q_w_b.angularDistance(t[i].q_w_b) < 1e-8);
  }
  const std::string k = temp_file("kitti.txt", "1 0 0 1 0 1 0 2 0 0 1 3\n0 -1 0 4 1 0 0 5 0 0 1 6\n");
  const auto kt = eval::read_trajectory(k);
  CHECK(kt.format == eval::Format::Kitti);
  REQUIRE(kt.poses.size() == 2);
  CHECK(kt.poses[1].t_ns == 100'000'000);
  CHECK(kt.poses[1].p_w_b == Eigen::Vector3d(4, 5, 6));
  CHECK(kt.poses[1].q_w_b.angularDistance(Eigen::Quaterniond(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()))) < 1e-12);
}

TEST_CASE("eval: bad input names the file and line", "[eval]") {
  const auto msg = [](const std::string& text, bool lenient = false) {
    eval::ReadOptions o;
    o.lenient = lenient;
    const std::string f = temp_file("bad.txt", text);
    try {
      const auto r = eval::read_trajectory(f, o);
      return "read " + std::to_string(r.poses.size()) + ", skipped " + std::to_string(r.skipped.size());
    } catch (const eval::Error& e) {
      return std::string(e.what());
    }
  };
  const std::string ok = "1 0 0 0 0 0 0 1\n";
  CHECK_THAT(msg(ok + "2 0 0 x 0 0 0 1\n"), Catch::Contains("bad.txt:2") && Catch::Contains("'x' is not a number"));
  CHECK_THAT(msg(ok + "2 0 0 nan 0 0 0 1\n"), Catch::Contains(":2: a value is not finite"));
  CHECK_THAT(msg(ok + "1 0 0 0 0 0 0 1\n"), Catch::Contains(":2: duplicate timestamp"));
  CHECK_THROWS_WITH(eval::read_trajectory(ate_file("fr2_desk_groundtruth.txt")), Catch::Contains(":10863: duplicate timestamp"));
  CHECK_THAT(msg(ok + "0.5 0 0 0 0 0 0 1\n"), Catch::Contains(":2: timestamp goes back in time"));
  CHECK_THAT(msg(ok + "2 0 0 0 0 0 0\n"), Catch::Contains(":2: a TUM row has 8 numbers"));
  CHECK_THAT(msg(ok + "2 0 0 0 0 0 0 0\n"), Catch::Contains(":2: the quaternion is zero"));
  CHECK_THAT(msg("1 2 3\n"), Catch::Contains(":1: cannot tell the format"));
  CHECK_THAT(msg("# only a comment\n"), Catch::Contains("no poses"));
  CHECK(msg(ok + "2 0 0 x 0 0 0 1\n3 0 0 0 0 0 0 1\n", true) == "read 2, skipped 1");
  CHECK_THROWS_WITH(eval::read_trajectory("/nonexistent/traj.txt"), Catch::Contains("/nonexistent/traj.txt: cannot open"));
  eval::Trajectory a = random_walk(10, 3), b = random_walk(10, 4);
  for (auto& p : b) p.t_ns += 1'000'000'000'000;
  CHECK_THROWS_WITH(eval::evaluate(a, b), Catch::Contains("no timestamps"));
}

TEST_CASE("eval: jitter is the RMS second difference over evenly spaced runs", "[eval]") {
  // A parabola p = (a t^2 / 2, 0, 0) has second difference a dt^2 everywhere.
  const double a = 0.8, dt = 1.0 / 300.0;
  eval::Trajectory t;
  for (int k = 0; k < 50; ++k) {
    const double s = k * dt;
    t.push_back(eval::Pose{static_cast<int64_t>(std::llround(s * 1e9)), Eigen::Vector3d(0.5 * a * s * s, 1.0, 2.0),
                           Eigen::Quaterniond::Identity()});
  }
  CHECK(eval::jitter_m(t) == Approx(a * dt * dt).epsilon(1e-6));
  // Rigid motion of the whole trajectory leaves it; a scale scales it.
  eval::Trajectory moved = t, scaled = t;
  const Eigen::Quaterniond R(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
  for (auto& p : moved) p.p_w_b = R * p.p_w_b + Eigen::Vector3d(4, 5, 6);
  for (auto& p : scaled) p.p_w_b *= 3.0;
  CHECK(eval::jitter_m(moved) == Approx(a * dt * dt).epsilon(1e-6));
  CHECK(eval::jitter_m(scaled) == Approx(3 * a * dt * dt).epsilon(1e-6));
  // Alternating +-e noise on a straight line: second difference 4e (interior).
  eval::Trajectory noisy;
  const double e = 0.002;
  for (int k = 0; k < 40; ++k)
    noisy.push_back(eval::Pose{k * 10'000'000LL, Eigen::Vector3d(0.01 * k, (k % 2 ? e : -e), 0.0), Eigen::Quaterniond::Identity()});
  CHECK(eval::jitter_m(noisy) == Approx(4 * e).epsilon(1e-9));
  // A missing frame breaks the run: the triples across the gap are skipped.
  eval::Trajectory gap = noisy;
  gap.erase(gap.begin() + 20);
  CHECK(eval::jitter_m(gap) == Approx(4 * e).epsilon(1e-9));
  CHECK(eval::jitter_m(eval::Trajectory(t.begin(), t.begin() + 2)) == 0.0);
}
