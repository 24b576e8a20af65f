// Fault injection (tools/pipeline/faults.hpp, docs/reliability.md).
//
// 1. FaultySource alone, on a cheap synthetic source whose frames and IMU
//    samples carry their own index: every fault is checked against the
//    untouched stream (what went missing, moved or changed, and by how
//    much), with exact counts, and switched off it is the identity.
// 2. The whole pipeline (front end, BIT-VO, filter) on a short simulated
//    sequence rendered once and replayed: under each fault it runs to the
//    end, its outputs are finite, its own counters see exactly what was
//    injected where that is decidable, and the SE(3) ATE stays below a bound
//    measured here with a margin (the A..H figures are in docs/reliability.md).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <set>

#include "pipeline/faults.hpp"
#include "pipeline/vio_run.hpp"
#include "sim/suite.hpp"

namespace {

using pipeline::FaultySource;
using pipeline::SourceFaultOptions;
using pipeline::SourceFrame;

constexpr int64_t kFramePeriodNs = 3'333'333;  // 300 FPS
constexpr int64_t kImuPeriodNs = 2'500'000;    // 400 Hz
constexpr int64_t kStartNs = 1'000'000'000;

// Frame k: stamp kStartNs + k period, a 16 x 16 image of values in [10, 200]
// that depend on k, a ground-truth pose that encodes k; IMU sample j: stamp
// kStartNs - 10 ms + j period, acc (j, 0, 9.81), gyro (0, 0, 1e-3 j).
class Synthetic final : public pipeline::FrameSource {
 public:
  explicit Synthetic(size_t frames) : n_(frames) {}
  bool next(SourceFrame& f) override {
    if (k_ >= n_) return false;
    f.t_ns = frame_stamp(k_);
    f.image.rows = f.image.cols = 16;
    f.image.data.resize(256);
    for (size_t i = 0; i < 256; ++i) f.image.data[i] = static_cast<uint8_t>(10 + (k_ * 7 + i * 3) % 191);
    f.gt_T_w_c = eval::Pose{f.t_ns, Eigen::Vector3d(static_cast<double>(k_), 1, 2), Eigen::Quaterniond::Identity()};
    f.imu.clear();
    while (sample_stamp(j_) <= f.t_ns) f.imu.push_back(sample(j_++));
    f.imu_next = sample(j_);
    ++k_;
    return true;
  }
  size_t size() const override { return n_; }
  dataset::PinholeRadTan camera() const override { return sim::default_camera(); }
  std::string name() const override { return "synthetic"; }
  std::optional<pipeline::ImuInfo> imu() const override { return pipeline::ImuInfo{}; }

  static int64_t frame_stamp(size_t k) { return kStartNs + static_cast<int64_t>(k) * kFramePeriodNs; }
  static int64_t sample_stamp(size_t j) { return kStartNs - 10'000'000 + static_cast<int64_t>(j) * kImuPeriodNs; }
  static fusion::ImuSample sample(size_t j) {
    const double x = static_cast<double>(j);
    return fusion::ImuSample{sample_stamp(j), Eigen::Vector3d(x, 0, 9.81), Eigen::Vector3d(0, 0, 1e-3 * x)};
  }
  static size_t frame_index(const SourceFrame& f) { return static_cast<size_t>(std::llround(f.gt_T_w_c->p_w_b.x())); }
  static size_t sample_index(const fusion::ImuSample& s) { return static_cast<size_t>(std::llround(s.acc.x())); }

 private:
  size_t n_, k_ = 0, j_ = 0;
};

struct Delivered {
  std::vector<SourceFrame> frames;
  std::vector<fusion::ImuSample> imu;  // all samples, in the order delivered
};

Delivered drain(pipeline::FrameSource& src) {
  Delivered d;
  SourceFrame f;
  while (src.next(f)) {
    d.imu.insert(d.imu.end(), f.imu.begin(), f.imu.end());
    d.frames.push_back(f);
  }
  return d;
}

Delivered with_faults(size_t frames, const SourceFaultOptions& o, pipeline::SourceFaultCounts* counts = nullptr) {
  Synthetic inner(frames);
  FaultySource src(inner, o);
  Delivered d = drain(src);
  if (counts) *counts = src.counts();
  return d;
}

// |x - n p| within 5 binomial standard deviations.
bool binomial_ok(size_t x, size_t n, double p) {
  const double m = static_cast<double>(n) * p, s = std::sqrt(static_cast<double>(n) * p * (1 - p));
  return std::abs(static_cast<double>(x) - m) <= 5 * s + 1;
}

// Each delivered frame's samples are stamped not after it, and after the
// previous delivered frame when the frames' stamps increase.
void check_partition(const Delivered& d) {
  for (size_t i = 0; i < d.frames.size(); ++i)
    for (const fusion::ImuSample& s : d.frames[i].imu) {
      REQUIRE(s.t_ns <= d.frames[i].t_ns);
      if (i > 0 && d.frames[i - 1].t_ns < d.frames[i].t_ns) REQUIRE(s.t_ns > d.frames[i - 1].t_ns);
    }
}

}  // namespace

