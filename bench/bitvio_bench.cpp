// Host-side benchmarks (docs/performance.md): the simulator's renderer,
// BIT-VO's local bundle adjustment (native and Ceres), BIT-VO per frame on
// recorded readouts (the emulated front end runs once,
// in the set-up, and is not timed), the filter's IMU step and updates, and
// the whole BIT-VIO pipeline (emulator included) on a suite sequence, rendered
// or replayed from memory, one thread or pipelined.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "bitvo/bundle_adjust.hpp"
#include "bitvo/odometry.hpp"
#include "fusion/ekf.hpp"
#include "fusion/relative.hpp"
#include "pipeline/vio_run.hpp"
#include "fpsp/device.hpp"
#include "kernels/front_end.hpp"
#include "sim/sequence.hpp"
#include "sim/suite.hpp"

namespace {

// Arg: 1 render() (the vector path where the CPU has AVX2), 0 the plain
// per-pixel loop (render_reference), for comparison.
void BM_render(benchmark::State& st) {
  const bool vector_path = st.range(0) != 0;
  const sim::Renderer r;
  const auto path = sim::path_from_spec("A");
  dataset::GreyImage img;
  double t = 0;
  for (auto _ : st) {
    const eval::Pose c = sim::camera_pose(path->at(t).pose());
    if (vector_path)
      r.render(c.p_w_b, c.q_w_b, img);
    else
      r.render_reference(c.p_w_b, c.q_w_b, img);
    benchmark::DoNotOptimize(img.data.data());
    t = t + 1.0 / 300 > path->duration() ? 0 : t + 1.0 / 300;
  }
  st.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(st.iterations()), benchmark::Counter::kIsRate);
}

// A suite trajectory's whole sequence, rendered in memory as it is read.
sim::Sequence suite_sequence(const std::string& name) {
  sim::SequenceOptions so;
  so.duration_s = sim::path_from_spec(name)->duration();
  return sim::Sequence(sim::path_from_spec(name), so);
}

// Readouts of a suite trajectory through the emulated front end (noise off).
const std::vector<readout::SensorFrame>& recorded(const std::string& name) {
  static std::vector<readout::SensorFrame> frames;  // benchmark fixture data, built once
  if (!frames.empty()) return frames;
  sim::Sequence seq = suite_sequence(name);
  const kernels::FrontEnd fe;
  fpsp::Device dev;
  sim::SimFrame f;
  fpsp::Image8 img;
  while (seq.next(f)) {
    img.rows = f.image.rows;
    img.cols = f.image.cols;
    img.data = f.image.data;
    frames.push_back(fe.process(dev, img, f.t_ns));
  }
  return frames;
}

