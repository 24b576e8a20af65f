// Combined trajectories and the built-in A..H suite of the simulator
// (issue 4), modelled on the seed paper's hand-held sequences: circular and
// curved, straight, and mixed with zigzag, 1.7 to 2.6 m long at 0.4 to
// 0.5 m/s, each starting from rest (0.5 s still, then a 0.6 s speed ramp),
// as real hand-held recordings do: the acceleration out of rest is what makes
// the metric scale observable from the IMU.
//
// A combined path is a chain of planar segments (straight, arc, zigzag)
// joined with a continuous heading, walked at a constant speed along the
// chain, with an optional height wave. It is sampled at 200 Hz and fitted by
// a SplinePath (sim/spline.hpp), so that acceleration and angular rate stay
// continuous across the joins (the spline smooths the curvature steps between
// segments over about one knot spacing). The camera (body z) is level and
// looks either along the chain's base heading (ChainLook::Heading: arcs turn
// it, zigzag wiggles do not, as a person walking a zigzag still faces ahead)
// or in one fixed direction (ChainLook::Fixed: a hand-held sensor moved on a
// circle while it keeps facing the scene), plus the usual wobble.
//
// Still start and ramp: the constant-speed walk W(tau) (the spline above, in
// "walk time" tau) is played through a time warp tau(t): tau = 0 for
// t <= rest_s, then d tau / dt = S((t - rest_s) / ramp_s) with S(x) =
// 6x^5 - 15x^4 + 10x^3 (smootherstep) over the ramp and 1 after it. So the
// body is exactly still while resting (v = a = omega = 0, its pose W(0)),
// speed, acceleration and jerk rise from zero (S' and S'' vanish at both
// ends: the specific force has no step or kink), and after the ramp the walk
// runs at `speed`, ramp_s / 2 behind the constant-speed walk. Everything the
// walk does, the wobble included, follows tau: angular rate scales with the
// speed ratio S and the wobble's phase stands still during the rest.
// Duration: rest_s + chain_length / speed + ramp_s / 2 (a chain shorter than
// speed * ramp_s / 2 ends during the ramp, when tau reaches the walk's end).
// rest_s = ramp_s = 0 is the plain constant-speed walk, bit for bit.
//
// Conventions: frames and units as sim/trajectory.hpp; headings are rad about
// world z, arc radii are signed (> 0 turns left, counter-clockwise from above).
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "sim/spline.hpp"
#include "sim/trajectory.hpp"

namespace sim {

enum class SegmentKind {
  Straight,  // length_m along the current heading
  Arc,       // length_m along a circle of radius_m (signed)
  Zigzag     // length_m along the heading, lateral amplitude_m sin(2 pi s / wavelength_m), faded in and out over half a wavelength
};

struct Segment {
  SegmentKind kind = SegmentKind::Straight;
  double length_m = 1.0;       // m along the chain, > 0
  double radius_m = 0.5;       // m, Arc only, |r| > 0.05
  double amplitude_m = 0.12;   // m, Zigzag only, >= 0
  double wavelength_m = 1.0;   // m, Zigzag only, > 0
};

enum class ChainLook { Heading, Fixed };

struct ChainOptions {
  std::vector<Segment> segments;  // at least one
  double speed = 0.5;             // m/s along the chain, > 0
  double heading = 0.0;           // rad, initial direction of travel
  Eigen::Vector3d origin = Eigen::Vector3d(-1.0, 0.0, 1.5);  // m, start position
  double height_amplitude_m = 0.0;  // m, height wave origin.z + A sin(2 pi s / height_wavelength_m)
  double height_wavelength_m = 2.0; // m, > 0
  double wobble = 0.03;           // rad, as TrajectoryParams::wobble
  ChainLook look = ChainLook::Heading;
  double fixed_heading = 0.0;     // rad about world z, the view direction of ChainLook::Fixed
  double rest_s = 0.0;            // s held exactly still at the start, >= 0 (> 0 needs ramp_s > 0)
  double ramp_s = 0.0;            // s over which the speed rises from 0 to `speed` (smootherstep), >= 0
  void validate() const;          // throws std::invalid_argument naming the field
};

// The chain's length along its base curve (zigzag excursions excluded).
double chain_length(const ChainOptions& c);
// The chain as a smooth path (duration = rest_s + chain_length / speed +
// ramp_s / 2, see the top of the file). Outside [0, duration()] (1e-6 s
// tolerance) its at() throws std::out_of_range, as SplinePath's.
std::shared_ptr<const Path> make_chain(const ChainOptions& c);

struct SuiteEntry {
  std::string name;         // "A" .. "H"
  std::string description;  // what the trajectory does
  ChainOptions chain;
};
// The eight built-in trajectories, A to H.
std::vector<SuiteEntry> suite();
// One entry by name; throws std::invalid_argument otherwise.
SuiteEntry suite_entry(const std::string& name);

// A path from a command-line spec:
// - "circle", "straight", "curve", "zigzag": the analytic kinds (sim::Trajectory);
// - "A" .. "H": the suite;
// - kinds joined with '+', e.g. "straight+circle+zigzag": a chain of the kinds'
//   segments (straight 1 m; circle a full lap of radius 0.4 m; curve a 60
//   degree left arc of radius 1.5 m; zigzag 1 m, amplitude 0.12 m);
// - "file:PATH": a SplinePath through the TUM or EuRoC trajectory in PATH,
//   shifted so that it starts at the time origin, with `spline` options
//   (time_scale etc.).
// Throws std::invalid_argument (or std::runtime_error for files) with the reason.
std::shared_ptr<const Path> path_from_spec(const std::string& spec, const SplineOptions& spline = {});

}  // namespace sim
