// Chains, their still start and the A..H suite; conventions in sim/suite.hpp
// (seconds, metres, radians; world z up; headings about world z).
#include "sim/suite.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

namespace sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kSampleRate = 200.0;  // Hz: chain samples for the spline fit
// The suite's still start: hand-held recordings begin at rest, and the speed
// ramp out of it is what lets the IMU tell the metric scale (a walk at
// constant speed has no acceleration to measure it by).
constexpr double kSuiteRestS = 0.5;  // s
constexpr double kSuiteRampS = 0.6;  // s
constexpr const char* kSuiteStartText = "; starts still (0.5 s), speed ramp 0.6 s";  // keep with the two above

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3.0 - 2.0 * x);
}

struct Planar {
  double x = 0, y = 0, heading = 0;
};

// Position of the chain at arc length s (clamped to its length) in the plane
// of travel, and the base curve's heading there.
Eigen::Vector2d chain_point(const ChainOptions& c, double s, double* heading) {
  Planar start{c.origin.x(), c.origin.y(), c.heading};
  for (size_t k = 0; k < c.segments.size(); ++k) {
    const Segment& g = c.segments[k];
    const bool last = k + 1 == c.segments.size();
    const double l = std::min(s, g.length_m);
    const Eigen::Vector2d o(start.x, start.y), dir(std::cos(start.heading), std::sin(start.heading));
    const Eigen::Vector2d nrm(-dir.y(), dir.x());
    Eigen::Vector2d p;
    Planar end = start;
    if (g.kind == SegmentKind::Arc) {
      const double r = g.radius_m, h = start.heading + l / r;
      const Eigen::Vector2d centre = o + r * nrm;
      p = centre + r * Eigen::Vector2d(std::sin(h), -std::cos(h));
      *heading = h;
      const double he = start.heading + g.length_m / r;
      const Eigen::Vector2d pe = centre + r * Eigen::Vector2d(std::sin(he), -std::cos(he));
      end = Planar{pe.x(), pe.y(), he};
    } else {
      double lateral = 0;
      if (g.kind == SegmentKind::Zigzag) {
        const double half = 0.5 * g.wavelength_m;
        const double fade = smoothstep(l / half) * smoothstep((g.length_m - l) / half);
        lateral = g.amplitude_m * std::sin(2.0 * kPi * l / g.wavelength_m) * fade;
      }
      p = o + l * dir + lateral * nrm;
      *heading = start.heading;
      const Eigen::Vector2d pe = o + g.length_m * dir;
      end = Planar{pe.x(), pe.y(), start.heading};
    }
    if (s <= g.length_m || last) return p;
    s -= g.length_m;
    start = end;
  }
  *heading = start.heading;
  return Eigen::Vector2d(start.x, start.y);  // not reached: validate() requires a segment
}

// Smootherstep S(x) = 6x^5 - 15x^4 + 10x^3, its integral and derivative on [0, 1].
double ramp_integral(double x) { return x * x * x * x * (2.5 + x * (x - 3.0)); }
double ramp_rate(double x) { return x * x * x * (10.0 + x * (6.0 * x - 15.0)); }
double ramp_rate_dot(double x) { return 30.0 * x * x * (1.0 - x) * (1.0 - x); }

// The constant-speed walk played through the time warp tau(t) of the header:
// still for rest_s, smootherstep speed ramp over ramp_s, then walk time.
class ChainPath final : public Path {
 public:
  ChainPath(std::shared_ptr<const SplinePath> walk, double rest_s, double ramp_s)
      : walk_(std::move(walk)), rest_s_(rest_s), ramp_s_(ramp_s) {
    const double T = walk_->duration();
    if (T >= 0.5 * ramp_s_) {
      duration_ = rest_s_ + ramp_s_ + (T - 0.5 * ramp_s_);
    } else {  // the walk ends during the ramp: solve ramp_s P(x) = T (P increasing)
      double lo = 0.0, hi = 1.0;
      for (int i = 0; i < 100; ++i) {
        const double mid = 0.5 * (lo + hi);
        (ramp_s_ * ramp_integral(mid) < T ? lo : hi) = mid;
      }
      duration_ = rest_s_ + ramp_s_ * hi;
    }
  }

  State at(double t) const override {
    if (!(t >= -1e-6 && t <= duration_ + 1e-6))
      throw std::out_of_range("sim::make_chain path: t = " + std::to_string(t) + " s outside [0, " +
                              std::to_string(duration_) + "] s");
    const double u = t - rest_s_;
    double tau = 0, rate = 0, rate_dot = 0;  // walk time and its first two derivatives
    if (u >= ramp_s_) {
      tau = std::min(u - 0.5 * ramp_s_, walk_->duration());
      rate = 1.0;
    } else if (u > 0) {
      const double x = u / ramp_s_;
      tau = std::min(ramp_s_ * ramp_integral(x), walk_->duration());
      rate = ramp_rate(x);
      rate_dot = ramp_rate_dot(x) / ramp_s_;
    }
    const State w = walk_->at(tau);
    State s;
    s.t = t;
    s.p_w_b = w.p_w_b;
    s.q_w_b = w.q_w_b;
    // Chain rule: d/dt = rate d/dtau. Exactly zero while resting (rate = rate_dot = 0).
    s.v_w = rate * w.v_w;
    s.a_w = rate * rate * w.a_w + rate_dot * w.v_w;
    s.omega_b = rate * w.omega_b;
    return s;
  }

