// Pieces shared by the bitvio subcommands (tools/bitvio/main.cpp, run.cpp).
#pragma once

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "bitvo/option_table.hpp"
#include "eval/metrics.hpp"
#include "json.hpp"
#include "pipeline/source.hpp"
#include "sim_args.hpp"

namespace bitvio_cli {

using fpsp_cli::Json;

inline Json stats_json(const eval::ErrorStats& s) {
  Json o = Json::object();
  o.set("rmse", s.rmse);
  o.set("mean", s.mean);
  o.set("median", s.median);
  o.set("std", s.std);
  o.set("min", s.min);
  o.set("max", s.max);
  o.set("n", static_cast<unsigned long long>(s.n));
  return o;
}

// `--gyro-aided`: the gyro's rotation between frames as a prior of BIT-VO's
// tracking (pipeline::VoRunOptions::gyro_aided).
inline constexpr const char* kGyroAidedHelp =
    "gyro-aided tracking: the IMU's rotation between frames is a prior of each BIT-VO pose (default off)";

// `--one-thread`: the stages one after another (pipeline::StageLoopOptions::pipelined).
inline constexpr const char* kOneThreadHelp =
    "run the source, the emulated front end and the host one after another on one thread, not each on its own "
    "(the same results; each stage's time undisturbed by the others)";

// `--bitvo KEY=VALUE` (repeatable): BIT-VO's options by name
// (bitvo/option_table.hpp), applied in order, then validated, so a bad name,
// value or range fails naming the option. `--bitvo list` prints the keys with
// their defaults instead of running.
inline constexpr const char* kBitvoOptionHelp =
    "set a BIT-VO option, e.g. ba_window=25 or ba.max_iterations=10 (repeatable); 'list': print them with their defaults";

inline bool wants_bitvo_list(const std::vector<std::string>& assignments) {
  for (const std::string& s : assignments)
    if (s == "list") return true;
  return false;
}

inline void apply_bitvo_options(const std::vector<std::string>& assignments, bitvo::OdometryOptions* o) {
  try {
    for (const std::string& s : assignments) bitvo::set_option(*o, s);
    o->validate();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("--bitvo: ") + e.what());
  }
}

// The --bitvo assignments as given, for the report (an empty array: defaults).
inline Json bitvo_options_json(const std::vector<std::string>& assignments) {
  Json a = Json::array();
  for (const std::string& s : assignments) a.push(s);
  return a;
}

// Creates `dir` and its parents (fine if it exists); throws naming it.
inline void make_dir(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create (" + ec.message() + ")");
}

// Runs gnuplot on dir/plots.gp in dir (Debian's gnuplot-nox); quiet: its
// warnings (e.g. empty log-scale ranges) are not shown. hint ends the error.
inline void run_gnuplot(const std::filesystem::path& dir, bool quiet, const std::string& hint = "") {
  const std::string cmd =
      "cd '" + std::filesystem::absolute(dir).string() + "' && gnuplot plots.gp" + (quiet ? " 2>/dev/null" : "");
  if (std::system(cmd.c_str()) != 0)
    throw std::runtime_error("gnuplot failed on " + (dir / "plots.gp").string() +
                             " (is it installed? Debian package gnuplot-nox" + hint + ")");
}

inline void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f || !(f << text)) throw std::runtime_error(path + ": cannot write");
}

// The mav0 folder of an EuRoC sequence given as its root or as mav0 itself
// (as dataset::read_euroc finds it).
inline std::filesystem::path euroc_mav0(const std::filesystem::path& root) {
  std::error_code ec;
  return std::filesystem::is_directory(root / "mav0", ec) ? root / "mav0" : root;
}

// The reader takes what is present, so an IMU or ground-truth data.csv that
// is there but holds no data row (only its header, or nothing: a truncated
// copy) would quietly mean "no IMU" or "no ground truth". Refused by name.
inline void require_rows_if_present(const std::filesystem::path& file) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) return;
  std::ifstream in(file, std::ios::binary);
  std::string line;
  while (std::getline(in, line)) {
    const size_t p = line.find_first_not_of(" \t\r");
    if (p != std::string::npos && line[p] != '#') return;
  }
  throw std::runtime_error(file.string() + ": no data rows (the file is there but empty or only a header)");
}

// A sequence to run: an EuRoC folder, or a simulator configuration (A..H,
// circle, file:PATH, ... with the simulator options) rendered in memory into
// seq_holder. label: what to call it.
inline std::unique_ptr<pipeline::FrameSource> open_source(const std::string& dataset, const SimArgs& sim,
                                                   std::unique_ptr<sim::Sequence>& seq_holder, std::string* label) {
  namespace fs = std::filesystem;
  if (!dataset.empty() && fs::is_directory(dataset)) {
    *label = dataset;
    auto src = std::make_unique<pipeline::EurocSource>(dataset);
    const fs::path mav0 = euroc_mav0(dataset);
    require_rows_if_present(mav0 / "imu0" / "data.csv");
    std::error_code ec;
    const fs::path gt = mav0 / "state_groundtruth_estimate0" / "data.csv";  // read_euroc's first choice
    require_rows_if_present(fs::exists(gt, ec) ? gt : mav0 / "gt0" / "data.csv");
    return src;
  }
  if (!dataset.empty() && dataset.rfind("file:", 0) != 0 && dataset.find('/') != std::string::npos)
    throw std::runtime_error(dataset + ": no such EuRoC folder (or give a simulator trajectory: A..H, circle, file:PATH, ...)");
  SimArgs a = sim;
  if (!dataset.empty()) a.trajectory = dataset;  // a simulator configuration: A..H, circle, file:PATH, ...
  seq_holder = std::make_unique<sim::Sequence>(make_sequence(a));
  *label = a.real_imu.empty() ? a.trajectory : "real-imu";
  return std::make_unique<pipeline::SimSource>(*seq_holder, *label);
}

}  // namespace bitvio_cli
