#include "run.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <memory>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "common.hpp"
#include "common/progress.hpp"
#include "eval/trajectory.hpp"
#include "pipeline/vio_run.hpp"
#include "sim/suite.hpp"

namespace bitvio_cli {
namespace {

namespace fs = std::filesystem;

double rot_error_deg(const eval::Pose& gt, const eval::Pose& est) {
  return gt.q_w_b.angularDistance(est.q_w_b) * 180.0 / 3.14159265358979323846;
}

// One aligned series for the plots: t, position, translation and rotation error.
void write_series(const fs::path& file, const eval::EvalResult& r, double t0_s) {
  std::ofstream f(file);
  if (!f) throw std::runtime_error(file.string() + ": cannot write");
  f << "# t_s x y z trans_err_m rot_err_deg\n" << std::setprecision(9);
  for (size_t i = 0; i < r.pairs; ++i) {
    const auto& e = r.est_aligned[i].p_w_b;
    f << r.t_s[i] - t0_s << ' ' << e.x() << ' ' << e.y() << ' ' << e.z() << ' ' << r.ate_trans_series[i] << ' '
      << rot_error_deg(r.gt_associated[i], r.est_aligned[i]) << '\n';
  }
}

// PNG plots with gnuplot (gnuplot-nox): top view against ground truth, and the
// translation and rotation errors over time of IMU-only, BIT-VO and BIT-VIO.
// Data and script stay beside the PNGs so the figures can be redrawn.
void write_plots(const fs::path& dir, const pipeline::VioRunResult& r, const std::string& name) {
  if (r.vo.groundtruth.empty()) return;
  const double t0 = static_cast<double>(r.vo.groundtruth.front().t_ns) * 1e-9;
  {
    std::ofstream g(dir / "groundtruth.dat");
    if (!g) throw std::runtime_error((dir / "groundtruth.dat").string() + ": cannot write");
    g << std::setprecision(9);
    for (const auto& p : r.vo.groundtruth)
      g << static_cast<double>(p.t_ns) * 1e-9 - t0 << ' ' << p.p_w_b.x() << ' ' << p.p_w_b.y() << ' ' << p.p_w_b.z() << '\n';
  }
  std::string top = "plot 'groundtruth.dat' u 2:3 w l lw 3 lc rgb 'black' t 'ground truth'";
  std::string trans = "plot ", rot = "plot ";
  bool any = false;
  auto add = [&](const std::optional<eval::EvalResult>& e, const char* file, const char* title, const char* colour) {
    if (!e) return;
    write_series(dir / file, *e, t0);
    top += std::string(", '") + file + "' u 2:3 w l lw 1.5 lc rgb '" + colour + "' t '" + title + "'";
    const std::string sep = any ? ", " : "";
    trans += sep + "'" + file + "' u 1:5 w l lw 1.5 lc rgb '" + colour + "' t '" + title + "'";
    rot += sep + "'" + file + "' u 1:6 w l lw 1.5 lc rgb '" + colour + "' t '" + title + "'";
    any = true;
  };
  add(r.imu_only_se3, "imu_only_aligned.dat", "IMU only (SE(3))", "#999999");
  add(r.vo.ate_sim3, "bitvo_aligned.dat", "BIT-VO (Sim(3))", "#d62728");
  add(r.bitvio_se3, "bitvio_aligned.dat", "BIT-VIO (SE(3))", "#1f77b4");
  if (!any) return;
  // The view is the ground truth's extent (IMU-only may fly off): 30 % margin.
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (const auto& p : r.vo.groundtruth) {
    x0 = std::min(x0, p.p_w_b.x()), x1 = std::max(x1, p.p_w_b.x());
    y0 = std::min(y0, p.p_w_b.y()), y1 = std::max(y1, p.p_w_b.y());
  }
  const double m = 0.3 * std::max({x1 - x0, y1 - y0, 0.2});
  std::ofstream gp(dir / "plots.gp");
  gp << std::setprecision(6) << "set terminal png size 900,700\nset grid\nset key top left\n"
     << "set output 'trajectory_top.png'\nset title '" << name << ": top view (x-y), aligned to ground truth'\n"
     << "set xlabel 'x [m]'\nset ylabel 'y [m]'\nset size ratio -1\n"
     << "set xrange [" << x0 - m << ":" << x1 + m << "]\nset yrange [" << y0 - m << ":" << y1 + m << "]\n"
     << top << "\n"
     << "set size noratio\nset autoscale\nset logscale y\nset xlabel 't [s]'\n"
     << "set output 'error_translation.png'\nset title '" << name << ": translation error'\nset ylabel 'error [m]'\n"
     << trans << "\n"
     << "set output 'error_rotation.png'\nset title '" << name << ": rotation error'\nset ylabel 'error [deg]'\n"
     << rot << "\n";
  gp.close();
  run_gnuplot(dir, true, "; --no-plots skips the plots");
}

Json ate_json(const std::optional<eval::EvalResult>& e, double length_m, double jitter_m) {
  Json j = Json::object();
  if (e) {
    j.set("rmse", e->ate_trans_m.rmse);
    j.set("median", e->ate_trans_m.median);
    j.set("max", e->ate_trans_m.max);
    j.set("share_of_length", length_m > 0 ? e->ate_trans_m.rmse / length_m : 0.0);
    j.set("rot_rmse_deg", e->ate_rot_deg.rmse);
    j.set("scale", e->alignment.s);
    j.set("poses", static_cast<unsigned long long>(e->pairs));
  } else {
    j.set("rmse", Json());  // no figure: no ground truth or too few poses
    j.set("median", Json());
  }
  j.set("jitter", jitter_m);
  return j;
}

Json warnings_json(const pipeline::VioWarnings& w) {
  Json j = Json::object();
  j.set("imu_nonfinite", static_cast<unsigned long long>(w.imu_nonfinite));
  j.set("imu_out_of_order", static_cast<unsigned long long>(w.imu_out_of_order));
  j.set("imu_gaps", static_cast<unsigned long long>(w.imu_gaps));
  j.set("imu_spikes", static_cast<unsigned long long>(w.imu_spikes));
  j.set("vo_covariance_repaired", static_cast<unsigned long long>(w.vo_covariance_repaired));
  j.set("vo_covariance_rejected", static_cast<unsigned long long>(w.vo_covariance_rejected));
  j.set("vo_outliers", static_cast<unsigned long long>(w.vo_outliers));
  j.set("vo_gate_bypassed", static_cast<unsigned long long>(w.vo_gate_bypassed));
  j.set("vo_rejected", static_cast<unsigned long long>(w.vo_rejected));
  j.set("map_changes", static_cast<unsigned long long>(w.map_changes));
  j.set("scale_refits", static_cast<unsigned long long>(w.scale_refits));
  j.set("scale_refit_fallbacks", static_cast<unsigned long long>(w.scale_refit_fallbacks));
  j.set("filter_failures", static_cast<unsigned long long>(w.filter_failures));
  j.set("frames_out_of_order", static_cast<unsigned long long>(w.frames_out_of_order));
  j.set("total", static_cast<unsigned long long>(w.total()));
  return j;
}

using Count = unsigned long long;

Json vec3_json(const Eigen::Vector3d& v) {
  Json a = Json::array();
  for (int k = 0; k < 3; ++k) a.push(v[k]);
  return a;
}

// The simulator settings of the run's simulated sequences (so a report says
// which room, IMU noise and turn-on biases it was measured with).
Json simulator_json(const SimArgs& a) {
  const sim::ImuOptions imu = imu_options(a);
  Json j = Json::object();
  j.set("fps", a.fps);
  j.set("imu_rate_hz", imu.rate_hz);
  j.set("imu_seed", static_cast<Count>(imu.seed));
  j.set("imu_noise", imu.noise);
  j.set("turn_on_acc_bias", imu.bias_acc0_sigma);    // m/s^2 per axis (1 sigma)
  j.set("turn_on_gyro_bias", imu.bias_gyro0_sigma);  // rad/s per axis (1 sigma)
  j.set("texture_seed", static_cast<Count>(a.texture_seed));
  j.set("blur_exposure_s", a.blur_exposure);
  j.set("gain_amplitude", a.gain_amplitude);
  j.set("gain_steps", a.gain_steps);
  return j;
}

// What was injected into one sequence and how the pipeline reacted (docs/reliability.md).
Json faults_json(const pipeline::SourceFaultCounts& c, const pipeline::VioRunResult& r) {
  Json in = Json::object();
  in.set("frames_in", static_cast<Count>(c.frames_in));
  in.set("frames_dropped", static_cast<Count>(c.frames_dropped));
  in.set("frames_burst_lost", static_cast<Count>(c.frames_burst_lost));
  in.set("frames_reordered", static_cast<Count>(c.frames_reordered));
  in.set("frames_jittered", static_cast<Count>(c.frames_jittered));
  in.set("images_corrupted", static_cast<Count>(c.images_corrupted));
  in.set("imu_in", static_cast<Count>(c.imu_in));
  in.set("imu_removed", static_cast<Count>(c.imu_removed));
  in.set("imu_spiked", static_cast<Count>(c.imu_spiked));
  in.set("imu_jittered", static_cast<Count>(c.imu_jittered));
  in.set("imu_reordered", static_cast<Count>(c.imu_reordered));
  in.set("vo_blacked_out", static_cast<Count>(r.vo_faults.blacked_out));
  in.set("vo_outliers", static_cast<Count>(r.vo_faults.outliers));
  in.set("vo_scaled", static_cast<Count>(r.vo_faults.scaled));
  in.set("total", static_cast<Count>(c.total() + r.vo_faults.total()));
  const pipeline::VioWarnings& w = r.warnings;
  Json seen = Json::object();
  seen.set("frames", static_cast<Count>(r.vo.frames));
  seen.set("bitvo_lost", static_cast<Count>(r.vo.lost));
  seen.set("bitvo_bad_frames", static_cast<Count>(r.vo.bad_frames));
  seen.set("bitvo_bad_timestamps", static_cast<Count>(r.vo.bad_stamps));
  seen.set("bitvo_maps", r.vo.maps);
  seen.set("frames_out_of_order", static_cast<Count>(w.frames_out_of_order));
  seen.set("imu_nonfinite", static_cast<Count>(w.imu_nonfinite));
  seen.set("imu_out_of_order", static_cast<Count>(w.imu_out_of_order));
  seen.set("imu_gaps", static_cast<Count>(w.imu_gaps));
  seen.set("imu_spikes", static_cast<Count>(w.imu_spikes));
  seen.set("vo_gated", static_cast<Count>(w.vo_outliers));
  seen.set("vo_gate_bypassed", static_cast<Count>(w.vo_gate_bypassed));
  seen.set("vo_rejected", static_cast<Count>(w.vo_rejected));
  seen.set("map_changes", static_cast<Count>(w.map_changes));
  seen.set("scale_refits", static_cast<Count>(w.scale_refits));
  seen.set("scale_refit_fallbacks", static_cast<Count>(w.scale_refit_fallbacks));
  seen.set("realignments", static_cast<Count>(r.realignments));
  seen.set("filter_failures", static_cast<Count>(w.filter_failures));
  Json j = Json::object();
  j.set("injected", std::move(in));
  j.set("seen", std::move(seen));
  return j;
}

// One line: the non-zero counts of faults_json.
std::string faults_line(const std::string& name, const pipeline::SourceFaultCounts& c, const pipeline::VioRunResult& r,
                        const pipeline::VoFaultOptions& vo) {
  std::string injected, seen;
  auto add = [](std::string& s, size_t n, const char* what) {
    if (n == 0) return;
    s += (s.empty() ? "" : ", ") + std::to_string(n) + " " + what;
  };
  add(injected, c.frames_dropped, "frames dropped");
  add(injected, c.frames_burst_lost, "frames lost in bursts");
  add(injected, c.frames_reordered, "frames late");
  add(injected, c.frames_jittered, "frame stamps jittered");
  add(injected, c.images_corrupted, "images corrupted");
  add(injected, c.imu_removed, "IMU samples removed");
  add(injected, c.imu_spiked, "IMU spikes");
  add(injected, c.imu_jittered, "IMU stamps jittered");
  add(injected, c.imu_reordered, "IMU pairs swapped");
  add(injected, r.vo_faults.blacked_out, "VO poses withheld");
  add(injected, r.vo_faults.outliers, "VO outliers");
  add(injected, r.vo_faults.scaled, "VO poses scaled");
  if (!vo.p_i_c_error.isZero(0)) {
    char cm[32];
    std::snprintf(cm, sizeof cm, "%.2f", vo.p_i_c_error.norm() * 100);
    injected += (injected.empty() ? "" : ", ") + std::string("camera-in-IMU translation off by ") + cm + " cm";
  }
  const pipeline::VioWarnings& w = r.warnings;
  add(seen, r.vo.lost, "BIT-VO lost");
  add(seen, r.vo.bad_frames, "bad frames");
  add(seen, r.vo.bad_stamps, "bad stamps");
  add(seen, r.vo.maps > 1 ? static_cast<size_t>(r.vo.maps - 1) : 0, "re-initialisations");
  add(seen, w.frames_out_of_order, "late frames skipped");
  add(seen, w.imu_nonfinite, "IMU non-finite");
  add(seen, w.imu_out_of_order, "IMU out of order");
  add(seen, w.imu_gaps, "IMU gaps");
  add(seen, w.imu_spikes, "IMU spikes");
  add(seen, w.vo_outliers, "poses gated");
  add(seen, w.vo_gate_bypassed, "gate bypasses");
  add(seen, w.vo_rejected, "poses rejected");
  add(seen, w.map_changes, "map changes");
  add(seen, w.scale_refits, "scale refits");
  add(seen, w.scale_refit_fallbacks, "refits given up");
  add(seen, r.realignments, "realignments");
  add(seen, w.filter_failures, "filter failures");
  return name + " faults: injected " + (injected.empty() ? "nothing" : injected) + "; seen " + (seen.empty() ? "nothing" : seen);
}

Json fault_options_json(const pipeline::SourceFaultOptions& s, const pipeline::VoFaultOptions& v) {
  auto window = [](const pipeline::FaultWindow& w) {
    Json j = Json::object();
    j.set("start_s", w.start_s);
    j.set("duration_s", w.duration_s);
    j.set("period_s", w.period_s);
    return j;
  };
  Json j = Json::object();
  j.set("seed", static_cast<Count>(s.seed));
  j.set("drop_share", s.drop_share);
  j.set("burst_frames", s.burst_frames);
  j.set("burst_start_s", s.burst_start_s);
  j.set("burst_period_s", s.burst_period_s);
  j.set("frame_reorder_share", s.frame_reorder_share);
  j.set("frame_jitter_s", s.frame_jitter_s);
  j.set("imu_gap", window(s.imu_gap));
  j.set("imu_spike_share", s.imu_spike_share);
  j.set("imu_spike_acc_m_s2", s.imu_spike_acc_m_s2);
  j.set("imu_spike_gyro_rad_s", s.imu_spike_gyro_rad_s);
  j.set("imu_jitter_s", s.imu_jitter_s);
  j.set("imu_reorder_share", s.imu_reorder_share);
  j.set("corrupt_share", s.corrupt_share);
  j.set("corrupt_kind", pipeline::to_string(s.corrupt_kind));
  j.set("vo_blackout", window(v.blackout));
  j.set("vo_outlier_share", v.outlier_share);
  j.set("vo_outlier_m", v.outlier_m);
  j.set("vo_outlier_deg", v.outlier_deg);
  j.set("vo_scale_step_s", v.scale_step_s);
  j.set("vo_scale_step_factor", v.scale_step_factor);
  j.set("p_i_c_error_m", vec3_json(v.p_i_c_error));
  return j;
}

Json sequence_json(const std::string& name, const pipeline::VioRunResult& r, const pipeline::SourceFaultCounts& faults) {
  const double L = r.vo.path_length_m;
  Json j = Json::object();
  j.set("name", name);
  j.set("length_m", L);
  j.set("frames", static_cast<unsigned long long>(r.vo.frames));
  j.set("duration_s", r.sequence_s);
  Json vo = ate_json(r.vo.ate_sim3, L, r.jitter_bitvo_m);
  vo.set("align", "sim3");
  vo.set("tracked", static_cast<unsigned long long>(r.vo.tracked));
  vo.set("lost", static_cast<unsigned long long>(r.vo.lost));
  vo.set("maps", r.vo.maps);
  vo.set("first_pose_s", r.vo.first_pose_s);
  vo.set("gyro_frames", static_cast<unsigned long long>(r.vo.gyro_frames));  // 0 unless --gyro-aided
  vo.set("gyro_faults", static_cast<unsigned long long>(r.vo.gyro_faults));
  j.set("bitvo", std::move(vo));
  Json vio = ate_json(r.bitvio_se3, L, r.jitter_bitvio_m);
  vio.set("align", "se3");
  vio.set("sim3", ate_json(r.bitvio_sim3, L, r.jitter_bitvio_m));
  vio.set("filter_jitter", r.jitter_bitvio_filter_m);
  Json same = Json::object();  // over BIT-VO's posed frames only (jitter: that of the whole run)
  if (r.bitvio_se3_on_bitvo_frames) {
    same.set("rmse", r.bitvio_se3_on_bitvo_frames->ate_trans_m.rmse);
    same.set("median", r.bitvio_se3_on_bitvo_frames->ate_trans_m.median);
    same.set("poses", static_cast<unsigned long long>(r.bitvio_se3_on_bitvo_frames->pairs));
  }
  vio.set("on_bitvo_frames", std::move(same));
  vio.set("updates", static_cast<unsigned long long>(r.updates));
  vio.set("mean_nis", r.mean_nis);
  Json noise = Json::object();  // the filter's IMU noise model (--imu-noise, else the sequence's)
  noise.set("acc_noise_density", r.imu_noise.acc_noise_density);
  noise.set("gyro_noise_density", r.imu_noise.gyro_noise_density);
  noise.set("acc_random_walk", r.imu_noise.acc_random_walk);
  noise.set("gyro_random_walk", r.imu_noise.gyro_random_walk);
  vio.set("imu_noise", noise);
  if (r.relative_nees.poses > 0) {
    Json n = Json::object();
    n.set("poses", static_cast<unsigned long long>(r.relative_nees.poses));
    n.set("direction", r.relative_nees.direction);
    n.set("rotation", r.relative_nees.rotation);
    vio.set("relative_nees", std::move(n));
  }
  vio.set("init", pipeline::to_string(r.init));
  vio.set("filter_start_s", r.filter_start_s);
  vio.set("still_window_s", r.still_window_s);
  vio.set("fusion_start_s", r.fusion_start_s);
  vio.set("lambda_initial", r.lambda_initial);
  vio.set("lambda_final", r.lambda_final);
  vio.set("p_i_c_calibration", vec3_json(r.p_i_c_calibration));  // m, camera in IMU, as given to the filter
  vio.set("p_i_c_final", vec3_json(r.p_i_c_final));
  vio.set("p_i_c_sigma_final", vec3_json(r.p_i_c_sigma_final));
  if (r.align_status) vio.set("alignment", fusion::to_string(*r.align_status));
  vio.set("realignments", static_cast<unsigned long long>(r.realignments));
  vio.set("align_disagreements", static_cast<unsigned long long>(r.align_disagreements));
  vio.set("alignments_refuted", static_cast<unsigned long long>(r.alignments_refuted));
  j.set("bitvio", std::move(vio));
  Json imu = ate_json(r.imu_only_se3, L, eval::jitter_m(r.imu_only));
  imu.set("align", "se3");
  j.set("imu_only", std::move(imu));
  j.set("groundtruth_jitter", r.jitter_groundtruth_m);
  j.set("warnings", warnings_json(r.warnings));
  j.set("faults", faults_json(faults, r));
  Json t = Json::object();
  t.set("median_frontend_us", r.vo.median_frontend_us);
  t.set("median_bitvo_us", r.vo.median_host_us);
  t.set("median_filter_us", r.median_filter_us);
  t.set("pipeline_s", r.pipeline_s);
  t.set("pipeline_fps", r.pipeline_s > 0 ? static_cast<double>(r.vo.frames) / r.pipeline_s : 0.0);
  t.set("realtime_factor", r.pipeline_s > 0 ? r.sequence_s / r.pipeline_s : 0.0);
  t.set("source_s", r.vo.source_s);
  t.set("pipelined", r.vo.pipelined);
  t.set("wall_s", r.wall_s);
  t.set("wall_fps", r.wall_s > 0 ? static_cast<double>(r.vo.frames) / r.wall_s : 0.0);
  t.set("wall_realtime_factor", r.wall_s > 0 ? r.sequence_s / r.wall_s : 0.0);
  j.set("timing", std::move(t));
  return j;
}

// Into dir, which open_frames_csv made.
void write_outputs(const fs::path& dir, const std::string& name, const pipeline::VioRunResult& r, bool plots) {
  eval::write_tum((dir / "bitvo.tum").string(), r.vo.estimate);
  eval::write_tum((dir / "bitvio.tum").string(), r.bitvio);
  eval::write_tum((dir / "imu_only.tum").string(), r.imu_only);
  if (!r.vo.groundtruth.empty()) eval::write_tum((dir / "groundtruth.tum").string(), r.vo.groundtruth);
  if (plots) write_plots(dir, r, name);
}

std::ofstream open_frames_csv(const fs::path& dir) {
  make_dir(dir);
  std::ofstream f(dir / "frames.csv");
  if (!f) throw std::runtime_error((dir / "frames.csv").string() + ": cannot write");
  f << "t_ns,vo_status,map_id,inliers,vio_valid,fusing,updated,update_status,update_pose_t_ns,nis,lambda,x,y,z,filter_x,filter_y,filter_z,frontend_us,bitvo_us,filter_us,vo_fault\n";
  f << std::setprecision(9);
  return f;
}

// One row per frame (docs/results.md).
void write_frame_row(std::ofstream& f, const pipeline::VioFrame& v) {
  const bitvo::FrameStats& s = v.vo.stats;
  const Eigen::Vector3d &p = v.T_w_c.p_w_b, &pf = v.T_w_c_filter.p_w_b;
  f << s.t_ns << ',' << bitvo::to_string(s.status) << ',' << s.map_id << ',' << s.inliers << ',' << (v.valid ? 1 : 0) << ','
    << (v.fusing ? 1 : 0) << ',' << (v.updated ? 1 : 0) << ',' << (v.update ? fusion::to_string(*v.update) : "")
    << ',' << (v.update ? std::to_string(v.update_pose_t_ns) : "") << ',' << v.nis << ',' << v.lambda << ',' << p.x() << ',' << p.y() << ',' << p.z() << ','
    << pf.x() << ',' << pf.y() << ',' << pf.z() << ',' << v.vo.frontend_us << ',' << s.time_us << ','
    << v.filter_us << ',' << (v.vo_fault == pipeline::VoFault::None ? "" : pipeline::to_string(v.vo_fault)) << '\n';
}

// What the closing table needs is the statistics: a sequence's trajectories
// and series are freed once its files and report are written, so a run of
// several sequences holds those of one at a time.
void keep_statistics(pipeline::VioRunResult* r) {
  for (eval::Trajectory* t : {&r->vo.estimate, &r->vo.groundtruth, &r->bitvio, &r->imu_only}) eval::Trajectory().swap(*t);
  for (std::optional<eval::EvalResult>* e : {&r->vo.ate_sim3, &r->bitvio_se3, &r->bitvio_sim3, &r->imu_only_se3,
                                             &r->bitvio_se3_on_bitvo_frames})
    if (*e) pipeline::drop_series(&**e);
}

std::string cell(const std::optional<eval::EvalResult>& e, bool median) {
  if (!e) return "     -";
  char b[32];
  std::snprintf(b, sizeof b, "%6.4f", median ? e->ate_trans_m.median : e->ate_trans_m.rmse);
  return b;
}

// The ':'-separated numbers of a fault option (between min_n and max_n of them).
std::vector<double> numbers(const std::string& opt, const std::string& v, size_t min_n, size_t max_n, const char* form) {
  std::vector<double> out;
  size_t pos = 0;
  for (;;) {
    const size_t end = v.find(':', pos);
    const std::string item = v.substr(pos, end == std::string::npos ? std::string::npos : end - pos);
    size_t used = 0;
    double x = 0;
    try {
      x = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (item.empty() || used != item.size() || !std::isfinite(x))
      throw std::invalid_argument(opt + ": expected " + form + ", got '" + v + "'");
    out.push_back(x);
    if (end == std::string::npos) break;
    pos = end + 1;
  }
  if (out.size() < min_n || out.size() > max_n) throw std::invalid_argument(opt + ": expected " + form + ", got '" + v + "'");
  return out;
}

pipeline::FaultWindow window_of(const std::string& opt, const std::string& v) {
  const std::vector<double> n = numbers(opt, v, 2, 3, "T:DUR[:PERIOD] (seconds)");
  pipeline::FaultWindow w;
  w.start_s = n[0];
  w.duration_s = n[1];
  w.period_s = n.size() > 2 ? n[2] : 0.0;
  return w;
}

// Sets one option's fields on a default struct first, so that validate()'s
// complaint is about this option, and names it.
template <class Options, class Set>
void apply(const char* opt, Options* target, const Set& set) {
  Options trial;
  set(trial);
  try {
    trial.validate();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string(opt) + ": " + e.what());
  }
  set(*target);
}

}  // namespace

void make_faults(const FaultArgs& a, pipeline::SourceFaultOptions* so, pipeline::VoFaultOptions* vo) {
  using SO = pipeline::SourceFaultOptions;
  using VO = pipeline::VoFaultOptions;
  *so = SO{};
  *vo = VO{};
  so->seed = vo->seed = a.seed;
  apply("--drop-frames", so, [&](SO& o) { o.drop_share = a.drop_frames; });
  if (!a.frame_burst.empty()) {
    const std::vector<double> n = numbers("--frame-burst", a.frame_burst, 2, 3, "T:N[:PERIOD] (seconds, frames, seconds)");
    if (n[1] != std::floor(n[1]) || n[1] < 1 || n[1] > 1e9)
      throw std::invalid_argument("--frame-burst: N = " + std::to_string(n[1]) + " must be a whole number of frames >= 1");
    apply("--frame-burst", so, [&](SO& o) {
      o.burst_start_s = n[0];
      o.burst_frames = static_cast<int>(n[1]);
      o.burst_period_s = n.size() > 2 ? n[2] : 0.0;
    });
  }
  apply("--frame-reorder", so, [&](SO& o) { o.frame_reorder_share = a.frame_reorder; });
  apply("--frame-jitter-us", so, [&](SO& o) { o.frame_jitter_s = a.frame_jitter_us / 1e6; });
  if (!a.imu_gap.empty()) {
    const pipeline::FaultWindow w = window_of("--imu-gap", a.imu_gap);
    apply("--imu-gap", so, [&](SO& o) { o.imu_gap = w; });
  }
  apply("--imu-spikes", so, [&](SO& o) { o.imu_spike_share = a.imu_spikes; });
  if (!a.imu_spike_size.empty()) {
    const std::vector<double> n = numbers("--imu-spike-size", a.imu_spike_size, 2, 2, "ACC:GYRO (m/s^2, rad/s)");
    apply("--imu-spike-size", so, [&](SO& o) {
      o.imu_spike_acc_m_s2 = n[0];
      o.imu_spike_gyro_rad_s = n[1];
    });
  }
  apply("--imu-jitter-us", so, [&](SO& o) { o.imu_jitter_s = a.imu_jitter_us / 1e6; });
  apply("--imu-reorder", so, [&](SO& o) { o.imu_reorder_share = a.imu_reorder; });
  if (!a.corrupt_images.empty()) {
    const size_t colon = a.corrupt_images.find(':');
    const std::vector<double> n = numbers("--corrupt-images", a.corrupt_images.substr(0, colon), 1, 1, "SHARE[:block|noise|black]");
    pipeline::ImageCorruption kind = pipeline::ImageCorruption::Block;
    if (colon != std::string::npos) {
      try {
        kind = pipeline::parse_image_corruption(a.corrupt_images.substr(colon + 1));
      } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(std::string("--corrupt-images: ") + e.what());
      }
    }
    apply("--corrupt-images", so, [&](SO& o) {
      o.corrupt_share = n[0];
      o.corrupt_kind = kind;
    });
  }
  if (!a.vo_blackout.empty()) {
    const pipeline::FaultWindow w = window_of("--vo-blackout", a.vo_blackout);
    apply("--vo-blackout", vo, [&](VO& o) { o.blackout = w; });
  }
  apply("--vo-outliers", vo, [&](VO& o) { o.outlier_share = a.vo_outliers; });
  if (!a.vo_outlier_size.empty()) {
    const std::vector<double> n = numbers("--vo-outlier-size", a.vo_outlier_size, 2, 2, "M:DEG (metres, degrees)");
    apply("--vo-outlier-size", vo, [&](VO& o) {
      o.outlier_m = n[0];
      o.outlier_deg = n[1];
    });
  }
  if (!a.vo_scale_step.empty()) {
    const std::vector<double> n = numbers("--vo-scale-step", a.vo_scale_step, 2, 2, "T:FACTOR (seconds, factor)");
    apply("--vo-scale-step", vo, [&](VO& o) {
      o.scale_step_s = n[0];
      o.scale_step_factor = n[1];
    });
  }
  if (!a.p_i_c_error.empty()) {
    const std::vector<double> n = numbers("--p-i-c-error", a.p_i_c_error, 3, 3, "X:Y:Z (metres, IMU frame)");
    apply("--p-i-c-error", vo, [&](VO& o) { o.p_i_c_error = Eigen::Vector3d(n[0], n[1], n[2]); });
  }
  so->validate();
  vo->validate();
}