  double duration() const override { return duration_; }

 private:
  std::shared_ptr<const SplinePath> walk_;
  double rest_s_ = 0, ramp_s_ = 0, duration_ = 0;
};

}  // namespace

void ChainOptions::validate() const {
  if (segments.empty()) throw std::invalid_argument("ChainOptions: segments must not be empty");
  for (size_t i = 0; i < segments.size(); ++i) {
    const Segment& g = segments[i];
    const std::string at = "ChainOptions: segments[" + std::to_string(i) + "].";
    if (!(g.length_m > 0) || !std::isfinite(g.length_m)) throw std::invalid_argument(at + "length_m must be > 0");
    if (g.kind == SegmentKind::Arc && !(std::abs(g.radius_m) > 0.05)) throw std::invalid_argument(at + "radius_m must satisfy |r| > 0.05 m");
    if (g.kind == SegmentKind::Zigzag && (!(g.amplitude_m >= 0) || !(g.wavelength_m > 0)))
      throw std::invalid_argument(at + "amplitude_m must be >= 0 and wavelength_m > 0");
  }
  if (!(speed > 0) || !std::isfinite(speed)) throw std::invalid_argument("ChainOptions: speed must be > 0");
  if (!(height_wavelength_m > 0)) throw std::invalid_argument("ChainOptions: height_wavelength_m must be > 0");
  if (!(wobble >= 0)) throw std::invalid_argument("ChainOptions: wobble must be >= 0");
  if (!std::isfinite(fixed_heading)) throw std::invalid_argument("ChainOptions: fixed_heading must be finite");
  if (!origin.allFinite() || !std::isfinite(heading) || !std::isfinite(height_amplitude_m))
    throw std::invalid_argument("ChainOptions: origin, heading and height_amplitude_m must be finite");
  if (!(rest_s >= 0) || !std::isfinite(rest_s)) throw std::invalid_argument("ChainOptions: rest_s must be >= 0 and finite");
  if (!(ramp_s >= 0) || !std::isfinite(ramp_s)) throw std::invalid_argument("ChainOptions: ramp_s must be >= 0 and finite");
  // Without a ramp the speed would step from 0 to `speed` at the end of the rest.
  if (rest_s > 0 && ramp_s == 0) throw std::invalid_argument("ChainOptions: ramp_s must be > 0 when rest_s > 0");
}

double chain_length(const ChainOptions& c) {
  double L = 0;
  for (const Segment& g : c.segments) L += g.length_m;
  return L;
}

std::shared_ptr<const Path> make_chain(const ChainOptions& c) {
  c.validate();
  const double L = chain_length(c), T = L / c.speed;
  const auto n = static_cast<size_t>(std::ceil(T * kSampleRate));
  eval::Trajectory samples;
  samples.reserve(n + 1);
  for (size_t i = 0; i <= n; ++i) {
    const double t = T * static_cast<double>(i) / static_cast<double>(n), s = c.speed * t;
    double h = 0;
    const Eigen::Vector2d xy = chain_point(c, s, &h);
    if (c.look == ChainLook::Fixed) h = c.fixed_heading;
    eval::Pose p;
    p.t_ns = static_cast<int64_t>(std::llround(t * 1e9));
    p.p_w_b = Eigen::Vector3d(xy.x(), xy.y(), c.origin.z() + c.height_amplitude_m * std::sin(2.0 * kPi * s / c.height_wavelength_m));
    Eigen::Vector3d omega_unused;
    look_orientation(Eigen::Vector3d(std::cos(h), std::sin(h), 0.0), Eigen::Vector3d::Zero(), t, c.wobble, &p.q_w_b,
                     &omega_unused);
    samples.push_back(p);
  }
  SplineOptions so;
  so.orientation = SplineOrientation::FromSamples;  // the sampled headings, fitted smoothly
  auto walk = std::make_shared<const SplinePath>(samples, so);
  if (c.rest_s == 0 && c.ramp_s == 0) return walk;  // the constant-speed walk itself
  return std::make_shared<const ChainPath>(std::move(walk), c.rest_s, c.ramp_s);
}