// A local-BA problem of BIT-VO's size (ba_window 12, up to 2,000 points):
// 12 keyframes 10 cm apart, 1,500 points at 2 to 6 m, each seen by 3 to 8
// consecutive keyframes with 1 px noise (7,327 observations), 2 % gross
// outliers; the two oldest keyframes fixed, the others 1 deg / 2 cm off and
// the points 5 cm off, BIT-VO's 5 iterations. Arg: 0 the native solver,
// 1 Ceres' DENSE_SCHUR.
void BM_bundle_adjust(benchmark::State& st) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double fx = 257.27, fy = 258.0;
  std::vector<bitvo::BAKeyframe> kfs(12);
  for (size_t k = 0; k < kfs.size(); ++k) {
    kfs[k].T_v_c.p = Eigen::Vector3d(0.1 * static_cast<double>(k), 0.02 * std::sin(static_cast<double>(k)), 0.0);
    kfs[k].T_v_c.q = bitvo::exp_so3(Eigen::Vector3d(0.0, 0.01 * static_cast<double>(k), 0.0));
    kfs[k].fixed = k < 2;
  }
  std::vector<bitvo::BAPoint> pts;
  std::vector<bitvo::BAObservation> obs;
  while (pts.size() < 1500) {
    const int first = static_cast<int>(u(rng) * 10), len = 3 + static_cast<int>(u(rng) * 6);
    const Eigen::Vector3d p_c(4.0 * (u(rng) - 0.5), 4.0 * (u(rng) - 0.5), 2.0 + 4.0 * u(rng));
    const Eigen::Vector3d p_v = kfs[static_cast<size_t>(first)].T_v_c * p_c;
    const int point = static_cast<int>(pts.size());
    for (int k = first; k < std::min(12, first + len); ++k) {
      const Eigen::Vector3d x = kfs[static_cast<size_t>(k)].T_v_c.inverse() * p_v;
      Eigen::Vector2d xn(x.x() / x.z() + n(rng) / fx, x.y() / x.z() + n(rng) / fy);
      if (u(rng) < 0.02) xn += Eigen::Vector2d(15.0 / fx, -10.0 / fy);
      obs.push_back({k, point, xn});
    }
    pts.push_back({p_v, false});
  }
  for (auto& kf : kfs)
    if (!kf.fixed) {
      kf.T_v_c.p += 0.02 * Eigen::Vector3d(n(rng), n(rng), n(rng));
      kf.T_v_c.q = kf.T_v_c.q * bitvo::exp_so3(0.0175 * Eigen::Vector3d(n(rng), n(rng), n(rng)));
    }
  for (auto& p : pts) p.p_v += 0.05 * Eigen::Vector3d(n(rng), n(rng), n(rng));
  bitvo::BAOptions o;
  o.max_iterations = 5;
  o.max_time_s = 10;
  o.linear_solver = st.range(0) == 0 ? bitvo::BALinearSolver::Native : bitvo::BALinearSolver::DenseSchur;
  double final_cost = 0;
  for (auto _ : st) {
    auto k = kfs;
    auto p = pts;
    const bitvo::BAResult r = bitvo::bundle_adjust(k, p, obs, o);
    final_cost = r.final_cost;
    benchmark::DoNotOptimize(p.data());
  }
  st.counters["observations"] = static_cast<double>(obs.size());
  st.counters["final_cost"] = final_cost;
}

// One iteration = the whole sequence C (1,441 frames) through a fresh Odometry.
void BM_bitvo_sequence(benchmark::State& st) {
  const auto& frames = recorded("C");
  std::vector<double> us;
  for (auto _ : st) {
    bitvo::Odometry vo;
    for (const auto& f : frames) us.push_back(vo.process(f).time_us);
  }
  std::sort(us.begin(), us.end());
  st.counters["median_us_per_frame"] = us[us.size() / 2];
  st.counters["p90_us_per_frame"] = us[us.size() * 9 / 10];
  st.counters["max_us_per_frame"] = us.back();
  st.counters["frames"] = static_cast<double>(frames.size());
}

// A filter moving at 0.5 m/s, turning slowly, ready for updates.
fusion::Ekf moving_filter() {
  fusion::Ekf ekf;
  fusion::NominalState x;
  x.v_w_i = Eigen::Vector3d(0.5, 0.0, 0.0);
  x.lambda = 0.3;
  fusion::MatrixEd P = fusion::MatrixEd::Identity() * 1e-4;
  ekf.initialize(x, P);
  return ekf;
}

fusion::ImuSample sample(int64_t k) {
  return fusion::ImuSample{k * 2'500'000, Eigen::Vector3d(0.1, 0.0, 9.81), Eigen::Vector3d(0.0, 0.0, 0.2)};
}

// One IMU step (400 Hz): mean, F, Qd and the covariance (and a clone's cross-covariance).
void BM_ekf_propagate(benchmark::State& st) {
  fusion::Ekf ekf = moving_filter();
  if (st.range(0)) ekf.clone_pose();
  int64_t k = 1;
  for (auto _ : st) benchmark::DoNotOptimize(ekf.propagate(sample(k++)));
}

// One iterated relative update (stochastic clone), as bitvio run applies at 10 Hz.
void BM_ekf_update_relative(benchmark::State& st) {
  fusion::Ekf base = moving_filter();
  base.clone_pose();
  for (int k = 1; k <= 40; ++k) base.propagate(sample(k));
  const fusion::Matrix6d R = fusion::Matrix6d::Identity() * 1e-6;
  Eigen::Vector3d p;
  Eigen::Quaterniond q;
  fusion::measure_relative(base.clone(), base.state(), &p, &q);
  p += Eigen::Vector3d(1e-3, -2e-3, 5e-4);  // a residual to iterate on
  for (auto _ : st) {
    st.PauseTiming();
    fusion::Ekf ekf = base;
    st.ResumeTiming();
    benchmark::DoNotOptimize(ekf.update_relative(p, q, R));
  }
}

