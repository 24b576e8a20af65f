// One emulated SCAMP-5 device: the PE array, its controller functions and
// readouts, the timing model and the noise model.
//
// Coordinates: (row, col) as in isa.hpp: row 0 at the top, col 0 at the west
// (left) edge, columns growing eastwards. Every function and readout of this
// class takes and returns these coordinates. The device numbers its columns
// from the east; where a readout reproduces a device buffer byte for byte
// (EventScan::raw) that buffer holds device columns, dev_col = cols - 1 - col.
//
// Analog values are in 8-bit levels, saturating to [analog_min, analog_max].
// At the array border every analog neighbour read returns 0; digital
// neighbour reads return the boundary the instruction names (DNEWS0/1,
// PROP_0/1); the diffusion network has no links across the border.
//
// PIX integrates light: expose() adds an image (grey 0..255 scaled by 1/2) to
// the PIX level, rpix() returns it to the reset level (-127), so that
// get_image(y) gives the half-range image pixel / 2 and get_image(y, h) the
// full-range image pixel - 127, both saturating at 127. (-127, not -128: the
// negating bus carries -PIX, and +128 would saturate.)
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "fpsp/isa.hpp"
#include "fpsp/noise.hpp"
#include "fpsp/program.hpp"
#include "fpsp/timing.hpp"

namespace fpsp {

struct DeviceOptions {
  int rows = 256;              // PE rows (>= 1)
  int cols = 256;              // PE columns (>= 1)
  float analog_min = -128.0f;  // saturation floor of analog registers [levels]
  float analog_max = 127.0f;   // saturation ceiling [levels]
  float pix_reset = -127.0f;   // PIX level right after rpix() [levels]; -PIX must pass the bus unsaturated
  int prop_reach = 128;        // PE steps one propagation pass covers (spec: about half the array)
  int threads = 1;             // OpenMP threads for array operations (1 = none)
  NoiseOptions noise;          // off by default
  TimingOptions timing;
  void validate() const;       // throws std::invalid_argument naming the field
};

// A grey 8-bit image, row-major.
struct Image8 {
  int rows = 0, cols = 0;
  std::vector<uint8_t> data;
};

struct KernelStats {
  std::string name;
  int64_t runs = 0;
  int64_t icws = 0;
  std::array<int64_t, kNumClockClasses> icw_by_class{};
  double device_time_us = 0;
};

// What the device spent: kernels and controller functions.
struct DeviceProfile {
  std::array<int64_t, kNumClockClasses> icw_by_class{};
  int64_t icw_total = 0;
  double device_time_us = 0;       // kernels + controller
  double controller_time_us = 0;   // controller functions and readout alone
  std::vector<KernelStats> kernels;  // in order of first run
};

struct Event {
  int row = 0, col = 0;
  bool operator==(const Event&) const = default;
};

struct EventScan {
  std::vector<Event> events;   // set PEs in scan order, at most max_num
  // The device buffer: 2 * max_num values as (dev_col, row) pairs, the
  // unused tail zero, so the first (0, 0) pair marks the end. (A set PE at
  // the device origin, the top-right corner, reads as that marker too.)
  std::vector<uint16_t> raw;
  bool capped = false;         // more PEs were set than max_num
};

struct BoundingBox {
  bool any = false;
  int top = 0, left = 0, bottom = 0, right = 0;  // inclusive
};

class Device {
 public:
  explicit Device(DeviceOptions o = {});
  const DeviceOptions& options() const { return o_; }
  int rows() const { return o_.rows; }
  int cols() const { return o_.cols; }

  // ---- kernels ----
  void run(const Program& p);

  // ---- light ----
  // Adds an image to the PIX integration. Sizes must match the array (see
  // image.hpp for conversion and resampling). `gain` scales the signal.
  void expose(const Image8& img, float gain = 1.0f);