TEST_CASE("FaultySource: with every fault off it is the identity", "[pipeline][faults]") {
  SourceFaultOptions off;
  CHECK_FALSE(off.any());
  Synthetic a(500), b(500);
  FaultySource src(b, off);
  SourceFrame fa, fb;
  size_t n = 0;
  while (a.next(fa)) {
    REQUIRE(src.next(fb));
    REQUIRE(fa.t_ns == fb.t_ns);
    REQUIRE(fa.image.data == fb.image.data);
    REQUIRE(fa.gt_T_w_c->p_w_b == fb.gt_T_w_c->p_w_b);
    REQUIRE(fa.imu.size() == fb.imu.size());
    for (size_t i = 0; i < fa.imu.size(); ++i) REQUIRE(fa.imu[i].t_ns == fb.imu[i].t_ns);
    REQUIRE(fa.imu_next.has_value() == fb.imu_next.has_value());
    if (fa.imu_next) REQUIRE(fa.imu_next->t_ns == fb.imu_next->t_ns);
    ++n;
  }
  CHECK_FALSE(src.next(fb));
  CHECK(n == 500);
  CHECK(src.counts().total() == 0);
  CHECK(src.counts().frames_in == 500);
}

TEST_CASE("FaultySource: dropped frames, their IMU samples kept", "[pipeline][faults]") {
  SourceFaultOptions o;
  o.drop_share = 0.1;
  pipeline::SourceFaultCounts c;
  const Delivered d = with_faults(3000, o, &c);
  CHECK(c.frames_in == 3000);
  CHECK(d.frames.size() + c.frames_dropped == 3000);
  CHECK(binomial_ok(c.frames_dropped, 3000, 0.1));
  CHECK(c.total() == c.frames_dropped);
  // Every sample up to the last frame arrives once, in order.
  const size_t expected = static_cast<size_t>((Synthetic::frame_stamp(2999) - Synthetic::sample_stamp(0)) / kImuPeriodNs) + 1;
  if (d.frames.back().t_ns == Synthetic::frame_stamp(2999)) CHECK(d.imu.size() == expected);
  for (size_t i = 0; i < d.imu.size(); ++i) REQUIRE(Synthetic::sample_index(d.imu[i]) == i);
  check_partition(d);
  // The delivered frames are the originals, untouched.
  for (const SourceFrame& f : d.frames) REQUIRE(f.t_ns == Synthetic::frame_stamp(Synthetic::frame_index(f)));
}

TEST_CASE("FaultySource: bursts of lost frames at the stated times", "[pipeline][faults]") {
  SourceFaultOptions o;
  o.burst_frames = 30;
  o.burst_start_s = 1.0;
  o.burst_period_s = 2.0;
  pipeline::SourceFaultCounts c;
  const Delivered d = with_faults(2100, o, &c);  // 7 s: bursts from 1, 3 and 5 s
  std::set<size_t> missing;
  for (size_t k = 0; k < 2100; ++k) missing.insert(k);
  for (const SourceFrame& f : d.frames) missing.erase(Synthetic::frame_index(f));
  std::set<size_t> expected;
  for (double t : {1.0, 3.0, 5.0}) {
    const size_t first = static_cast<size_t>(std::ceil(t * 1e9 / kFramePeriodNs - 1e-9));  // first frame at or after t
    for (size_t k = first; k < first + 30; ++k) expected.insert(k);
  }
  CHECK(missing == expected);
  CHECK(c.frames_burst_lost == 90);
  CHECK(c.frames_dropped == 0);
}