void add_run_options(CLI::App* c, RunArgs& a) {
  c->add_option("DATASET", a.datasets,
                "EuRoC folders or simulator trajectories (A..H, circle, file:PATH, ...); none: the suite A..H");
  c->add_option("--out", a.out, "write DIR/<sequence>/{bitvo,bitvio,imu_only,groundtruth}.tum, plots and DIR/report.json")
      ->type_name("DIR");
  c->add_option("--mode", a.mode, "fusion of BIT-VO's poses: relative | absolute (default relative)");
  c->add_option("--relative-interval", a.relative_interval,
                "s between the two poses of a relative measurement (default " + std::to_string(a.relative_interval) + ")");
  c->add_option("--vo-latency", a.vo_latency,
                "s from a frame until its BIT-VO pose reaches the filter, which applies it at the frame's time "
                "from its buffer (relative mode, below 0.5; default 0)");
  c->add_option("--vo-cov-scale", a.vo_covariance_scale,
                "variance factor on an unaided BIT-VO pose's covariance before fusion (default " + std::to_string(a.vo_covariance_scale) + ")");
  c->add_option("--gyro-vo-cov-scale", a.gyro_vo_covariance_scale,
                "the same for a gyro-aided pose, --gyro-aided (default " + std::to_string(a.gyro_vo_covariance_scale) + ")");
  c->add_option("--imu-noise", a.imu_noise,
                "IMU noise the filter assumes, in place of the sequence's: densities of the accelerometer "
                "[m/s^2/sqrt(Hz)] and gyro [rad/s/sqrt(Hz)], then their bias random walks [m/s^3/sqrt(Hz), "
                "rad/s^2/sqrt(Hz)] (default: the simulator's own; for a recording, its imu0/sensor.yaml's or the "
                "ADIS16448 datasheet's, the densities raised to the vibration the samples show)")
      ->type_name("ACC_N:GYRO_N:ACC_RW:GYRO_RW");
  c->add_option("--scale-rw", a.scale_random_walk,
                "relative random walk of the VO scale [1/sqrt(s)] (default " + std::to_string(a.scale_random_walk) + ")");
  c->add_option("--scale-window", a.scale_window,
                "s of BIT-VO poses (of each map) that fix the scale before fusion (default " + std::to_string(a.scale_window) + ")");
  c->add_option("--scale-refit", a.scale_refit,
                "consecutive off-scale gated poses of one map after which the scale is fitted again; "
                "0: never (default " +
                    std::to_string(a.scale_refit) + ")");
  c->add_option("--smoothing", a.output_smoothing,
                "s: the published pose takes each update's correction over this time constant; 0: the filter's pose "
                "(default " + std::to_string(a.output_smoothing) + ")");
  c->add_option("--scale-refit-ratio", a.scale_refit_ratio,
                "a gated pose whose length over the scale is this many times longer or shorter than the filter's "
                "own path is off-scale (default " + std::to_string(a.scale_refit_ratio) + ")");
  c->add_option("--scale-refit-timeout", a.scale_refit_timeout,
                "s of BIT-VO poses a scale refit may take before fusion resumes with the previous, widened scale "
                "(default " + std::to_string(a.scale_refit_timeout) + ")");
  c->add_option("--align-windows", a.align_windows,
                "moving start: successive disjoint visual-inertial alignment windows that must agree on the scale "
                "before the filter starts (default " + std::to_string(a.align_windows) + ")");
  c->add_option("--align-refute", a.align_refute,
                "a scale refit triggered before this many poses are fused after a visual-inertial alignment realigns "
                "instead; 0: never (default " + std::to_string(a.align_refute) + ")");
  c->add_option("--relative-scale-sigma", a.relative_scale_sigma,
                "relative sigma of BIT-VO's scale error along each relative translation; 0: none (default " +
                    std::to_string(a.relative_scale_sigma) + ")");
  c->add_option("--ambiguity-sigma", a.ambiguity_sigma,
                "rad: sigma of BIT-VO's rotation about the camera's x and y that trades against sideways translation "
                "at the scene depth, per relative pose; 0: none (default " + std::to_string(a.ambiguity_sigma) + ")");
  c->add_flag("--estimate-p-i-c", a.estimate_p_i_c,
              "estimate the camera-in-IMU translation in the filter, from the calibration as prior (default: held)");
  c->add_option("--extrinsic-sigma", a.extrinsic_sigma,
                "m: sigma of the camera-in-IMU translation's prior per axis, with --estimate-p-i-c (default " +
                    std::to_string(a.extrinsic_sigma) + ")");
  c->add_option("--still-max-window", a.still_max_window,
                "s: a still start averages the IMU until the motion begins, at most this long; 0.3: a fixed "
                "0.3 s window (default " + std::to_string(a.still_max_window) + ")");
  c->add_option("--noise", a.noise, "emulator noise: off | device (default off)");
  c->add_flag("--no-progress", a.no_progress, "no progress bar");
  c->add_option("--bitvo", a.bitvo, kBitvoOptionHelp)->type_name("KEY=VALUE");
  c->add_flag("--gyro-aided", a.gyro_aided, std::string(kGyroAidedHelp) + "; the filter's gyro bias is subtracted");
  c->add_flag("--unconditioned-gyro-poses", a.unconditioned_gyro_poses,
              "with --gyro-aided: fuse BIT-VO's covariance as the points give it, its translation not conditioned "
              "on the gyro's rotation (default: conditioned)");
  c->add_flag("--one-thread", a.one_thread, kOneThreadHelp);
  c->add_flag("--no-plots", a.no_plots, "no PNG plots (no gnuplot needed)");
  c->add_flag("--json", a.json, "print the report as JSON");
  add_sim_options(c, a.sim);
  // Fault injection (docs/reliability.md, docs/cli.md): all off by default.
  FaultArgs& f = a.faults;
  const char* g = "Fault injection";
  c->add_option("--drop-frames", f.drop_frames, "share of frames dropped at random, in [0, 1) (default 0)")->group(g);
  c->add_option("--frame-burst", f.frame_burst, "N frames lost from T s (from the first frame), every PERIOD s (default once)")
      ->type_name("T:N[:PERIOD]")
      ->group(g);
  c->add_option("--frame-reorder", f.frame_reorder, "share of frames delivered after their successor (default 0)")->group(g);
  c->add_option("--frame-jitter-us", f.frame_jitter_us, "Gaussian jitter on frame stamps, sigma [us] (default 0)")->group(g);
  c->add_option("--imu-gap", f.imu_gap, "IMU samples removed for DUR s from T s, every PERIOD s (default once)")
      ->type_name("T:DUR[:PERIOD]")
      ->group(g);
  c->add_option("--imu-spikes", f.imu_spikes, "share of IMU samples given a spike (default 0)")->group(g);
  c->add_option("--imu-spike-size", f.imu_spike_size, "spike added to accelerometer [m/s^2] and gyro [rad/s] (default 100:10)")
      ->type_name("ACC:GYRO")
      ->group(g);
  c->add_option("--imu-jitter-us", f.imu_jitter_us, "Gaussian jitter on IMU stamps, sigma [us] (default 0)")->group(g);
  c->add_option("--imu-reorder", f.imu_reorder, "share of IMU samples swapped with their predecessor (default 0)")->group(g);
  c->add_option("--vo-blackout", f.vo_blackout, "BIT-VO's poses withheld from the filter for DUR s from T s, every PERIOD s")
      ->type_name("T:DUR[:PERIOD]")
      ->group(g);
  c->add_option("--vo-outliers", f.vo_outliers, "share of BIT-VO poses replaced by perturbed ones (default 0)")->group(g);
  c->add_option("--vo-outlier-size", f.vo_outlier_size, "outlier perturbation [m] and [deg] (default 0.5:20)")
      ->type_name("M:DEG")
      ->group(g);
  c->add_option("--vo-scale-step", f.vo_scale_step,
                "BIT-VO's positions scaled by FACTOR from T s on, within that map (a scale collapse)")
      ->type_name("T:FACTOR")
      ->group(g);
  c->add_option("--p-i-c-error", f.p_i_c_error,
                "m, IMU frame: added to the camera-in-IMU translation the filter is given (a miscalibration)")
      ->type_name("X:Y:Z")
      ->group(g);
  c->add_option("--corrupt-images", f.corrupt_images, "share of images corrupted, and how (default block)")
      ->type_name("SHARE[:block|noise|black]")
      ->group(g);
  c->add_option("--fault-seed", f.seed, "seed of the injected faults (default 1)")->group(g);
}