  // ---- controller functions (spec section 5) ----
  // Exposure readout with gain 1..5: yf full range, yh half range... as the
  // get_image(yf, yh) macro, signal scaled by `gain`.
  void get_image(Reg yf, Reg yh, int gain = 1);
  void in(Reg a, int value);         // constant in [-128, 127], error-corrected
  void load_in(Reg a, int value);    // constant, no correction
  void load_dac(Reg a, int code);    // raw DAC code 0..4095 (2048 = 0)
  void load_in(int value);           // drive IN only (no kernel): constant in [-128, 127]
  void load_dac(int code);           // drive IN only from a raw DAC code
  void shift(Reg a, int h, int v);   // h > 0 moves the content east, v > 0 north
  void diffuse(Reg a, int iterations, bool vertical = true, bool horizontal = true);

  double global_sum_16(Reg a);
  double global_sum_64(Reg a);
  double global_sum_fast(Reg a);
  double global_sum_sparse(Reg a, int r, int c, int rx, int cx);
  double global_sum_region(Reg a, int r0, int c0, int r1, int c1);
  bool global_or(Reg d);
  bool global_or(Reg d, int r, int c, int rx, int cx);
  int global_count(Reg d, Reg temp_areg);

  // Flooding from `target` through `mask`: uses R0 and R12 as its working
  // registers and, unless use_local, sets R1..R4 to all directions.
  void flood(Reg target, Reg mask, int boundary, int iterations = 5, bool use_local = false);

  void load_point(Reg d, int r, int c);
  void load_rect(Reg d, int r0, int c0, int r1, int c1);
  void load_pattern(Reg d, int r, int c, int rx, int cx);
  void select_point(int r, int c);
  void select_rect(int r0, int c0, int r1, int c1);  // loads RECT
  void select_pattern(int r, int c, int rx, int cx);
  void select_col(int c);
  void select_row(int r);
  void select_colx(int c, int cx);
  void select_rowx(int r, int rx);

  // ---- readout ----
  // 8-bit values (level + 128, clamped to 0..255) of rows r0..r1 and columns
  // c0..c1 with steps rs, cs, column-major from the top-right (east) corner.
  std::vector<uint8_t> scan_areg(Reg a, int r0, int c0, int r1, int c1, int rs = 1, int cs = 1);
  std::vector<uint8_t> scan_areg_8x8(Reg a);       // one PE per 32 x 32 block
  std::vector<uint8_t> scan_areg_mean_8x8(Reg a);  // block means
  // Bit-packed rows r0..r1, ceil(cols / 8) bytes a row, bit k of byte j = col 8j + k.
  std::vector<uint8_t> scan_dreg(Reg d, int r0 = 0, int r1 = -1);
  // Set PEs as events, up to max_num (1..4000). h_dir = 0 scans device
  // columns 0 to cols-1 (east to west), else west to east; v_dir = 0 scans
  // rows top to bottom, else bottom to top. Column-major: each column whole.
  EventScan scan_events(Reg d, int max_num, int h_dir = 0, int v_dir = 0);
  BoundingBox scan_boundingbox(Reg d);
  // An n-bit image from DREG planes, MSB first.
  std::vector<uint16_t> scan_bits(std::span<const Reg> planes_msb_first);

  // ---- state (exact, for tests and tools) ----
  std::vector<float> analog(Reg a) const;        // A..F, NEWS, PIX, IN; rows * cols
  std::vector<uint8_t> digital(Reg d) const;     // 0/1, rows * cols
  void set_analog(Reg a, std::span<const float> v);
  void set_digital(Reg d, std::span<const uint8_t> v);
  float analog_at(Reg a, int r, int c) const;
  bool digital_at(Reg d, int r, int c) const;

  const DeviceProfile& profile() const { return prof_; }
  void reset_profile() { prof_ = {}; }
  // Device time elapsed since construction [us].
  double device_time_us() const { return clock_us_; }

 private:
  // Analog planes are padded with zeros around the array; at(r, c) indexes them.
  float* plane(int i) { return analog_.data() + analog_off_ + static_cast<size_t>(i) * plane_size_; }
  const float* plane(int i) const { return analog_.data() + analog_off_ + static_cast<size_t>(i) * plane_size_; }
  // Index of PE (r, c) in a padded plane (layout in src/exec_analog.hpp).
  size_t at(int r, int c) const { return static_cast<size_t>(r + 1) * static_cast<size_t>(stride_) + kPadLeft + static_cast<size_t>(c); }
  static constexpr int kPadLeft = 16;  // equals detail::kPadLeft
  uint64_t* bits(Reg d) { return digital_.data() + static_cast<size_t>(digital_index(d)) * bits_size_; }
  const uint64_t* bits(Reg d) const { return digital_.data() + static_cast<size_t>(digital_index(d)) * bits_size_; }