TEST_CASE("FaultySource: frames delivered after their successor", "[pipeline][faults]") {
  SourceFaultOptions o;
  o.frame_reorder_share = 0.05;
  pipeline::SourceFaultCounts c;
  const Delivered d = with_faults(3000, o, &c);
  REQUIRE(d.frames.size() == 3000);
  CHECK(binomial_ok(c.frames_reordered, 3000, 0.05));
  size_t descents = 0;
  std::set<size_t> seen;
  for (size_t i = 0; i < d.frames.size(); ++i) {
    seen.insert(Synthetic::frame_index(d.frames[i]));
    if (i > 0 && d.frames[i].t_ns < d.frames[i - 1].t_ns) {
      ++descents;
      // Late by exactly one place: the frame before it is its successor.
      CHECK(Synthetic::frame_index(d.frames[i - 1]) == Synthetic::frame_index(d.frames[i]) + 1);
    }
  }
  CHECK(descents == c.frames_reordered);
  CHECK(seen.size() == 3000);
  // No sample is lost or reordered; the late frame's samples came with its successor.
  for (size_t i = 0; i < d.imu.size(); ++i) REQUIRE(Synthetic::sample_index(d.imu[i]) == i);
}

TEST_CASE("FaultySource: stamp jitter of frames and IMU, the truth relabelled", "[pipeline][faults]") {
  SourceFaultOptions o;
  o.frame_jitter_s = 200e-6;
  o.imu_jitter_s = 100e-6;
  pipeline::SourceFaultCounts c;
  const Delivered d = with_faults(3000, o, &c);
  REQUIRE(d.frames.size() == 3000);
  double sf = 0;
  for (const SourceFrame& f : d.frames) {
    const double e = static_cast<double>(f.t_ns - Synthetic::frame_stamp(Synthetic::frame_index(f)));
    sf += e * e;
    REQUIRE(f.gt_T_w_c->t_ns == f.t_ns);  // the truth of the image, under its delivered stamp
  }
  CHECK(std::sqrt(sf / 3000) == Approx(200e3).epsilon(0.08));
  double si = 0;
  for (const fusion::ImuSample& s : d.imu) {
    const double e = static_cast<double>(s.t_ns - Synthetic::sample_stamp(Synthetic::sample_index(s)));
    si += e * e;
  }
  CHECK(std::sqrt(si / static_cast<double>(d.imu.size())) == Approx(100e3).epsilon(0.08));
  CHECK(c.frames_jittered == 3000);  // a zero draw at ns resolution is all but impossible
  CHECK(c.imu_jittered == c.imu_in);
  check_partition(d);
}

TEST_CASE("FaultySource: an IMU gap removes exactly the samples inside it", "[pipeline][faults]") {
  SourceFaultOptions o;
  o.imu_gap = pipeline::FaultWindow{2.0013, 0.15, 0};  // edges off the samples' 2.5 ms grid
  pipeline::SourceFaultCounts c;
  const Delivered d = with_faults(1500, o, &c);
  size_t in_gap = 0;
  const int64_t g0 = kStartNs + 2'001'300'000, g1 = g0 + 150'000'000;
  for (size_t j = 0; Synthetic::sample_stamp(j) <= Synthetic::frame_stamp(1499) + kImuPeriodNs; ++j)
    if (Synthetic::sample_stamp(j) >= g0 && Synthetic::sample_stamp(j) < g1) ++in_gap;
  CHECK(in_gap == 60);  // 150 ms at 400 Hz
  CHECK(c.imu_removed == in_gap);
  for (const fusion::ImuSample& s : d.imu) REQUIRE((s.t_ns < g0 || s.t_ns >= g1));
  CHECK(d.imu.size() + c.imu_removed == c.imu_in);
  CHECK(d.frames.size() == 1500);
  // Periodic: every 1 s from 2.0013 s, 0.15 s each, over 5 s of frames: 3 gaps.
  o.imu_gap.period_s = 1.0;
  with_faults(1500, o, &c);
  CHECK(c.imu_removed == 3 * in_gap);
}

TEST_CASE("FaultySource: IMU spikes of the stated size, never two in a row", "[pipeline][faults]") {
  SourceFaultOptions o;
  o.imu_spike_share = 0.03;
  o.imu_spike_acc_m_s2 = 100;
  o.imu_spike_gyro_rad_s = 10;
  pipeline::SourceFaultCounts c;
  const Delivered d = with_faults(3000, o, &c);
  size_t changed = 0;
  std::optional<size_t> last;
  for (const fusion::ImuSample& s : d.imu) {
    const size_t j = static_cast<size_t>(std::llround((s.t_ns - Synthetic::sample_stamp(0)) / static_cast<double>(kImuPeriodNs)));
    const fusion::ImuSample ref = Synthetic::sample(j);
    if ((s.acc - ref.acc).norm() > 1e-9 || (s.gyro - ref.gyro).norm() > 1e-12) {
      ++changed;
      REQUIRE((s.acc - ref.acc).norm() == Approx(100.0).epsilon(1e-9));
      REQUIRE((s.gyro - ref.gyro).norm() == Approx(10.0).epsilon(1e-9));
      if (last) REQUIRE(j != *last + 1);
      last = j;
    }
  }
  CHECK(changed == c.imu_spiked);
  CHECK(binomial_ok(c.imu_spiked, c.imu_in, 0.03 * 0.97));  // a spike's successor is spared
}

