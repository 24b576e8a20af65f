#include "pipeline/source.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include "pipeline/faults.hpp"

namespace pipeline {
namespace {

// Moves the samples of [*pos, ...) with stamps <= t_ns into `out`, and peeks
// at the next one. `stamp` and `convert` adapt the source's sample type.
template <class Sample, class Convert>
void take_imu(const std::vector<Sample>& all, size_t* pos, int64_t t_ns, SourceFrame& f, const Convert& convert) {
  f.imu.clear();
  while (*pos < all.size() && all[*pos].t_ns <= t_ns) f.imu.push_back(convert(all[(*pos)++]));
  f.imu_next.reset();
  if (*pos < all.size()) f.imu_next = convert(all[*pos]);
}

fusion::ImuSample from_sim(const sim::ImuSample& s) { return fusion::ImuSample{s.t_ns, s.acc, s.gyro}; }
fusion::ImuSample from_euroc(const dataset::ImuSample& s) { return fusion::ImuSample{s.t_ns, s.accel_m_s2, s.gyro_rad_s}; }

}  // namespace

bool SimSource::next(SourceFrame& f) {
  if (!seq_.next(frame_)) return false;
  f.t_ns = frame_.t_ns;
  f.image = frame_.image;
  f.gt_T_w_c = frame_.T_w_c;
  take_imu(seq_.imu(), &imu_pos_, f.t_ns, f, from_sim);
  return true;
}

std::optional<ImuInfo> SimSource::imu() const {
  const sim::SequenceOptions& o = seq_.options();
  ImuInfo i;
  i.q_i_c = o.extrinsics.q_b_c;  // the simulator's body is the IMU
  i.p_i_c = o.extrinsics.p_b_c;
  i.noise.acc_noise_density = o.imu.params.acc_noise_density;
  i.noise.acc_random_walk = o.imu.params.acc_random_walk;
  i.noise.gyro_noise_density = o.imu.params.gyro_noise_density;
  i.noise.gyro_random_walk = o.imu.params.gyro_random_walk;
  i.gravity_w = o.imu.gravity;
  i.rate_hz = o.imu.rate_hz;
  return i;
}

EurocSource::EurocSource(const std::string& root, const dataset::ReadOptions& read) : seq_(dataset::read_euroc(root, read)) {
  const dataset::CameraCalibration& cal = seq_.require_camera();
  const dataset::SensorFit fit = dataset::make_fit(cal.camera.width, cal.camera.height);
  camera_ = dataset::fit_camera(cal.camera, fit);
  T_b_c_.p_b_c = cal.T_b_c.topRightCorner<3, 1>();
  T_b_c_.q_b_c = Eigen::Quaterniond(Eigen::Matrix3d(cal.T_b_c.topLeftCorner<3, 3>())).normalized();
  stream_ = std::make_unique<dataset::ImageStream>(seq_.require_images(), fit);
  name_ = std::filesystem::path(root).filename().string();
  if (name_ == "mav0" || name_.empty()) name_ = std::filesystem::path(root).parent_path().filename().string();
}

bool EurocSource::next(SourceFrame& f) {
  std::optional<dataset::Frame> fr = stream_->next();
  if (!fr) return false;
  f.t_ns = fr->t_ns;
  f.image = std::move(fr->image);
  f.gt_T_w_c.reset();
  const auto& gt = seq_.ground_truth;
  while (gt_pos_ + 1 < gt.size() && gt[gt_pos_ + 1].t_ns <= f.t_ns) ++gt_pos_;
  if (gt_pos_ + 1 < gt.size() && gt[gt_pos_].t_ns <= f.t_ns && gt[gt_pos_ + 1].t_ns - gt[gt_pos_].t_ns <= 50'000'000) {
    const auto& a = gt[gt_pos_];
    const auto& b = gt[gt_pos_ + 1];
    const double u = static_cast<double>(f.t_ns - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
    eval::Pose T_w_b;
    T_w_b.t_ns = f.t_ns;
    T_w_b.p_w_b = (1 - u) * a.p_w_b + u * b.p_w_b;
    T_w_b.q_w_b = a.q_w_b.slerp(u, b.q_w_b);
    f.gt_T_w_c = sim::camera_pose(T_w_b, T_b_c_);
  }
  take_imu(seq_.imu, &imu_pos_, f.t_ns, f, from_euroc);
  return true;
}

std::optional<ImuInfo> EurocSource::imu() const {
  if (seq_.imu.empty()) return std::nullopt;
  const dataset::ImuNoise n = seq_.filter_imu_noise();
  // T_i_c = T_b_i^-1 T_b_c (EuRoC's imu0 has T_BS = identity; honoured anyway).
  const Eigen::Matrix3d R_b_i = n.T_b_i.topLeftCorner<3, 3>();
  const Eigen::Vector3d p_b_i = n.T_b_i.topRightCorner<3, 1>();
  ImuInfo i;
  i.q_i_c = Eigen::Quaterniond(R_b_i.transpose() * T_b_c_.q_b_c.toRotationMatrix()).normalized();
  i.p_i_c = R_b_i.transpose() * (T_b_c_.p_b_c - p_b_i);
  i.noise.acc_noise_density = n.accel_noise_density;
  i.noise.acc_random_walk = n.accel_random_walk;
  i.noise.gyro_noise_density = n.gyro_noise_density;
  i.noise.gyro_random_walk = n.gyro_random_walk;
  i.rate_hz = n.rate_hz;
  return i;
}

// ---- Fault injection (pipeline/faults.hpp). Here rather than in a file of
// its own: FaultySource is one more FrameSource, and the bitvio_pipeline
// library's source list lives in tools/CMakeLists.txt.

namespace {

int64_t to_ns(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

// One random stream per fault, from the seed and the fault's number
// (splitmix64 of their sum), so the streams do not overlap.
uint64_t stream_seed(uint64_t seed, uint64_t fault) {
  uint64_t z = seed + 0x9E3779B97F4A7C15ull * (fault + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

double uniform(std::mt19937_64& g) { return std::uniform_real_distribution<double>(0.0, 1.0)(g); }

Eigen::Vector3d random_direction(std::mt19937_64& g) {
  std::normal_distribution<double> n(0.0, 1.0);
  for (;;) {
    const Eigen::Vector3d v(n(g), n(g), n(g));
    if (v.norm() > 1e-6) return v.normalized();
  }
}

void check_share(double v, const char* name, bool below_one) {
  if (!(v >= 0) || !(below_one ? v < 1 : v <= 1))
    throw std::invalid_argument(std::string("SourceFaultOptions: ") + name + " = " + std::to_string(v) + " must be in [0, " +
                                (below_one ? "1)" : "1]"));
}

void check_nonneg(double v, const std::string& owner, const char* name) {
  if (!(v >= 0) || !std::isfinite(v))
    throw std::invalid_argument(owner + ": " + name + " = " + std::to_string(v) + " must be finite and >= 0");
}

}  // namespace

bool FaultWindow::contains(double t_s) const {
  if (!active() || t_s < start_s) return false;
  const double d = t_s - start_s;
  if (period_s <= 0) return d < duration_s;
  return std::fmod(d, period_s) < duration_s;
}

void FaultWindow::validate(const std::string& owner, const std::string& name) const {
  check_nonneg(start_s, owner, (name + ".start_s").c_str());
  check_nonneg(duration_s, owner, (name + ".duration_s").c_str());
  check_nonneg(period_s, owner, (name + ".period_s").c_str());
  if (period_s > 0 && !(period_s > duration_s))
    throw std::invalid_argument(owner + ": " + name + ".period_s = " + std::to_string(period_s) + " must exceed " + name +
                                ".duration_s = " + std::to_string(duration_s) + " (or be 0: once)");
}

const char* to_string(ImageCorruption k) {
  switch (k) {
    case ImageCorruption::Block: return "block";
    case ImageCorruption::SaltPepper: return "noise";
    case ImageCorruption::Black: return "black";
  }
  return "?";
}

ImageCorruption parse_image_corruption(const std::string& s) {
  if (s == "block") return ImageCorruption::Block;
  if (s == "noise") return ImageCorruption::SaltPepper;
  if (s == "black") return ImageCorruption::Black;
  throw std::invalid_argument("image corruption must be 'block', 'noise' or 'black', not '" + s + "'");
}

const char* to_string(VoFault f) {
  switch (f) {
    case VoFault::None: return "none";
    case VoFault::Blackout: return "blackout";
    case VoFault::Outlier: return "outlier";
    case VoFault::Scaled: return "scaled";
  }
  return "?";
}

bool SourceFaultOptions::any() const {
  return drop_share > 0 || burst_frames > 0 || frame_reorder_share > 0 || frame_jitter_s > 0 || imu_gap.active() ||
         imu_spike_share > 0 || imu_jitter_s > 0 || imu_reorder_share > 0 || corrupt_share > 0;
}

void SourceFaultOptions::validate() const {
  const std::string me = "SourceFaultOptions";
  check_share(drop_share, "drop_share", true);
  if (burst_frames < 0) throw std::invalid_argument(me + ": burst_frames = " + std::to_string(burst_frames) + " must be >= 0");
  check_nonneg(burst_start_s, me, "burst_start_s");
  check_nonneg(burst_period_s, me, "burst_period_s");
  check_share(frame_reorder_share, "frame_reorder_share", false);
  check_nonneg(frame_jitter_s, me, "frame_jitter_s");
  imu_gap.validate(me, "imu_gap");
  check_share(imu_spike_share, "imu_spike_share", false);
  check_nonneg(imu_spike_acc_m_s2, me, "imu_spike_acc_m_s2");
  check_nonneg(imu_spike_gyro_rad_s, me, "imu_spike_gyro_rad_s");
  check_nonneg(imu_jitter_s, me, "imu_jitter_s");
  check_share(imu_reorder_share, "imu_reorder_share", false);
  check_share(corrupt_share, "corrupt_share", false);
  if (!(corrupt_pixel_share > 0 && corrupt_pixel_share <= 1))
    throw std::invalid_argument(me + ": corrupt_pixel_share = " + std::to_string(corrupt_pixel_share) + " must be in (0, 1]");
}

size_t SourceFaultCounts::total() const {
  return frames_dropped + frames_burst_lost + frames_reordered + frames_jittered + images_corrupted + imu_removed + imu_spiked +
         imu_jittered + imu_reordered;
}

bool VoFaultOptions::any() const {
  return blackout.active() || outlier_share > 0 || (scale_step_s >= 0 && scale_step_factor != 1) || !p_i_c_error.isZero(0);
}

void VoFaultOptions::validate() const {
  const std::string me = "VoFaultOptions";
  blackout.validate(me, "blackout");
  if (!(outlier_share >= 0 && outlier_share <= 1))
    throw std::invalid_argument(me + ": outlier_share = " + std::to_string(outlier_share) + " must be in [0, 1]");
  check_nonneg(outlier_m, me, "outlier_m");
  if (!(outlier_deg >= 0 && outlier_deg <= 180))
    throw std::invalid_argument(me + ": outlier_deg = " + std::to_string(outlier_deg) + " must be in [0, 180]");
  if (!std::isfinite(scale_step_s)) throw std::invalid_argument(me + ": scale_step_s must be finite");
  if (!(scale_step_factor > 0) || !std::isfinite(scale_step_factor))
    throw std::invalid_argument(me + ": scale_step_factor = " + std::to_string(scale_step_factor) + " must be > 0");
  if (!p_i_c_error.allFinite()) throw std::invalid_argument(me + ": p_i_c_error must be finite");
}

namespace {
const SourceFaultOptions& validated(const SourceFaultOptions& o) {
  o.validate();
  return o;
}
}  // namespace

FaultySource::FaultySource(FrameSource& inner, const SourceFaultOptions& o)
    : inner_(inner),
      o_(validated(o)),
      rng_drop_(stream_seed(o.seed, 0)),
      rng_reorder_(stream_seed(o.seed, 1)),
      rng_frame_jitter_(stream_seed(o.seed, 2)),
      rng_spike_(stream_seed(o.seed, 3)),
      rng_imu_jitter_(stream_seed(o.seed, 4)),
      rng_imu_reorder_(stream_seed(o.seed, 5)),
      rng_corrupt_(stream_seed(o.seed, 6)),
      rng_corrupt_pixels_(stream_seed(o.seed, 7)) {}

bool FaultySource::lose(int64_t t_ns) {
  // Every frame draws from the drop stream, lost in a burst or not.
  const bool drop = o_.drop_share > 0 && uniform(rng_drop_) < o_.drop_share;
  if (o_.burst_frames > 0) {
    if (burst_left_ == 0 && next_burst_ns_ && t_ns >= *next_burst_ns_) {
      burst_left_ = o_.burst_frames;
      ++burst_index_;
      next_burst_ns_.reset();
      if (o_.burst_period_s > 0) next_burst_ns_ = *t0_ns_ + to_ns(o_.burst_start_s + burst_index_ * o_.burst_period_s);
    }
    if (burst_left_ > 0) {
      --burst_left_;
      ++c_.frames_burst_lost;
      return true;
    }
  }
  if (drop) ++c_.frames_dropped;
  return drop;
}

void FaultySource::add_imu(const fusion::ImuSample& in) {
  ++c_.imu_in;
  fusion::ImuSample s = in;
  // The draws come first, for every sample, so each stream stays aligned
  // with the sample index whatever the other faults do.
  const bool spike = o_.imu_spike_share > 0 && uniform(rng_spike_) < o_.imu_spike_share;
  Eigen::Vector3d da = Eigen::Vector3d::Zero(), dg = Eigen::Vector3d::Zero();
  if (spike) {
    da = o_.imu_spike_acc_m_s2 * random_direction(rng_spike_);
    dg = o_.imu_spike_gyro_rad_s * random_direction(rng_spike_);
  }
  const int64_t dt = o_.imu_jitter_s > 0 ? to_ns(std::normal_distribution<double>(0.0, o_.imu_jitter_s)(rng_imu_jitter_)) : 0;
  const bool swap = o_.imu_reorder_share > 0 && uniform(rng_imu_reorder_) < o_.imu_reorder_share;
  if (o_.imu_gap.contains(static_cast<double>(s.t_ns - *t0_ns_) * 1e-9)) {
    ++c_.imu_removed;
    return;
  }
  if (spike && !spiked_last_) {
    s.acc += da;
    s.gyro += dg;
    ++c_.imu_spiked;
    spiked_last_ = true;
  } else {
    spiked_last_ = false;
  }
  if (dt != 0) {
    s.t_ns += dt;
    ++c_.imu_jittered;
  }
  if (swap && !swapped_last_ && !imu_.empty()) {
    imu_.insert(imu_.end() - 1, s);  // before its predecessor, which has not been handed out yet
    ++c_.imu_reordered;
    swapped_last_ = true;
  } else {
    imu_.push_back(s);
    swapped_last_ = false;
  }
}

bool FaultySource::pull() {
  if (inner_done_) return false;
  if (!inner_.next(scratch_)) {
    inner_done_ = true;
    return false;
  }
  ++c_.frames_in;
  if (!t0_ns_) {
    t0_ns_ = scratch_.t_ns;
    next_burst_ns_ = scratch_.t_ns + to_ns(o_.burst_start_s);
  }
  for (const fusion::ImuSample& s : scratch_.imu) add_imu(s);
  peek_ = scratch_.imu_next;
  // Per frame, one draw of each stream whether the frame is lost or not.
  const bool reorder = o_.frame_reorder_share > 0 && uniform(rng_reorder_) < o_.frame_reorder_share;
  const int64_t dt =
      o_.frame_jitter_s > 0 ? to_ns(std::normal_distribution<double>(0.0, o_.frame_jitter_s)(rng_frame_jitter_)) : 0;
  const bool corrupt_it = o_.corrupt_share > 0 && uniform(rng_corrupt_) < o_.corrupt_share;
  if (lose(scratch_.t_ns)) return true;
  Held h;
  h.f.t_ns = scratch_.t_ns + dt;
  h.f.image = std::move(scratch_.image);
  h.f.gt_T_w_c = scratch_.gt_T_w_c;
  if (h.f.gt_T_w_c) h.f.gt_T_w_c->t_ns = h.f.t_ns;  // the truth of this image, under the stamp it is delivered with
  if (dt != 0) ++c_.frames_jittered;
  h.reorder = reorder;
  h.corrupt = corrupt_it;
  ahead_.push_back(std::move(h));
  return true;
}

void FaultySource::corrupt(dataset::GreyImage& im) {
  const size_t n = im.data.size();
  if (n == 0) return;
  std::mt19937_64& g = rng_corrupt_pixels_;
  switch (o_.corrupt_kind) {
    case ImageCorruption::Black: std::fill(im.data.begin(), im.data.end(), uint8_t{0}); break;
    case ImageCorruption::Block: {
      auto span = [&](int len) { return std::max(1, len / 4 + static_cast<int>(uniform(g) * (len / 4 + 1))); };
      const int h = std::min(im.rows, span(im.rows)), w = std::min(im.cols, span(im.cols));
      const int r0 = static_cast<int>(uniform(g) * (im.rows - h + 1)), c0 = static_cast<int>(uniform(g) * (im.cols - w + 1));
      const uint8_t v = uniform(g) < 0.5 ? 0 : 255;
      for (int r = r0; r < std::min(im.rows, r0 + h); ++r)
        std::fill_n(im.data.begin() + static_cast<std::ptrdiff_t>(r) * im.cols + c0, std::min(w, im.cols - c0), v);
      break;
    }
    case ImageCorruption::SaltPepper:
      for (uint8_t& p : im.data) {
        const double u = uniform(g);
        if (u < o_.corrupt_pixel_share) p = u < 0.5 * o_.corrupt_pixel_share ? 0 : 255;
      }
      break;
  }
}

bool FaultySource::next(SourceFrame& f) {
  // Two frames beyond the one delivered: its successor (for a swap) and the
  // samples after it (for imu_next).
  while (ahead_.size() < 3 && pull()) {
  }
  if (ahead_.empty()) return false;
  Held cur = std::move(ahead_.front());
  ahead_.pop_front();
  if (cur.reorder && !cur.reordered && !ahead_.empty()) {
    // The successor goes first; this one follows, late, and is not swapped again.
    std::swap(cur, ahead_.front());
    ahead_.front().reordered = true;
    ++c_.frames_reordered;
  }
  if (cur.corrupt) {
    corrupt(cur.f.image);
    ++c_.images_corrupted;
  }
  f.t_ns = cur.f.t_ns;
  f.image = std::move(cur.f.image);
  f.gt_T_w_c = cur.f.gt_T_w_c;
  f.imu.clear();
  while (!imu_.empty() && imu_.front().t_ns <= f.t_ns) {
    f.imu.push_back(imu_.front());
    imu_.pop_front();
  }
  f.imu_next.reset();
  if (!imu_.empty()) f.imu_next = imu_.front();
  else if (peek_ && peek_->t_ns > f.t_ns) f.imu_next = peek_;  // the wrapped source's own peek, at its end
  return true;
}

}  // namespace pipeline
