// BIT-VO end to end on synthetic readouts (host/include/bitvo/odometry.hpp):
// frames rendered by the simulator go through a software stand-in for the
// focal plane (OpenCV FAST 9/16 corners and a thresholded 3x3 Sobel edge map,
// the operations the front end reproduces exactly, docs/kernels.md), so this
// test needs no emulator. The emulated front end is tested end to end in
// tests/test_pipeline_vo.cpp.
#include <catch2/catch.hpp>

#include <cmath>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "bitvo/odometry.hpp"
#include "eval/metrics.hpp"
#include "sim/sequence.hpp"
#include "sim/suite.hpp"

namespace {

readout::SensorFrame software_front_end(const dataset::GreyImage& img, int64_t t_ns) {
  const cv::Mat m(img.rows, img.cols, CV_8U, const_cast<uint8_t*>(img.data.data()));
  std::vector<cv::KeyPoint> kps;
  cv::FAST(m, kps, 20, true, cv::FastFeatureDetector::TYPE_9_16);
  readout::SensorFrame f;
  f.t_ns = t_ns;
  f.width = img.cols;
  f.height = img.rows;
  for (const cv::KeyPoint& k : kps) {
    if (f.corners.size() >= 500) {
      f.corners_capped = true;
      break;
    }
    f.corners.push_back({static_cast<uint16_t>(std::lround(k.pt.x)), static_cast<uint16_t>(std::lround(k.pt.y))});
  }
  cv::Mat gx, gy;
  cv::Sobel(m, gx, CV_32F, 1, 0, 3);
  cv::Sobel(m, gy, CV_32F, 0, 1, 3);
  f.edges.assign(static_cast<size_t>(f.edge_stride() * f.height), 0);
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x)
      if (std::abs(gx.at<float>(y, x)) + std::abs(gy.at<float>(y, x)) > 200.0f)
        f.edges[static_cast<size_t>(y * f.edge_stride() + x / 8)] |= static_cast<uint8_t>(1u << (x % 8));
  return f;
}

struct Run {
  eval::Trajectory est, gt;
  int lost = 0, maps = 0;
  bool any_nan = false;
  double length = 0;
};

Run run_suite(const std::string& name, double duration, const bitvo::OdometryOptions& opt = {}) {
  sim::SequenceOptions so;
  so.duration_s = duration;
  sim::Sequence seq(sim::path_from_spec(name), so);
  bitvo::Odometry vo(opt);
  sim::SimFrame f;
  Run r;
  Eigen::Vector3d last = Eigen::Vector3d::Zero();
  while (seq.next(f)) {
    const bitvo::FrameStats s = vo.process(software_front_end(f.image, f.t_ns));
    r.any_nan = r.any_nan || !s.T_v_c.p.allFinite() || !s.covariance.allFinite();
    r.lost += s.status == bitvo::TrackingStatus::Lost;
    r.maps = std::max(r.maps, s.map_id);
    if (f.index > 0) r.length += (f.T_w_c.p_w_b - last).norm();
    last = f.T_w_c.p_w_b;
    r.gt.push_back(f.T_w_c);
    if (s.pose_valid) r.est.push_back(eval::Pose{f.t_ns, s.T_v_c.p, s.T_v_c.q});
  }
  return r;
}

}  // namespace

TEST_CASE("odometry: tracks a simulated straight walk (software front end)", "[bitvo][odometry]") {
  const Run r = run_suite("C", 4.0);
  CHECK_FALSE(r.any_nan);
  REQUIRE(r.est.size() > 500);
  eval::EvalOptions eo;
  eo.align = eval::Alignment::Sim3;
  eo.t_max_diff_s = 1e-4;
  const eval::EvalResult e = eval::evaluate(r.gt, r.est, eo);
  INFO("ATE rmse " << e.ate_trans_m.rmse << " m over " << e.pairs << " poses, path " << r.length << " m, lost "
                   << r.lost << ", maps " << r.maps);
  // A regression guard (measured 4.6 %): the 3 % target is checked on
  // the emulated front end (tests/test_pipeline_vo.cpp), whose thinning gives
  // steadier corners than OpenCV's non-maximum suppression.
  CHECK(e.ate_trans_m.rmse < 0.06 * r.length);
  CHECK(r.lost == 0);
  CHECK(r.maps == 1);
}