TEST_CASE("FaultySource: swapped IMU samples, pairs that never overlap", "[pipeline][faults]") {
  SourceFaultOptions o;
  o.imu_reorder_share = 0.05;
  pipeline::SourceFaultCounts c;
  const Delivered d = with_faults(3000, o, &c);
  size_t inversions = 0;
  std::set<size_t> seen;
  for (size_t i = 0; i < d.imu.size(); ++i) {
    seen.insert(Synthetic::sample_index(d.imu[i]));
    if (i > 0 && d.imu[i].t_ns < d.imu[i - 1].t_ns) {
      ++inversions;
      CHECK(Synthetic::sample_index(d.imu[i]) + 1 == Synthetic::sample_index(d.imu[i - 1]));
    }
  }
  CHECK(inversions == c.imu_reordered);
  CHECK(seen.size() == d.imu.size());  // a permutation: nothing lost or doubled
  CHECK(binomial_ok(c.imu_reordered, c.imu_in, 0.05 * 0.95));
}

TEST_CASE("FaultySource: corrupted images of each kind", "[pipeline][faults]") {
  auto original = [](size_t k) {
    Synthetic s(k + 1);
    SourceFrame f;
    for (size_t i = 0; i <= k; ++i) s.next(f);
    return f.image.data;
  };
  for (pipeline::ImageCorruption kind :
       {pipeline::ImageCorruption::Black, pipeline::ImageCorruption::Block, pipeline::ImageCorruption::SaltPepper}) {
    SourceFaultOptions o;
    o.corrupt_share = 0.1;
    o.corrupt_kind = kind;
    o.corrupt_pixel_share = 0.2;
    pipeline::SourceFaultCounts c;
    const Delivered d = with_faults(300, o, &c);
    size_t changed = 0;
    for (const SourceFrame& f : d.frames) {
      const std::vector<uint8_t> orig = original(Synthetic::frame_index(f));
      if (f.image.data == orig) continue;
      ++changed;
      int r0 = 16, r1 = -1, c0 = 16, c1 = -1;
      size_t diff = 0;
      for (int r = 0; r < 16; ++r)
        for (int col = 0; col < 16; ++col) {
          const uint8_t v = f.image.at(r, col), w = orig[static_cast<size_t>(r * 16 + col)];
          if (v == w) continue;
          REQUIRE((v == 0 || v == 255));
          ++diff;
          r0 = std::min(r0, r), r1 = std::max(r1, r), c0 = std::min(c0, col), c1 = std::max(c1, col);
        }
      if (kind == pipeline::ImageCorruption::Black) REQUIRE(diff == 256);
      if (kind == pipeline::ImageCorruption::Block) {
        // One filled rectangle, 4 to 8 pixels a side on a 16 x 16 image.
        REQUIRE(diff == static_cast<size_t>((r1 - r0 + 1) * (c1 - c0 + 1)));
        REQUIRE((r1 - r0 + 1 >= 4 && r1 - r0 + 1 <= 8 && c1 - c0 + 1 >= 4 && c1 - c0 + 1 <= 8));
      }
      if (kind == pipeline::ImageCorruption::SaltPepper) REQUIRE(diff < 256);
    }
    INFO(pipeline::to_string(kind));
    CHECK(changed == c.images_corrupted);
    CHECK(binomial_ok(c.images_corrupted, 300, 0.1));
  }
}

TEST_CASE("FaultySource: deterministic per seed, and one fault does not move another", "[pipeline][faults]") {
  SourceFaultOptions o;
  o.drop_share = 0.1;
  auto dropped = [](const Delivered& d) {
    std::set<size_t> kept;
    for (const SourceFrame& f : d.frames) kept.insert(Synthetic::frame_index(f));
    return kept;
  };
  const std::set<size_t> a = dropped(with_faults(1000, o)), b = dropped(with_faults(1000, o));
  CHECK(a == b);
  SourceFaultOptions o2 = o;
  o2.seed = 2;
  CHECK(dropped(with_faults(1000, o2)) != a);
  SourceFaultOptions o3 = o;
  o3.imu_spike_share = 0.2;
  o3.corrupt_share = 0.3;
  o3.frame_jitter_s = 1e-4;
  CHECK(dropped(with_faults(1000, o3)) == a);
}