std::vector<SuiteEntry> suite() {
  using K = SegmentKind;
  auto seg = [](K k, double len, double radius = 0.5, double amp = 0.12, double wl = 1.0) {
    Segment g;
    g.kind = k;
    g.length_m = len;
    g.radius_m = radius;
    g.amplitude_m = amp;
    g.wavelength_m = wl;
    return g;
  };
  auto chain = [](std::vector<Segment> s, double speed, double h_amp = 0.0, ChainLook look = ChainLook::Heading) {
    ChainOptions c;
    c.segments = std::move(s);
    c.speed = speed;
    c.height_amplitude_m = h_amp;
    c.look = look;
    c.rest_s = kSuiteRestS;
    c.ramp_s = kSuiteRampS;
    return c;
  };
  const ChainLook fixed = ChainLook::Fixed;
  const double lap = 2.0 * kPi * 0.35;
  std::vector<SuiteEntry> all = {
      {"A", "circle: one lap of radius 0.35 m at 0.45 m/s, facing +x", chain({seg(K::Arc, lap, 0.35)}, 0.45, 0.0, fixed)},
      {"B", "curve: a 2.0 m left arc of radius 1.2 m with a 0.1 m height wave", chain({seg(K::Arc, 2.0, 1.2)}, 0.5, 0.1)},
      {"C", "straight: 2.0 m at 0.5 m/s", chain({seg(K::Straight, 2.0)}, 0.5)},
      {"D", "zigzag: 2.0 m forward, +-0.12 m sideways every 1 m", chain({seg(K::Zigzag, 2.0)}, 0.45)},
      {"E", "straight 0.8 m, 90 degree left turn of radius 0.5 m, straight 0.6 m",
       chain({seg(K::Straight, 0.8), seg(K::Arc, 0.5 * kPi / 2, 0.5), seg(K::Straight, 0.6)}, 0.5)},
      {"F", "half circle of radius 0.4 m, then 1.0 m of zigzag back, facing +x",
       chain({seg(K::Arc, 0.4 * kPi, 0.4), seg(K::Zigzag, 1.0)}, 0.45, 0.0, fixed)},
      {"G", "S-curve: 60 degrees left and 60 degrees right on radius 0.8 m, then straight 0.5 m",
       chain({seg(K::Arc, 0.8 * kPi / 3, 0.8), seg(K::Arc, 0.8 * kPi / 3, -0.8), seg(K::Straight, 0.5)}, 0.5, 0.05)},
      {"H", "straight 0.6 m, zigzag 1.0 m, 45 degree right arc of radius 1.0 m",
       chain({seg(K::Straight, 0.6), seg(K::Zigzag, 1.0), seg(K::Arc, kPi / 4, -1.0)}, 0.45)},
  };
  for (SuiteEntry& e : all) e.description += kSuiteStartText;
  return all;
}

SuiteEntry suite_entry(const std::string& name) {
  for (SuiteEntry& e : suite())
    if (e.name == name) return e;
  throw std::invalid_argument("unknown suite trajectory '" + name + "' (A to H)");
}

std::shared_ptr<const Path> path_from_spec(const std::string& spec, const SplineOptions& spline) {
  if (spec.rfind("file:", 0) == 0) {
    const std::string file = spec.substr(5);
    if (file.empty()) throw std::invalid_argument("file: needs a path (file:PATH)");
    return std::make_shared<const SplinePath>(from_file(file, spline));
  }
  if (spec.size() == 1 && spec[0] >= 'A' && spec[0] <= 'H') return make_chain(suite_entry(spec).chain);
  auto kind = [&spec](const std::string& part) {
    try {
      return parse_kind(part);
    } catch (const std::invalid_argument&) {
      throw std::invalid_argument("unknown trajectory '" + part + "' (circle, straight, curve, zigzag, A to H, kinds joined by '+', file:PATH)");
    }
  };
  if (spec.find('+') == std::string::npos) {
    TrajectoryParams p;
    p.kind = kind(spec);
    return std::make_shared<const Trajectory>(p);
  }
  ChainOptions c;
  size_t begin = 0;
  for (;;) {
    const size_t end = spec.find('+', begin);
    const std::string part = spec.substr(begin, end == std::string::npos ? std::string::npos : end - begin);
    Segment g;
    switch (kind(part)) {
      case Kind::Straight: g.kind = SegmentKind::Straight; g.length_m = 1.0; break;
      case Kind::Circle: g.kind = SegmentKind::Arc; g.radius_m = 0.4; g.length_m = 2.0 * kPi * 0.4; break;
      case Kind::Curve: g.kind = SegmentKind::Arc; g.radius_m = 1.5; g.length_m = 1.5 * kPi / 3; break;
      case Kind::Zigzag: g.kind = SegmentKind::Zigzag; g.length_m = 1.0; break;
    }
    c.segments.push_back(g);
    if (end == std::string::npos) break;
    begin = end + 1;
  }
  return make_chain(c);
}

}  // namespace sim