// A monocular map's unit is arbitrary, and over minutes BIT-VO's scale drifts
// by orders of magnitude (docs/bitvo.md); fixed depth limits in map units
// (triangulation's 1e-3 to 1e3) then refused every new point, and a run of
// `curve` lost its map for good after 130 s. The same frames with the map in
// other units must give the same trajectory in those units.
TEST_CASE("odometry: the map's unit changes nothing but the unit", "[bitvo][odometry]") {
  const Run ref = run_suite("C", 3.5);
  REQUIRE(ref.est.size() > 200);
  for (const double unit : {std::ldexp(1.0, -17), std::ldexp(1.0, 17)}) {  // powers of 2: exact rescaling
    bitvo::OdometryOptions o;
    o.first_map_depth = unit;
    const Run r = run_suite("C", 3.5, o);
    INFO("first_map_depth " << unit);
    REQUIRE(r.est.size() == ref.est.size());
    CHECK(r.lost == ref.lost);
    CHECK(r.maps == ref.maps);
    double worst = 0, extent = 0;
    for (size_t i = 0; i < r.est.size(); ++i) {
      REQUIRE(r.est[i].t_ns == ref.est[i].t_ns);
      worst = std::max(worst, (r.est[i].p_w_b / unit - ref.est[i].p_w_b).norm());
      extent = std::max(extent, ref.est[i].p_w_b.norm());
    }
    INFO("worst position difference " << worst << " of an extent of " << extent << " (map units of the reference)");
    CHECK(worst < 1e-9 * extent);
  }
}

TEST_CASE("odometry: bad frames and stamps give a status, never NaN", "[bitvo][odometry]") {
  bitvo::Odometry vo;
  readout::SensorFrame empty;
  empty.t_ns = 10;
  bitvo::FrameStats s = vo.process(empty);  // no edge map at all
  CHECK(s.status == bitvo::TrackingStatus::BadFrame);
  CHECK_FALSE(s.pose_valid);
  empty.edges.assign(static_cast<size_t>(empty.edge_stride() * empty.height), 0);
  empty.t_ns = 20;
  CHECK(vo.process(empty).status == bitvo::TrackingStatus::BadFrame);  // no corners, empty edges
  CHECK(vo.process(empty).status == bitvo::TrackingStatus::BadTimestamp);  // the same stamp again
  empty.t_ns = 5;
  CHECK(vo.process(empty).status == bitvo::TrackingStatus::BadTimestamp);  // out of order
  readout::SensorFrame wrong = empty;
  wrong.t_ns = 30;
  wrong.width = 128;  // not the camera's size
  s = vo.process(wrong);
  CHECK(s.status == bitvo::TrackingStatus::BadFrame);
  CHECK(s.T_v_c.p.allFinite());
  // A still camera never gives parallax: it stays initialising, with a reason.
  sim::TrajectoryParams tp;
  tp.kind = sim::Kind::Straight;
  const sim::Renderer ren;
  const sim::State st = sim::Trajectory(tp).at(0.0);
  const eval::Pose c = sim::camera_pose(st.pose());
  const dataset::GreyImage img = ren.render(c);
  bitvo::Odometry still;
  bitvo::FrameStats last;
  for (int i = 0; i < 60; ++i) last = still.process(software_front_end(img, 1000 + i * 3'333'333));
  CHECK(last.status == bitvo::TrackingStatus::Initializing);
  CHECK(last.init_status == bitvo::InitStatus::TooLittleParallax);
  CHECK_FALSE(last.pose_valid);
  CHECK(last.keypoints > 100);
}