TEST_CASE("Fault options: validate() names the field", "[pipeline][faults]") {
  auto bad = [](auto set, const char* field) {
    SourceFaultOptions o;
    set(o);
    CHECK_THROWS_WITH(o.validate(), Catch::Contains(field));
  };
  bad([](SourceFaultOptions& o) { o.drop_share = 1.0; }, "drop_share");
  bad([](SourceFaultOptions& o) { o.drop_share = std::nan(""); }, "drop_share");
  bad([](SourceFaultOptions& o) { o.burst_frames = -1; }, "burst_frames");
  bad([](SourceFaultOptions& o) { o.frame_reorder_share = 1.5; }, "frame_reorder_share");
  bad([](SourceFaultOptions& o) { o.frame_jitter_s = -1e-6; }, "frame_jitter_s");
  bad([](SourceFaultOptions& o) { o.imu_gap.duration_s = -0.1; }, "imu_gap.duration_s");
  bad([](SourceFaultOptions& o) { o.imu_gap = pipeline::FaultWindow{1.0, 0.5, 0.4}; }, "imu_gap.period_s");
  bad([](SourceFaultOptions& o) { o.imu_spike_share = -0.1; }, "imu_spike_share");
  bad([](SourceFaultOptions& o) { o.imu_spike_acc_m_s2 = std::numeric_limits<double>::infinity(); }, "imu_spike_acc_m_s2");
  bad([](SourceFaultOptions& o) { o.imu_reorder_share = 2; }, "imu_reorder_share");
  bad([](SourceFaultOptions& o) { o.corrupt_pixel_share = 0; }, "corrupt_pixel_share");
  pipeline::VoFaultOptions v;
  v.outlier_deg = 200;
  CHECK_THROWS_WITH(v.validate(), Catch::Contains("outlier_deg"));
  v = {};
  v.blackout.start_s = -1;
  CHECK_THROWS_WITH(v.validate(), Catch::Contains("blackout.start_s"));
  pipeline::VioRunOptions r;
  r.vo_faults.outlier_share = 1.5;
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("outlier_share"));
  r = {};
  r.vo_faults.scale_step_factor = 0;
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("scale_step_factor"));
  r = {};
  r.vo_faults.p_i_c_error.y() = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("p_i_c_error"));
  r = {};
  r.vo_faults.p_i_c_error.y() = 0.01;
  CHECK(r.vo_faults.any());
  r = {};
  r.scale_refit_outliers = -1;
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("scale_refit_outliers"));
  r = {};
  r.scale_refit_ratio = 1.0;
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("scale_refit_ratio"));
  r = {};
  r.scale_refit_min_motion_m = 0;
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("scale_refit_min_motion_m"));
  r = {};
  r.scale_refit_timeout_s = 0;
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("scale_refit_timeout_s"));
  r = {};
  r.scale_refit_fallback_rel_sigma = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("scale_refit_fallback_rel_sigma"));
  CHECK(pipeline::parse_image_corruption("noise") == pipeline::ImageCorruption::SaltPepper);
  CHECK_THROWS_WITH(pipeline::parse_image_corruption("fog"), Catch::Contains("fog"));
  CHECK(pipeline::FaultWindow{1.0, 0.5, 2.0}.contains(3.2));
  CHECK_FALSE(pipeline::FaultWindow{1.0, 0.5, 2.0}.contains(3.6));
  CHECK_FALSE(pipeline::FaultWindow{1.0, 0.5, 0.0}.contains(3.2));
}

// ---- The whole pipeline under each fault.

namespace {

// Suite D (zigzag; still start, fusion from about 2.7 s), rendered once.
constexpr double kDuration = 4.5;

struct Recording {
  std::vector<SourceFrame> frames;
  dataset::PinholeRadTan camera;
  pipeline::ImuInfo imu;
};

const Recording& recording() {
  static const Recording r = [] {
    sim::SequenceOptions so;
    so.duration_s = kDuration;
    sim::Sequence seq(sim::path_from_spec("D"), so);
    pipeline::SimSource src(seq, "D");
    Recording rec;
    rec.camera = src.camera();
    rec.imu = *src.imu();
    SourceFrame f;
    while (src.next(f)) rec.frames.push_back(f);
    return rec;
  }();
  return r;
}

class Replay final : public pipeline::FrameSource {
 public:
  explicit Replay(const Recording& r) : r_(r) {}
  bool next(SourceFrame& f) override {
    if (k_ >= r_.frames.size()) return false;
    f = r_.frames[k_++];
    return true;
  }
  size_t size() const override { return r_.frames.size(); }
  dataset::PinholeRadTan camera() const override { return r_.camera; }
  std::string name() const override { return "D"; }
  std::optional<pipeline::ImuInfo> imu() const override { return r_.imu; }