  void exec(const Icw& icw);
  static constexpr int kChunkRows = 4;  // rows per chunk of the wavefront executor
  void run_wavefront(const Icw* b, const Icw* e, const Icw* kernel_end);
  // One decoded transfer of the wavefront executor (device.cpp).
  struct WaveSrc {
    int plane = 0, dr = 0;
    long off = 0;
  };
  struct WaveOp {
    bool rpix = false;
    bool where = false;  // FLAG := sum of the sources > 0 (only as a run's last op)
    int nsrc = 0, ndst = 0;
    WaveSrc src[4];
    int dplane[3]{};
    float k = -1.0f;
    // A fused second transfer: y := clamp(k2 * (t + sum src2)).
    bool fused = false, store_first = true;
    bool y_read_ahead = false;  // the first transfer reads y (at this PE or ahead)
    int nsrc2 = 0, dplane2 = 0;
    WaveSrc src2[3];
    float k2 = -1.0f;
    int lag = 0;
    uint64_t noise_id = 0;  // first transfer id of this ICW (noise on)
  };
  std::vector<Icw> wave_icws_;
  std::vector<WaveOp> wave_raw_, wave_ops_;
  void exec_bus(const Icw& icw, float scale);
  void exec_where(const Icw& icw);
  void where_rows(const WaveOp& d, int r_begin, int r_end);  // FLAG rows [r_begin, r_end) of a decoded where()
  void exec_digital(const Icw& icw);
  void exec_dnews(const Icw& icw, bool boundary);
  void exec_prop(bool boundary);
  void exec_blur(const Icw& icw, bool h, bool v);
  void flag_changed();
  void ensure_flag_mask();
  void write_dreg(Reg d, const uint64_t* v);  // honours the R0 mask of R12
  void shifted_from(const uint64_t* src, Dir from, bool boundary, uint64_t* out) const;
  void charge_controller(double us);
  void drive_in(float level);  // IN := level everywhere; the DAC's settling time
  void pattern_plane(int r, int c, int rx, int cx, uint64_t* out) const;
  void rect_plane(int r0, int c0, int r1, int c1, uint64_t* out) const;
  double sum_where(Reg a, const std::vector<uint64_t>& sel) const;
  double global_sum(Reg a, const char* fn, double cost_us, const std::vector<uint64_t>& sel);
  void check_analog_readable(Reg a, const char* fn) const;
  void check_dreg(Reg d, const char* fn, bool writable) const;

  DeviceOptions o_;
  int stride_ = 0;
  size_t plane_size_ = 0;   // padded analog plane
  int wpr_ = 0;             // 64-bit words per digital row
  size_t bits_size_ = 0;
  uint64_t last_mask_ = 0;  // valid bits of a row's last word
  std::vector<float> analog_;      // 9 padded planes: A..F, NEWS, PIX, IN
  size_t analog_off_ = 0;          // start of plane 0 in analog_: 64-byte aligned (an offset, so copies stay valid)
  std::vector<uint64_t> digital_;  // 16 packed planes: R0..R12, FLAG, SELECT, RECT
  std::vector<int32_t> flag_mask_; // padded, -1 where FLAG = 1 (border: -1)
  bool flag_all_ = true;
  bool flag_mask_stale_ = false;   // flag_mask_ lags FLAG until a gated write needs it
  std::vector<uint64_t> scratch_, scratch2_;
  std::vector<float> row_tmp_;
  NoiseModel noise_;
  DeviceProfile prof_;
  double clock_us_ = 0;
};

// Stored analog plane index of a register: A..F, NEWS 0..6, PIX 7, IN 8.
int analog_plane_of(Reg r);
inline constexpr int kStoredAnalogPlanes = 9;

}  // namespace fpsp
