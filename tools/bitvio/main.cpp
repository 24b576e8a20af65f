// bitvio: the BIT-VIO command: `bitvio eval GT EST`, trajectory evaluation
// as evo does it (docs/evaluation.md); `bitvio simulate`, a rendered sequence
// written as an EuRoC folder (docs/simulator.md); `bitvio vo`, BIT-VO alone
// (docs/bitvo.md); and `bitvio run`, the whole BIT-VIO pipeline (run.cpp,
// docs/results.md).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <memory>
#include <string>

#include "eval/metrics.hpp"
#include "eval/trajectory.hpp"
#include "json.hpp"
#include "common/progress.hpp"
#include "pipeline/vo_run.hpp"
#include "sim/euroc_writer.hpp"
#include "common.hpp"
#include "run.hpp"
#include "sim_args.hpp"

namespace {

constexpr int kExitError = 2;
using bitvio_cli::open_source;
using bitvio_cli::stats_json;
using bitvio_cli::write_text;
using fpsp_cli::Json;

void print_stats(const char* what, const char* unit, const eval::ErrorStats& s) {
  std::printf("  %-26s rmse %10.6f  mean %10.6f  median %10.6f  std %10.6f  min %10.6f  max %10.6f  (%zu) [%s]\n", what,
              s.rmse, s.mean, s.median, s.std, s.min, s.max, s.n, unit);
}

// Plots with gnuplot (Debian's gnuplot-nox): the trajectories against ground
// truth from the top (x-y) and the side (x-z), and the ATE over time. The data
// and the script stay in DIR beside the PNGs, so the figures can be redrawn.
void write_plots(const std::string& dir, const eval::EvalResult& r) {
  namespace fs = std::filesystem;
  bitvio_cli::make_dir(dir);
  const fs::path d(dir);
  {
    std::ofstream data(d / "aligned.dat");
    if (!data) throw std::runtime_error((d / "aligned.dat").string() + ": cannot write");
    data << "# t_s gt_x gt_y gt_z est_x est_y est_z ate_m\n";
    for (size_t i = 0; i < r.pairs; ++i) {
      const auto& g = r.gt_associated[i].p_w_b;
      const auto& e = r.est_aligned[i].p_w_b;
      data << r.t_s[i] - r.t_s[0] << ' ' << g.x() << ' ' << g.y() << ' ' << g.z() << ' ' << e.x() << ' ' << e.y() << ' '
           << e.z() << ' ' << r.ate_trans_series[i] << '\n';
    }
  }
  {
    std::ofstream gp(d / "plots.gp");
    gp << "set terminal png size 900,700\nset grid\nset key top left\n"
          "set output 'trajectory_top.png'\nset title 'Top view (x-y), estimate aligned'\n"
          "set xlabel 'x [m]'\nset ylabel 'y [m]'\nset size ratio -1\n"
          "plot 'aligned.dat' u 2:3 w l lw 2 t 'ground truth', '' u 5:6 w l lw 1 t 'estimate'\n"
          "set output 'trajectory_side.png'\nset title 'Side view (x-z), estimate aligned'\n"
          "set ylabel 'z [m]'\n"
          "plot 'aligned.dat' u 2:4 w l lw 2 t 'ground truth', '' u 5:7 w l lw 1 t 'estimate'\n"
          "set size noratio\nset output 'ate_over_time.png'\nset title 'Absolute translation error'\n"
          "set xlabel 't [s]'\nset ylabel 'ATE [m]'\n"
          "plot 'aligned.dat' u 1:8 w l t 'ATE'\n";
  }
  bitvio_cli::run_gnuplot(d, false);
}

struct EvalArgs {
  std::string gt, est, align = "se3", format_gt = "auto", format_est = "auto";
  double t_max_diff = 0.01, t_offset = 0.0;
  int delta = 1;
  bool lenient = false, keep_duplicates = false, json = false;
  std::string plot;  // folder for PNG plots (empty: none)
};

int cmd_eval(const EvalArgs& a) {
  eval::ReadOptions rg, re;
  rg.format = eval::parse_format(a.format_gt);
  re.format = eval::parse_format(a.format_est);
  rg.lenient = re.lenient = a.lenient;
  rg.keep_duplicate_stamps = re.keep_duplicate_stamps = a.keep_duplicates;
  eval::EvalOptions o;
  o.align = eval::parse_alignment(a.align);
  o.t_max_diff_s = a.t_max_diff;
  o.t_offset_s = a.t_offset;
  o.rpe_delta = a.delta;
  const eval::ReadResult gt = eval::read_trajectory(a.gt, rg);
  const eval::ReadResult est = eval::read_trajectory(a.est, re);
  for (const auto* r : {&gt, &est})
    for (const auto& s : r->skipped) std::fprintf(stderr, "bitvio: skipped %s\n", s.c_str());
  const eval::EvalResult r = eval::evaluate(gt.poses, est.poses, o);

  Json j = Json::object();
  j.set("ground_truth", a.gt);
  j.set("estimate", a.est);
  Json formats = Json::array();
  formats.push(eval::format_name(gt.format));
  formats.push(eval::format_name(est.format));
  j.set("formats", std::move(formats));
  j.set("align", eval::alignment_name(o.align));
  j.set("t_max_diff_s", o.t_max_diff_s);
  j.set("t_offset_s", o.t_offset_s);
  j.set("pairs", static_cast<unsigned long long>(r.pairs));
  j.set("skipped_rows", static_cast<unsigned long long>(gt.skipped.size() + est.skipped.size()));
  j.set("scale", r.alignment.s);
  j.set("ate", stats_json(r.ate_trans_m));
  j.set("ate_rot_deg", stats_json(r.ate_rot_deg));
  Json rpe = Json::object();
  rpe.set("delta", o.rpe_delta);
  rpe.set("trans_m", stats_json(r.rpe_trans_m));
  rpe.set("rot_deg", stats_json(r.rpe_rot_deg));
  j.set("rpe", std::move(rpe));
  if (!a.plot.empty()) {
    write_plots(a.plot, r);
    j.set("plots", a.plot);
  }
  const std::string text = j.dump();  // checks that every number is finite
  if (a.json) {
    std::printf("%s\n", text.c_str());
    return 0;
  }
  std::printf("%s (%s) vs %s (%s): %zu pairs within %.4g s, %s alignment, scale %.6f\n", a.gt.c_str(),
              eval::format_name(gt.format), a.est.c_str(), eval::format_name(est.format), r.pairs, o.t_max_diff_s,
              eval::alignment_name(o.align), r.alignment.s);
  print_stats("ATE translation", "m", r.ate_trans_m);
  print_stats("ATE rotation", "deg", r.ate_rot_deg);
  const std::string rpe_t = "RPE translation (delta " + std::to_string(o.rpe_delta) + ")";
  const std::string rpe_r = "RPE rotation (delta " + std::to_string(o.rpe_delta) + ")";
  print_stats(rpe_t.c_str(), "m", r.rpe_trans_m);
  print_stats(rpe_r.c_str(), "deg", r.rpe_rot_deg);
  return 0;
}

int cmd_simulate(const bitvio_cli::SimArgs& a, const std::string& out) {
  sim::Sequence seq = bitvio_cli::make_sequence(a);
  const sim::SimulateResult r = sim::write_euroc(seq, out);
  const std::string what = a.real_imu.empty() ? a.trajectory : "real IMU of " + a.real_imu;
  std::printf("simulated %s for %.4g s: %zu frames at %g FPS, %zu IMU samples at %g Hz, path %.3f m -> %s/mav0\n",
              what.c_str(), seq.options().duration_s, r.frames, seq.options().fps, r.imu_samples,
              seq.options().imu.rate_hz, r.path_length_m, out.c_str());
  return 0;
}

struct VoArgs {
  std::string dataset, out, noise = "off";
  int fast_threshold = kernels::FrontEndOptions{}.fast_threshold, max_corners = kernels::FrontEndOptions{}.max_corners;
  bool no_progress = false, json = false;
  bool gyro_aided = false;         // --gyro-aided
  bool one_thread = false;         // --one-thread
  std::vector<std::string> bitvo;  // --bitvo KEY=VALUE
};

// Per-frame statistics, one CSV row per frame (docs/bitvo.md).
void write_frame_row(std::ofstream& f, const pipeline::VoFrame& v) {
  const bitvo::FrameStats& s = v.stats;
  f << s.t_ns << "," << bitvo::to_string(s.status) << "," << s.map_id << "," << s.corners << "," << s.keypoints << ","
    << s.map_matches << "," << s.inliers << "," << s.track_matches << "," << s.tracks << "," << s.new_points << ","
    << s.rejected_points << "," << s.map_points << ","
    << s.keyframes << "," << (s.keyframe ? 1 : 0) << "," << s.rms_px << "," << s.time_us << "," << v.frontend_us << ","
    << v.device_time_us << "," << (s.status == bitvo::TrackingStatus::Initializing ? bitvo::to_string(s.init_status) : "")
    << "\n";
}

int cmd_vo(const VoArgs& a, const bitvio_cli::SimArgs& sim) {
  namespace fs = std::filesystem;
  if (bitvio_cli::wants_bitvo_list(a.bitvo)) {
    std::printf("%s", bitvo::describe_options(bitvo::OdometryOptions{}).c_str());
    return 0;
  }
  pipeline::VoRunOptions o;
  bitvio_cli::apply_bitvo_options(a.bitvo, &o.odometry);  // bad options fail before the sequence is rendered
  std::unique_ptr<sim::Sequence> seq;
  std::string label;
  std::unique_ptr<pipeline::FrameSource> src = open_source(a.dataset, sim, seq, &label);
  o.noise = a.noise;
  o.front_end.fast_threshold = a.fast_threshold;
  o.front_end.max_corners = a.max_corners;
  o.gyro_aided = a.gyro_aided;
  o.stages.pipelined = !a.one_thread;
  if (o.gyro_aided && !src->imu())
    throw std::invalid_argument(label + ": --gyro-aided needs an IMU, and the sequence has none (EuRoC: mav0/imu0)");
  std::ofstream frames, est;
  if (!a.out.empty()) {
    bitvio_cli::make_dir(a.out);
    frames.open(fs::path(a.out) / "frames.csv");
    est.open(fs::path(a.out) / "bitvo.tum");
    if (!frames || !est) throw std::runtime_error(a.out + ": cannot write frames.csv / bitvo.tum");
    frames << "t_ns,status,map_id,corners,keypoints,map_matches,inliers,track_matches,tracks,new_points,rejected_points,map_points,keyframes,"
              "keyframe,rms_px,host_us,frontend_us,device_us,init_status\n";
    est << std::setprecision(9);
  }
  tools_common::Progress progress("bitvio", src->size());
  size_t done = 0;
  const pipeline::VoRunResult r = pipeline::run_vo(*src, o, [&](const pipeline::VoFrame& v) {
    if (frames.is_open()) {
      write_frame_row(frames, v);
      if (v.stats.pose_valid) {
        const auto& T = v.stats.T_v_c;
        est << static_cast<double>(v.stats.t_ns) * 1e-9 << " " << T.p.x() << " " << T.p.y() << " " << T.p.z() << " "
            << T.q.x() << " " << T.q.y() << " " << T.q.z() << " " << T.q.w() << "\n";
      }
    }
    if (!a.no_progress) progress.update(++done);
  });
  progress.finish();
  if (!a.out.empty() && !r.groundtruth.empty()) eval::write_tum((fs::path(a.out) / "groundtruth.tum").string(), r.groundtruth);
  Json j = Json::object();
  j.set("sequence", label);
  j.set("bitvo_options", bitvio_cli::bitvo_options_json(a.bitvo));
  j.set("gyro_aided", a.gyro_aided);
  j.set("frames", static_cast<unsigned long long>(r.frames));
  j.set("tracked", static_cast<unsigned long long>(r.tracked));
  j.set("lost", static_cast<unsigned long long>(r.lost));
  j.set("bad_frames", static_cast<unsigned long long>(r.bad_frames));
  j.set("bad_timestamps", static_cast<unsigned long long>(r.bad_stamps));
  j.set("maps", r.maps);
  j.set("initialised", r.initialised);
  j.set("first_pose_s", r.first_pose_s);
  j.set("length_m", r.path_length_m);
  if (r.ate_sim3) {
    Json ate = stats_json(r.ate_sim3->ate_trans_m);
    ate.set("scale", r.ate_sim3->alignment.s);
    ate.set("share_of_length", r.path_length_m > 0 ? r.ate_sim3->ate_trans_m.rmse / r.path_length_m : 0.0);
    j.set("ate_sim3", ate);
  }
  if (a.gyro_aided) {
    j.set("gyro_frames", static_cast<unsigned long long>(r.gyro_frames));
    j.set("gyro_faults", static_cast<unsigned long long>(r.gyro_faults));
  }
  j.set("median_host_us", r.median_host_us);
  j.set("median_frontend_us", r.median_frontend_us);
  j.set("source_s", r.source_s);
  j.set("pipelined", r.pipelined);
  j.set("wall_s", r.wall_s);
  j.set("wall_fps", r.wall_s > 0 ? static_cast<double>(r.frames) / r.wall_s : 0.0);
  if (!a.out.empty()) write_text((fs::path(a.out) / "summary.json").string(), j.dump() + "\n");
  if (a.json) {
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("%s: %zu frames, %zu with a pose, %zu lost, %d map(s)%s\n", label.c_str(), r.frames, r.tracked, r.lost,
                r.maps, r.initialised ? "" : " - never initialised (not enough parallax or matches)");
    if (r.ate_sim3)
      std::printf("  ATE (Sim(3)) rmse %.4f m, median %.4f m over %zu poses; path %.3f m (rmse %.2f %% of it)\n",
                  r.ate_sim3->ate_trans_m.rmse, r.ate_sim3->ate_trans_m.median, r.ate_sim3->pairs, r.path_length_m,
                  100.0 * r.ate_sim3->ate_trans_m.rmse / std::max(1e-9, r.path_length_m));
    std::printf("  median per frame: BIT-VO %.0f us, emulated front end %.0f us; %.1f s in all (%.0f frames/s)\n",
                r.median_host_us, r.median_frontend_us, r.wall_s, r.frames / std::max(1e-9, r.wall_s));
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bitvio: BIT-VIO tools"};
  app.require_subcommand(1);
  app.failure_message([](const CLI::App*, const CLI::Error& e) {
    return std::string("bitvio: ") + e.what() + " (see bitvio --help)\n";
  });
  EvalArgs ea;
  auto* ev = app.add_subcommand("eval", "evaluate an estimated trajectory against ground truth, as evo does");
  ev->add_option("GT", ea.gt, "ground truth (TUM, EuRoC CSV or KITTI)")->required();
  ev->add_option("EST", ea.est, "estimate (TUM, EuRoC CSV or KITTI)")->required();
  ev->add_option("--align", ea.align, "se3 | sim3 | none (default se3)");
  ev->add_option("--t-max-diff", ea.t_max_diff, "association tolerance [s] (default 0.01)");
  ev->add_option("--t-offset", ea.t_offset, "added to the estimate's stamps [s] (default 0)");
  ev->add_option("--delta", ea.delta, "RPE between associated poses this many apart (default 1)");
  ev->add_option("--format-gt", ea.format_gt, "auto | tum | euroc | kitti (default auto)");
  ev->add_option("--format-est", ea.format_est, "auto | tum | euroc | kitti (default auto)");
  ev->add_flag("--lenient", ea.lenient, "skip bad rows, counting and reporting them");
  ev->add_flag("--keep-duplicates", ea.keep_duplicates, "keep rows with a repeated stamp, as evo does");
  ev->add_flag("--json", ea.json, "print the result as JSON");
  ev->add_option("--plot", ea.plot, "write PNG plots (top and side views, ATE over time) into DIR")->type_name("DIR");
  bitvio_cli::SimArgs sa;
  std::string sim_out;
  auto* simc = app.add_subcommand("simulate", "render a sequence (images, IMU, ground truth) into an EuRoC folder");
  bitvio_cli::add_sim_options(simc, sa);
  simc->add_option("--out", sim_out, "output folder (gets mav0/)")->required();
  VoArgs va;
  bitvio_cli::SimArgs vsa;
  auto* voc = app.add_subcommand("vo", "run the emulated front end and BIT-VO on a sequence (EuRoC folder or simulator configuration)");
  voc->add_option("DATASET", va.dataset, "EuRoC folder, or a simulator trajectory (A..H, circle, file:PATH, ...)");
  voc->add_option("--out", va.out, "write bitvo.tum, groundtruth.tum, frames.csv and summary.json into DIR")->type_name("DIR");
  voc->add_option("--noise", va.noise, "emulator noise: off | device (default off)");
  voc->add_option("--fast-threshold", va.fast_threshold, "front end FAST threshold t [levels]");
  voc->add_option("--max-corners", va.max_corners, "front end corner readout cap");
  voc->add_flag("--no-progress", va.no_progress, "no progress bar");
  voc->add_flag("--json", va.json, "print the summary as JSON");
  voc->add_option("--bitvo", va.bitvo, bitvio_cli::kBitvoOptionHelp)->type_name("KEY=VALUE");
  voc->add_flag("--gyro-aided", va.gyro_aided, bitvio_cli::kGyroAidedHelp);
  voc->add_flag("--one-thread", va.one_thread, bitvio_cli::kOneThreadHelp);
  bitvio_cli::add_sim_options(voc, vsa);
  bitvio_cli::RunArgs ra;
  auto* runc = app.add_subcommand("run", "the whole BIT-VIO pipeline (front end, BIT-VO, iterated EKF) on sequences; none: the suite A..H");
  bitvio_cli::add_run_options(runc, ra);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : kExitError;
  }
  try {
    if (*ev) return cmd_eval(ea);
    if (*simc) return cmd_simulate(sa, sim_out);
    if (*voc) return cmd_vo(va, vsa);
    if (*runc) return bitvio_cli::cmd_run(ra);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bitvio: %s\n", e.what());
    return kExitError;
  }
  return 0;
}