 private:
  const Recording& r_;
  size_t k_ = 0;
};

bool all_finite(const eval::Trajectory& t) {
  for (const eval::Pose& p : t)
    if (!p.p_w_b.allFinite() || !p.q_w_b.coeffs().allFinite()) return false;
  return true;
}

struct Run {
  pipeline::VioRunResult r;
  pipeline::SourceFaultCounts injected;
  std::vector<pipeline::VioFrame> frames;
};

Run run(const SourceFaultOptions& so, const pipeline::VioRunOptions& o = {}) {
  Replay inner(recording());
  FaultySource src(inner, so);
  Run out;
  out.r = pipeline::run_vio(src, o, [&](const pipeline::VioFrame& f) { out.frames.push_back(f); });
  out.injected = src.counts();
  return out;
}

const Run& clean() {
  static const Run c = run(SourceFaultOptions{});
  return c;
}

double ate(const Run& x) { return x.r.bitvio_se3 ? x.r.bitvio_se3->ate_trans_m.rmse : 1e9; }

// What every faulted run must show: it ran to the end, produced finite
// poses and finite figures, and its ATE is within the bound.
void check_sound(const Run& x, double bound_m) {
  const Run& c = clean();
  REQUIRE(c.r.bitvio_se3.has_value());
  INFO("clean ATE " << ate(c) << " m, faulted " << ate(x) << " m, bound " << bound_m << " m; fused " << x.r.updates
                    << ", warnings " << x.r.warnings.total());
  CHECK(x.injected.frames_in == recording().frames.size());
  CHECK(x.r.init != pipeline::VioInit::None);
  CHECK(all_finite(x.r.bitvio));
  CHECK(all_finite(x.r.imu_only));
  CHECK(std::isfinite(x.r.lambda_final));
  CHECK(std::isfinite(x.r.mean_nis));
  CHECK(x.r.warnings.filter_failures == 0);
  REQUIRE(x.r.bitvio_se3.has_value());
  CHECK(std::isfinite(x.r.bitvio_se3->ate_trans_m.rmse));
  CHECK(ate(x) < bound_m);
}

}  // namespace

