// The table of BIT-VO's options settable by name (bitvo/option_table.hpp).
#include "bitvo/option_table.hpp"

#include <array>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <variant>

namespace bitvo {
namespace {

using IntRef = int& (*)(OdometryOptions&);
using RealRef = double& (*)(OdometryOptions&);
using BoolRef = bool& (*)(OdometryOptions&);
using SolverRef = BALinearSolver& (*)(OdometryOptions&);

struct Entry {
  std::string_view key;
  std::variant<IntRef, RealRef, BoolRef, SolverRef> ref;
};

// The names of BALinearSolver's values, as the option's text takes them.
struct SolverName {
  std::string_view name;
  BALinearSolver value;
};
constexpr std::array kSolverNames = {
    SolverName{"native", BALinearSolver::Native},
    SolverName{"dense_schur", BALinearSolver::DenseSchur},
    SolverName{"sparse_schur", BALinearSolver::SparseSchur},
};

std::string_view solver_name(BALinearSolver v) {
  for (const SolverName& n : kSolverNames)
    if (n.value == v) return n.name;
  return "?";  // not reachable: every value is in the table
}

// One entry per field: its path is both the key and the accessor, so the two
// cannot disagree. (A macro only because C++ has no reflection of names.)
#define BITVO_OPTION(path) Entry{#path, +[](OdometryOptions& o) -> decltype(auto) { return (o.path); }}

const std::array kTable = {
    BITVO_OPTION(descriptor.rotation_invariant),
    BITVO_OPTION(descriptor.min_edge_pixels),
    BITVO_OPTION(match.radius_px),
    BITVO_OPTION(match.max_hamming),
    BITVO_OPTION(match.pixel_weight),
    BITVO_OPTION(match.ratio_test),
    BITVO_OPTION(match.ratio),
    BITVO_OPTION(match.mutual_best),
    BITVO_OPTION(track_match.radius_px),
    BITVO_OPTION(track_match.max_hamming),
    BITVO_OPTION(track_match.pixel_weight),
    BITVO_OPTION(track_match.ratio_test),
    BITVO_OPTION(track_match.ratio),
    BITVO_OPTION(track_match.mutual_best),
    BITVO_OPTION(predict_tracks),
    BITVO_OPTION(wide_radius_px),
    BITVO_OPTION(pose.pixel_sigma_px),
    BITVO_OPTION(pose.huber_px),
    BITVO_OPTION(pose.max_iterations),
    BITVO_OPTION(pose.refine_passes),
    BITVO_OPTION(pose.outlier_chi2),
    BITVO_OPTION(pose.min_inliers),
    BITVO_OPTION(pose.min_depth),
    BITVO_OPTION(pose.function_tolerance),
    BITVO_OPTION(pose.parameter_tolerance),
    BITVO_OPTION(init.min_matches),
    BITVO_OPTION(init.min_median_parallax_deg),
    BITVO_OPTION(init.min_rotation_free_parallax_deg),
    BITVO_OPTION(init.min_rotation_free_parallax_noise_ratio),
    BITVO_OPTION(init.max_direction_std_deg),
    BITVO_OPTION(init.max_rotation_std_deg),
    BITVO_OPTION(init.planar_max_direction_std_deg),
    BITVO_OPTION(init.ransac_threshold_px),
    BITVO_OPTION(init.ransac_confidence),
    BITVO_OPTION(init.ransac_max_iterations),
    BITVO_OPTION(init.min_inliers),
    BITVO_OPTION(init.min_inlier_ratio),
    BITVO_OPTION(init.max_reprojection_px),
    BITVO_OPTION(init.min_point_parallax_deg),
    BITVO_OPTION(init.planar_hint_max_deg),
    BITVO_OPTION(triangulation.min_parallax_deg),
    BITVO_OPTION(triangulation.max_reprojection_px),
    BITVO_OPTION(triangulation.min_depth),
    BITVO_OPTION(triangulation.max_depth),
    BITVO_OPTION(ba.pixel_sigma_px),
    BITVO_OPTION(ba.huber_px),
    BITVO_OPTION(ba.max_iterations),
    BITVO_OPTION(ba.max_time_s),
    BITVO_OPTION(ba.outlier_chi2),
    BITVO_OPTION(ba.min_depth),
    BITVO_OPTION(ba.function_tolerance),
    BITVO_OPTION(ba.parameter_tolerance),
    BITVO_OPTION(ba.linear_solver),
    BITVO_OPTION(min_inliers),
    BITVO_OPTION(max_lost_frames),
    BITVO_OPTION(init_every_frames),
    BITVO_OPTION(init_max_frames),
    BITVO_OPTION(init_flow_radius_px),
    BITVO_OPTION(planar_normal_tol_deg),
    BITVO_OPTION(planar_twin_min_deg),
    BITVO_OPTION(planar_votes),
    BITVO_OPTION(new_point_min_parallax_deg),
    BITVO_OPTION(starving_inliers),
    BITVO_OPTION(starving_parallax_deg),
    BITVO_OPTION(gyro_starving_parallax_deg),
    BITVO_OPTION(gyro_promote_on_earlier_rays),
    BITVO_OPTION(starving_promote_on_earlier_rays),
    BITVO_OPTION(kf_min_tracked_share),
    BITVO_OPTION(kf_baseline_ratio),
    BITVO_OPTION(kf_max_frames),
    BITVO_OPTION(ba_window),
    BITVO_OPTION(max_map_points),
    BITVO_OPTION(first_map_depth),
    BITVO_OPTION(point_max_misses),
    BITVO_OPTION(track_max_misses),
    BITVO_OPTION(max_tracks),
    BITVO_OPTION(local_map_frames),
};
#undef BITVO_OPTION

std::string_view trim(std::string_view s) {
  const size_t b = s.find_first_not_of(" \t");
  if (b == std::string_view::npos) return {};
  return s.substr(b, s.find_last_not_of(" \t") - b + 1);
}

[[noreturn]] void fail(std::string_view assignment, std::string_view why) {
  std::string m = "'";  // appended, not chained +: GCC 12 warns falsely (-Wrestrict) on the chain
  m.append(assignment).append("': ").append(why);
  throw std::invalid_argument(m);
}

}  // namespace

void set_option(OdometryOptions& o, std::string_view assignment) {
  const size_t eq = assignment.find('=');
  if (eq == std::string_view::npos) fail(assignment, "expected KEY=VALUE");
  const std::string_view key = trim(assignment.substr(0, eq)), value = trim(assignment.substr(eq + 1));
  const Entry* e = nullptr;
  for (const Entry& x : kTable)
    if (x.key == key) e = &x;
  if (!e) {
    std::string m = "unknown BIT-VO option '";
    m.append(key).append("' (known:");
    for (const Entry& x : kTable) m.append(" ").append(x.key);
    fail(assignment, m.append(")"));
  }
  if (value.empty()) fail(assignment, "no value");
  if (const IntRef* ri = std::get_if<IntRef>(&e->ref)) {
    int v = 0;
    const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), v);
    if (ec != std::errc{} || end != value.data() + value.size()) fail(assignment, "expected a whole number");
    (*ri)(o) = v;
  } else if (const RealRef* r = std::get_if<RealRef>(&e->ref)) {
    const std::string text(value);  // strtod needs a terminated string
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(text.c_str(), &end);
    if (end != text.c_str() + text.size() || errno == ERANGE || !std::isfinite(v)) fail(assignment, "expected a finite number");
    (*r)(o) = v;
  } else if (const SolverRef* rs = std::get_if<SolverRef>(&e->ref)) {
    const SolverName* n = nullptr;
    for (const SolverName& x : kSolverNames)
      if (x.name == value) n = &x;
    if (!n) {
      std::string m = "expected one of";
      for (const SolverName& x : kSolverNames) m.append(" ").append(x.name);
      fail(assignment, m);
    }
    (*rs)(o) = n->value;
  } else {
    bool v = false;
    if (value == "true" || value == "1")
      v = true;
    else if (value != "false" && value != "0")
      fail(assignment, "expected true, false, 1 or 0");
    (*std::get<BoolRef>(e->ref))(o) = v;
  }
}

std::vector<std::string> option_keys() {
  std::vector<std::string> k;
  for (const Entry& x : kTable) k.emplace_back(x.key);
  return k;
}

std::string describe_options(const OdometryOptions& o) {
  OdometryOptions c = o;  // the accessors take a mutable struct
  std::ostringstream s;
  s.precision(15);  // the defaults as written in the headers (0.05, not 0.050000000000000003)
  for (const Entry& x : kTable) {
    s << x.key << " = ";
    std::visit([&](auto ref) {
      if constexpr (std::is_same_v<decltype(ref), BoolRef>)
        s << (ref(c) ? "true" : "false");
      else if constexpr (std::is_same_v<decltype(ref), SolverRef>)
        s << solver_name(ref(c));
      else
        s << ref(c);
    }, x.ref);
    s << '\n';
  }
  return s.str();
}

}  // namespace bitvo
