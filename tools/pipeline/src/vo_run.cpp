#include "pipeline/vo_run.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <utility>

#include "fpsp/device.hpp"
#include "fpsp/noise.hpp"

namespace pipeline {

void VoRunOptions::validate() const {
  front_end.validate();
  if (noise != "off" && noise != "device") throw std::invalid_argument("VoRunOptions: noise must be 'off' or 'device'");
  odometry.validate();
}

namespace {

bitvo::OdometryOptions with_camera(bitvo::OdometryOptions o, const dataset::PinholeRadTan& camera) {
  o.camera = camera;
  return o;
}

fpsp::DeviceOptions device_for(const dataset::PinholeRadTan& camera, const std::string& noise) {
  fpsp::DeviceOptions d;
  d.rows = camera.height;
  d.cols = camera.width;
  d.noise = fpsp::NoiseOptions::preset(noise);
  return d;
}

const VoRunOptions& validated(const VoRunOptions& o) {
  o.validate();
  return o;
}

}  // namespace

VoRunner::VoRunner(const dataset::PinholeRadTan& camera, const VoRunOptions& o)
    : opt_(validated(o)), vo_(with_camera(o.odometry, camera)), fe_(o.front_end), dev_(device_for(camera, o.noise)) {}

VoFrame VoRunner::process(const SourceFrame& sf) {
  img_.rows = sf.image.rows;
  img_.cols = sf.image.cols;
  img_.data = sf.image.data;
  const auto t0 = std::chrono::steady_clock::now();
  const readout::SensorFrame frame = fe_.process(dev_, img_, sf.t_ns);
  const auto t1 = std::chrono::steady_clock::now();
  VoFrame vf;
  vf.frontend_us = std::chrono::duration<double, std::micro>(t1 - t0).count();
  vf.device_time_us = frame.cost.device_time_us;
  vf.stats = vo_.process(frame);
  vf.gt_T_w_c = sf.gt_T_w_c;
  if (r_.frames == 0) t_first_ = sf.t_ns;
  ++r_.frames;
  host_us_.add(vf.stats.time_us);
  fe_us_.add(vf.frontend_us);
  switch (vf.stats.status) {
    case bitvo::TrackingStatus::Lost: ++r_.lost; break;
    case bitvo::TrackingStatus::BadFrame: ++r_.bad_frames; break;
    case bitvo::TrackingStatus::BadTimestamp: ++r_.bad_stamps; break;
    default: break;
  }
  if (vf.stats.pose_valid) {
    ++r_.tracked;
    if (!r_.initialised) r_.first_pose_s = static_cast<double>(sf.t_ns - t_first_) * 1e-9;
    r_.initialised = true;
    r_.estimate.push_back(eval::Pose{sf.t_ns, vf.stats.T_v_c.p, vf.stats.T_v_c.q});
  }
  r_.maps = std::max(r_.maps, vf.stats.map_id);
  // The truth of frames in stamp order only (a late frame's would break the
  // association, which needs increasing stamps; BIT-VO ignores such a frame).
  if (sf.gt_T_w_c && (r_.groundtruth.empty() || sf.gt_T_w_c->t_ns > r_.groundtruth.back().t_ns)) {
    r_.groundtruth.push_back(*sf.gt_T_w_c);
    if (last_gt_) r_.path_length_m += (sf.gt_T_w_c->p_w_b - *last_gt_).norm();
    last_gt_ = sf.gt_T_w_c->p_w_b;
  }
  return vf;
}

void VoRunner::reserve(size_t frames) {
  r_.estimate.reserve(frames);
  r_.groundtruth.reserve(frames);
}

VoRunResult VoRunner::take_result() {
  VoRunResult r = std::move(r_);
  r_ = VoRunResult{};
  r.median_host_us = host_us_.median();
  r.median_frontend_us = fe_us_.median();
  r.ate_sim3 = try_evaluate(r.groundtruth, r.estimate, eval::Alignment::Sim3);
  return r;
}

void drop_series(eval::EvalResult* e) {
  // swap with empties: clear() alone would keep the capacity
  std::vector<double>().swap(e->t_s);
  std::vector<double>().swap(e->ate_trans_series);
  eval::Trajectory().swap(e->est_aligned);
  eval::Trajectory().swap(e->gt_associated);
}

std::optional<eval::EvalResult> try_evaluate(const eval::Trajectory& gt, const eval::Trajectory& est, eval::Alignment a) {
  if (est.size() < 3 || gt.size() < 3) return std::nullopt;
  eval::EvalOptions eo;
  eo.align = a;
  eo.t_max_diff_s = 1e-4;  // the same frame stamps on both sides
  try {
    eval::EvalResult r = eval::evaluate(gt, est, eo);
    if (r.pairs < 3) return std::nullopt;
    return r;
  } catch (const std::exception&) {
    return std::nullopt;  // degenerate (e.g. all poses at one point): reported as no figure
  }
}

VoRunResult run_vo(FrameSource& src, const VoRunOptions& o, const std::function<void(const VoFrame&)>& on_frame) {
  const auto wall0 = std::chrono::steady_clock::now();
  VoRunner runner(src.camera(), o);
  runner.reserve(src.size());
  SourceFrame sf;
  while (src.next(sf)) {
    const VoFrame vf = runner.process(sf);
    if (on_frame) on_frame(vf);
  }
  VoRunResult r = runner.take_result();
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return r;
}

}  // namespace pipeline