// One test case, so that the sequence is rendered and the fault-free run
// made once per process (ctest runs each test case in a process of its own).
TEST_CASE("Pipeline faults: under each fault the run ends, finite, with the faults seen and the ATE bounded",
          "[pipeline][faults]") {
  SECTION("the clean reference run fuses") {
    const Run& c = clean();
    INFO("clean ATE " << ate(c) << " m, updates " << c.r.updates);
    CHECK(c.r.updates >= 5);
    CHECK(c.r.init == pipeline::VioInit::Still);
    CHECK(ate(c) < 0.04);
    CHECK(c.r.warnings.total() - c.r.warnings.vo_outliers == 0);
  }
  SECTION("dropped frames and a burst of lost frames") {
    SourceFaultOptions o;
    o.drop_share = 0.1;
    o.burst_frames = 60;  // 0.2 s of frames, while fusing
    o.burst_start_s = 3.2;
    const Run x = run(o);
    CHECK(x.injected.frames_burst_lost == 60);
    CHECK(binomial_ok(x.injected.frames_dropped, x.injected.frames_in - 60, 0.1));
    CHECK(x.r.vo.frames == x.injected.frames_in - x.injected.frames_dropped - 60);
    check_sound(x, 0.06);
  }
  SECTION("an IMU gap of 150 ms and IMU spikes, each one seen") {
    SourceFaultOptions o;
    o.imu_gap = pipeline::FaultWindow{3.2013, 0.15, 0};  // edges off the samples' 2.5 ms grid
    o.imu_spike_share = 0.02;
    const Run x = run(o);
    size_t in_gap = 0;  // counted on the recording itself
    const int64_t g0 = recording().frames.front().t_ns + 3'201'300'000, g1 = g0 + 150'000'000;
    for (const SourceFrame& f : recording().frames)
      for (const fusion::ImuSample& s : f.imu)
        if (s.t_ns >= g0 && s.t_ns < g1) ++in_gap;
    CHECK(in_gap == 60);  // 150 ms at 400 Hz
    CHECK(x.injected.imu_removed == in_gap);
    CHECK(x.r.warnings.imu_gaps == 1);  // one step across it
    REQUIRE(x.injected.imu_spiked > 10);
    CHECK(x.r.warnings.imu_spikes == x.injected.imu_spiked);
    check_sound(x, 0.06);
  }
  SECTION("reordered frames and IMU samples, each late one caught") {
    SourceFaultOptions o;
    o.frame_reorder_share = 0.02;
    o.imu_reorder_share = 0.02;
    const Run x = run(o);
    REQUIRE(x.injected.frames_reordered > 5);
    REQUIRE(x.injected.imu_reordered > 5);
    CHECK(x.r.vo.bad_stamps == x.injected.frames_reordered);
    CHECK(x.r.warnings.frames_out_of_order == x.injected.frames_reordered);
    CHECK(x.r.warnings.imu_out_of_order == x.injected.imu_reordered);
    // No output pose for a late frame, and the trajectory's stamps increase.
    CHECK(x.r.bitvio.size() + x.injected.frames_reordered <= x.r.vo.frames);
    for (size_t i = 1; i < x.r.bitvio.size(); ++i) REQUIRE(x.r.bitvio[i].t_ns > x.r.bitvio[i - 1].t_ns);
    check_sound(x, 0.06);
  }
  SECTION("stamp jitter on frames and IMU") {
    SourceFaultOptions o;
    o.frame_jitter_s = 300e-6;
    o.imu_jitter_s = 200e-6;
    const Run x = run(o);
    CHECK(x.injected.frames_jittered == x.injected.frames_in);
    check_sound(x, 0.06);
  }
  SECTION("a VO blackout of 1 s") {
    pipeline::VioRunOptions o;
    o.vo_faults.blackout = pipeline::FaultWindow{3.0, 1.0, 0};
    const Run x = run(SourceFaultOptions{}, o);
    // BIT-VO itself is untouched: its poses in the window are the ones withheld.
    const Run& c = clean();
    size_t in_window = 0;
    const int64_t t0 = recording().frames.front().t_ns;
    for (const pipeline::VioFrame& f : c.frames) {
      const double t = static_cast<double>(f.vo.stats.t_ns - t0) * 1e-9;
      if (f.vo.stats.pose_valid && t >= 3.0 && t < 4.0) ++in_window;
    }
    CHECK(in_window > 250);
    CHECK(x.r.vo_faults.blacked_out == in_window);
    CHECK(x.r.vo.estimate.size() == c.r.vo.estimate.size());
    for (const pipeline::VioFrame& f : x.frames) {
      const double t = static_cast<double>(f.vo.stats.t_ns - t0) * 1e-9;
      if (t >= 3.0 && t < 4.0) REQUIRE_FALSE(f.updated);
    }
    check_sound(x, 0.08);
  }
  SECTION("outlier VO poses of 0.5 m and 20 degrees") {
    pipeline::VioRunOptions o;
    o.vo_faults.outlier_share = 0.05;
    const Run x = run(SourceFaultOptions{}, o);
    const Run& c = clean();
    REQUIRE(x.frames.size() == c.frames.size());
    size_t perturbed = 0;
    for (size_t k = 0; k < x.frames.size(); ++k) {
      const bitvo::FrameStats &a = x.frames[k].vo.stats, &b = c.frames[k].vo.stats;
      REQUIRE(a.pose_valid == b.pose_valid);
      if (x.frames[k].vo_fault != pipeline::VoFault::Outlier) {
        REQUIRE(a.T_v_c.p == b.T_v_c.p);
        continue;
      }
      ++perturbed;
      CHECK(a.T_v_c.q.angularDistance(b.T_v_c.q) * 180.0 / std::numbers::pi == Approx(20.0).epsilon(1e-6));
      CHECK((a.covariance - b.covariance).norm() == 0.0);
      CHECK((a.T_v_c.p - b.T_v_c.p).norm() > 0.0);
    }
    CHECK(perturbed == x.r.vo_faults.outliers);
    CHECK(binomial_ok(perturbed, c.r.vo.tracked, 0.05));
    check_sound(x, 0.06);
  }
  SECTION("corrupted images") {
    SourceFaultOptions o;
    o.corrupt_share = 0.05;
    o.corrupt_kind = pipeline::ImageCorruption::Black;
    const Run x = run(o);
    REQUIRE(x.injected.images_corrupted > 20);
    // A black frame has no corners: BIT-VO reports it as a bad frame and keeps
    // its initialisation's reference (restarting it there, at one black frame
    // in 20, it never initialised).
    CHECK(x.r.vo.bad_frames == x.injected.images_corrupted);
    CHECK(x.r.vo.initialised);
    CHECK(x.r.updates >= 5);
    check_sound(x, 0.06);
  }
}