// One iterated absolute pose update.
void BM_ekf_update_pose(benchmark::State& st) {
  fusion::Ekf base = moving_filter();
  for (int k = 1; k <= 40; ++k) base.propagate(sample(k));
  Eigen::Vector3d p;
  Eigen::Quaterniond q;
  fusion::measure_pose(base.state(), &p, &q);
  p += Eigen::Vector3d(1e-3, -2e-3, 5e-4);
  const fusion::Matrix6d R = fusion::Matrix6d::Identity() * 1e-6;
  for (auto _ : st) {
    st.PauseTiming();
    fusion::Ekf ekf = base;
    st.ResumeTiming();
    benchmark::DoNotOptimize(ekf.update_pose(base.state().t_ns, p, q, R));
  }
}

// Suite F's frames as the simulator renders them, kept in memory, so a run
// can be timed without the renderer (a camera renders nothing).
class ReplaySource final : public pipeline::FrameSource {
 public:
  ReplaySource() {
    sim::Sequence seq = suite_sequence("F");
    pipeline::SimSource src(seq, "F");
    camera_ = src.camera();
    imu_ = src.imu();
    pipeline::SourceFrame f;
    while (src.next(f)) frames_.push_back(f);
  }
  void rewind() { next_ = 0; }
  bool next(pipeline::SourceFrame& f) override {
    if (next_ >= frames_.size()) return false;
    f = frames_[next_++];
    return true;
  }
  size_t size() const override { return frames_.size(); }
  dataset::PinholeRadTan camera() const override { return camera_; }
  std::string name() const override { return "F"; }
  std::optional<pipeline::ImuInfo> imu() const override { return imu_; }

 private:
  std::vector<pipeline::SourceFrame> frames_;  // 1,745 frames, about 115 MB
  size_t next_ = 0;
  dataset::PinholeRadTan camera_;
  std::optional<pipeline::ImuInfo> imu_;
};

// The whole pipeline on suite F: emulated front end, BIT-VO and the filter.
// Args: (pipelined 0 / 1, rendered 1 / replayed from memory 0). Pipelined,
// the source and the front end each run on a thread of their own (the
// default of bitvio run). Counters: frames per second of the stages' summed
// host time (the source excluded), its real-time factor at 300 FPS, and
// frames per second of wall clock with the source, the figure a pipelined
// run is for.
void BM_vio_pipeline(benchmark::State& st) {
  static ReplaySource replay;  // benchmark fixture data, built once
  double fps = 0, rtf = 0, wall_fps = 0, wall_rtf = 0;
  for (auto _ : st) {
    pipeline::VioRunOptions o;
    o.vo.stages.pipelined = st.range(0) == 1;
    pipeline::VioRunResult r;
    if (st.range(1) == 1) {
      sim::Sequence seq = suite_sequence("F");
      pipeline::SimSource src(seq, "F");
      r = pipeline::run_vio(src, o);
    } else {
      replay.rewind();
      r = pipeline::run_vio(replay, o);
    }
    fps = static_cast<double>(r.vo.frames) / r.pipeline_s;
    rtf = r.sequence_s / r.pipeline_s;
    wall_fps = static_cast<double>(r.vo.frames) / r.wall_s;
    wall_rtf = r.sequence_s / r.wall_s;
  }
  st.counters["pipeline_frames_per_s"] = fps;
  st.counters["realtime_factor_at_300fps"] = rtf;
  st.counters["wall_frames_per_s"] = wall_fps;
  st.counters["wall_realtime_factor_at_300fps"] = wall_rtf;
}

}  // namespace

BENCHMARK(BM_ekf_propagate)->Arg(0)->Arg(1);
BENCHMARK(BM_ekf_update_relative);
BENCHMARK(BM_ekf_update_pose);
BENCHMARK(BM_vio_pipeline)
    ->ArgNames({"pipelined", "rendered"})
    ->ArgsProduct({{0, 1}, {1, 0}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1)
    ->UseRealTime();
BENCHMARK(BM_render)->ArgName("vector")->Arg(0)->Arg(1)->UseRealTime();
BENCHMARK(BM_bitvo_sequence)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_bundle_adjust)->ArgName("ceres")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
