// `bitvio run`: the emulated front end, BIT-VO and BIT-VIO on one or more
// sequences (EuRoC folders or simulator configurations; none: the built-in
// A..H suite rendered in memory), with trajectories, a JSON report, plots and
// a Table I-shaped summary (docs/results.md).
#pragma once

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "pipeline/vio_run.hpp"
#include "sim_args.hpp"

namespace bitvio_cli {

inline const pipeline::VioRunOptions& pipeline_defaults() {
  static const pipeline::VioRunOptions o;
  return o;
}

struct RunArgs {
  std::vector<std::string> datasets;  // empty: the suite A..H
  std::string out;                    // empty: print only
  std::string mode = "relative", noise = "off";
  double relative_interval = pipeline_defaults().relative_interval_s;       // s
  double vo_covariance_scale = pipeline_defaults().vo_covariance_scale;     // variance factor
  double scale_random_walk = pipeline_defaults().ekf.scale_random_walk;     // 1/sqrt(s), relative
  double scale_window = pipeline_defaults().scale_window_s;                 // s
  bool no_progress = false, json = false, no_plots = false;
  SimArgs sim;
};

// Adds the `run` subcommand's options to `c`.
void add_run_options(CLI::App* c, RunArgs& a);
int cmd_run(const RunArgs& a);

}  // namespace bitvio_cli