// Its own test case (ctest runs it beside the one above; the recording is
// rendered again in this process).
TEST_CASE("Pipeline faults: a scale collapse within BIT-VO's map is injected exactly and makes the filter refit lambda",
          "[pipeline][faults][refit]") {
  constexpr double kStep = 3.2, kFactor = 0.4;  // fusion starts at about 2.7 s
  pipeline::VioRunOptions o;
  o.scale_refit_outliers = 3;
  o.vo_faults.scale_step_s = kStep;
  o.vo_faults.scale_step_factor = kFactor;
  const Run x = run(SourceFaultOptions{}, o);
  const Run& c = clean();
  REQUIRE(x.frames.size() == c.frames.size());
  const int64_t t0 = recording().frames.front().t_ns;
  std::optional<Eigen::Vector3d> origin;
  size_t scaled = 0;
  for (size_t k = 0; k < x.frames.size(); ++k) {
    const bitvo::FrameStats &a = x.frames[k].vo.stats, &b = c.frames[k].vo.stats;
    REQUIRE(a.pose_valid == b.pose_valid);
    const double t = static_cast<double>(b.t_ns - t0) * 1e-9;
    const bool in_step = b.pose_valid && t >= kStep && b.map_id == c.frames.back().vo.stats.map_id;
    REQUIRE((x.frames[k].vo_fault == pipeline::VoFault::Scaled) == in_step);
    if (!in_step) {
      REQUIRE(a.T_v_c.p == b.T_v_c.p);
      continue;
    }
    if (!origin) origin = b.T_v_c.p;  // the first pose of the step is its fixed point
    ++scaled;
    CHECK((a.T_v_c.p - (*origin + kFactor * (b.T_v_c.p - *origin))).norm() < 1e-12);
    CHECK(a.T_v_c.q.angularDistance(b.T_v_c.q) == 0.0);
    CHECK((a.covariance.topLeftCorner<3, 3>() - kFactor * kFactor * b.covariance.topLeftCorner<3, 3>()).norm() <=
          1e-12 * b.covariance.norm());
    CHECK(a.covariance.bottomRightCorner<3, 3>() == b.covariance.bottomRightCorner<3, 3>());
  }
  CHECK(scaled > 300);
  CHECK(scaled == x.r.vo_faults.scaled);
  // The poses after the step are 2.5 times too short for lambda: gated, and
  // after scale_refit_outliers of them the filter pauses to fit lambda anew.
  INFO("gated " << x.r.warnings.vo_outliers << " (clean " << c.r.warnings.vo_outliers << "), refits "
                << x.r.warnings.scale_refits);
  CHECK(x.r.warnings.vo_outliers >= c.r.warnings.vo_outliers + 3);
  CHECK(x.r.warnings.scale_refits >= 1);
  CHECK(x.r.warnings.scale_refit_fallbacks == 0);  // the new fit succeeds within scale_refit_timeout_s
  CHECK(c.r.warnings.scale_refits == 0);  // the fault-free run has no off-scale poses
  check_sound(x, 0.05);

  // A refit that cannot succeed in time (here: sooner than the scale window
  // of 0.8 s fills) gives up, and fusion resumes with the lambda the filter
  // had, at once and exactly.
  pipeline::VioRunOptions g = o;
  g.scale_refit_timeout_s = 0.05;
  const Run gave_up = run(SourceFaultOptions{}, g);
  INFO("refits " << gave_up.r.warnings.scale_refits << ", given up " << gave_up.r.warnings.scale_refit_fallbacks);
  CHECK(gave_up.r.warnings.scale_refits >= 1);
  CHECK(gave_up.r.warnings.scale_refit_fallbacks == gave_up.r.warnings.scale_refits);
  size_t resumed = 0;
  for (size_t k = 1; k < gave_up.frames.size(); ++k) {
    const pipeline::VioFrame& p = gave_up.frames[k - 1];
    if (!p.fusing || gave_up.frames[k].fusing || gave_up.frames[k].vo.stats.map_id != p.vo.stats.map_id) continue;
    size_t j = k;  // a refit paused fusion at frame k: find where it resumed
    while (j < gave_up.frames.size() && !gave_up.frames[j].fusing) ++j;
    if (j == gave_up.frames.size()) break;  // the sequence ended first
    ++resumed;
    const double waited = static_cast<double>(gave_up.frames[j].vo.stats.t_ns - p.vo.stats.t_ns) * 1e-9;
    CHECK(waited < g.scale_refit_timeout_s + 0.02);
    CHECK(gave_up.frames[j].lambda == p.lambda);
  }
  CHECK(resumed >= 1);
  check_sound(gave_up, 0.05);

  o.scale_refit_outliers = 0;
  const Run off = run(SourceFaultOptions{}, o);
  CHECK(off.r.warnings.scale_refits == 0);
  CHECK(off.r.warnings.vo_outliers > x.r.warnings.vo_outliers);
}