int cmd_run(const RunArgs& a) {
  if (wants_bitvo_list(a.bitvo)) {
    std::printf("%s", bitvo::describe_options(pipeline_defaults().vo.odometry).c_str());
    return 0;
  }
  pipeline::VioRunOptions o;
  apply_bitvo_options(a.bitvo, &o.vo.odometry);
  o.mode = pipeline::parse_vio_mode(a.mode);
  o.relative_interval_s = a.relative_interval;
  o.vo_latency_s = a.vo_latency;
  o.vo.noise = a.noise;
  o.vo.gyro_aided = a.gyro_aided;
  o.vo.stages.pipelined = !a.one_thread;
  o.condition_gyro_poses = !a.unconditioned_gyro_poses;
  o.vo_covariance_scale = a.vo_covariance_scale;
  o.gyro_vo_covariance_scale = a.gyro_vo_covariance_scale;
  o.relative_scale_sigma = a.relative_scale_sigma;
  o.ambiguity_sigma_rad = a.ambiguity_sigma;
  o.ekf.scale_random_walk = a.scale_random_walk;
  o.scale_window_s = a.scale_window;
  o.scale_refit_outliers = a.scale_refit;
  o.scale_refit_timeout_s = a.scale_refit_timeout;
  o.scale_refit_ratio = a.scale_refit_ratio;
  o.output_smoothing_s = a.output_smoothing;
  o.still_max_window_s = a.still_max_window;
  o.align_windows = a.align_windows;
  o.align_refute_poses = a.align_refute;
  o.ekf.estimate_p_i_c = a.estimate_p_i_c;
  o.extrinsic_translation_sigma = a.extrinsic_sigma;
  if (!a.imu_noise.empty()) {
    const std::vector<double> n = numbers("--imu-noise", a.imu_noise, 4, 4, "ACC_N:GYRO_N:ACC_RW:GYRO_RW");
    fusion::ImuNoiseParams p;
    p.acc_noise_density = n[0];
    p.gyro_noise_density = n[1];
    p.acc_random_walk = n[2];
    p.gyro_random_walk = n[3];
    try {
      p.validate();
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument("--imu-noise '" + a.imu_noise + "': " + e.what());
    }
    o.imu_noise = p;
  }
  o.keep_series = !a.out.empty() && !a.no_plots;  // only the plots draw them
  pipeline::SourceFaultOptions source_faults;
  make_faults(a.faults, &source_faults, &o.vo_faults);
  const bool faulty = source_faults.any() || o.vo_faults.any();
  o.validate();  // bad options fail before any sequence is rendered
  std::vector<std::string> names = a.datasets;
  if (names.empty() && !a.sim.real_imu.empty()) names.push_back("");  // the real-IMU sequence alone
  if (names.empty())
    for (const sim::SuiteEntry& e : sim::suite()) names.push_back(e.name);

  Json seqs = Json::array();
  std::vector<std::pair<std::string, pipeline::VioRunResult>> done;
  std::vector<std::string> fault_lines;
  for (const std::string& d : names) {
    std::unique_ptr<sim::Sequence> seq;
    std::string label;
    std::unique_ptr<pipeline::FrameSource> opened = open_source(d, a.sim, seq, &label);
    std::error_code ec;
    if (!opened->imu() && fs::is_directory(d, ec))  // name the file, not only the folder
      throw std::runtime_error((euroc_mav0(d) / "imu0" / "data.csv").string() +
                               ": no such file: the sequence has no IMU (BIT-VIO needs one; bitvio vo runs BIT-VO alone)");
    // Always through the decorator (with every fault off it delivers the
    // source unchanged), so the report counts the frames and samples read.
    auto src = std::make_unique<pipeline::FaultySource>(*opened, source_faults);
    const std::string name = src->name();
    tools_common::Progress progress("bitvio run " + name, src->size());
    size_t n = 0;
    std::ofstream frames;
    if (!a.out.empty()) frames = open_frames_csv(fs::path(a.out) / name);
    pipeline::VioRunResult r = pipeline::run_vio(*src, o, [&](const pipeline::VioFrame& f) {
      if (frames.is_open()) write_frame_row(frames, f);
      if (!a.no_progress) progress.update(++n);
    });
    if (!a.no_progress) progress.finish();
    if (!a.out.empty()) write_outputs(fs::path(a.out) / name, name, r, !a.no_plots);
    const pipeline::SourceFaultCounts counts = src->counts();
    Json sj = sequence_json(name, r, counts);
    if (seq && !seq->imu().empty()) {  // simulated: what the filter had to find
      Json b = Json::object();
      b.set("acc", vec3_json(seq->imu().front().bias_acc));    // m/s^2, IMU frame
      b.set("gyro", vec3_json(seq->imu().front().bias_gyro));  // rad/s
      sj.set("imu_true_initial_bias", std::move(b));
    }
    seqs.push(std::move(sj));
    if (faulty) fault_lines.push_back(faults_line(name, counts, r, o.vo_faults));
    keep_statistics(&r);
    done.emplace_back(name, std::move(r));
  }
  Json report = Json::object();
  report.set("mode", a.mode);
  report.set("noise", a.noise);
  report.set("relative_interval_s", o.relative_interval_s);
  report.set("vo_covariance_scale", o.vo_covariance_scale);
  report.set("vo_latency_s", o.vo_latency_s);
  report.set("bitvo_options", bitvo_options_json(a.bitvo));
  report.set("gyro_aided", a.gyro_aided);
  if (a.gyro_aided) {
    report.set("condition_gyro_poses", o.condition_gyro_poses);
    report.set("gyro_vo_covariance_scale", o.gyro_vo_covariance_scale);
  }
  report.set("fault_options", fault_options_json(source_faults, o.vo_faults));
  report.set("simulator", simulator_json(a.sim));
  report.set("sequences", std::move(seqs));
  const std::string text = report.dump();  // checks every number is finite
  if (!a.out.empty()) write_text((fs::path(a.out) / "report.json").string(), text + "\n");
  if (a.json) {
    std::printf("%s\n", text.c_str());
    return 0;
  }
  std::printf("BIT-VIO (%s fusion, emulator noise %s): ATE RMSE and median in metres, jitter in mm;\n"
              "'VO frm': BIT-VIO over only the frames where BIT-VO has a pose\n",
              a.mode.c_str(), a.noise.c_str());
  std::printf("%-10s %8s | %-15s | %-15s %7s | %7s | %7s | %-15s | %8s\n", "sequence", "length", "BIT-VO Sim(3)",
              "BIT-VIO SE(3)", "% path", "Sim(3)", "VO frm", "jitter VO / VIO", "IMU-only");
  std::printf("%-10s %8s | %7s %7s | %7s %7s %7s | %7s | %7s | %7s %7s | %8s\n", "", "m", "rmse", "median", "rmse", "median",
              "", "rmse", "rmse", "", "", "rmse");
  for (const auto& [name, r] : done) {
    const double L = r.vo.path_length_m;
    char share[16] = "      -";
    if (r.bitvio_se3 && L > 0) std::snprintf(share, sizeof share, "%6.2f%%", 100.0 * r.bitvio_se3->ate_trans_m.rmse / L);
    std::printf("%-10s %8.3f | %7s %7s | %7s %7s %7s | %7s | %7s | %7.2f %7.2f | %8s", name.c_str(), L,
                cell(r.vo.ate_sim3, false).c_str(), cell(r.vo.ate_sim3, true).c_str(), cell(r.bitvio_se3, false).c_str(),
                cell(r.bitvio_se3, true).c_str(), share, cell(r.bitvio_sim3, false).c_str(),
                cell(r.bitvio_se3_on_bitvo_frames, false).c_str(), 1e3 * r.jitter_bitvo_m, 1e3 * r.jitter_bitvio_m,
                cell(r.imu_only_se3, false).c_str());
    if (r.warnings.total()) std::printf("  (%zu warnings)", r.warnings.total());
    if (r.init == pipeline::VioInit::None) std::printf("  (filter never started)");
    std::printf("\n");
  }
  for (const std::string& l : fault_lines) std::printf("%s\n", l.c_str());
  if (!a.out.empty()) std::printf("report: %s\n", (fs::path(a.out) / "report.json").string().c_str());
  return 0;
}

}  // namespace bitvio_cli
