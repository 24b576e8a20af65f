// The median of a run's per-frame host times in bounded memory (issue 7,
// long runs): a 10-minute sequence at 300 FPS has 180,000 frames, and a
// vector of every time per stage grows with the run.
//
// Exact (eval::stats_of's median: the mean of the two middle values for an
// even count) up to kExact values, which covers every sequence of the suite.
// Beyond, all values are counted in log-spaced bins kBinRatio wide over
// [kLo, kHi] microseconds and the median is the geometric centre of the bin
// of the middle rank: relative error below 0.05 % (times below kLo count in
// the first bin, above kHi in the last). The times are measurements (they
// differ from run to run), so the approximation changes no result.
// Units: microseconds.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "eval/metrics.hpp"

namespace pipeline {

class TimingMedian {
 public:
  static constexpr size_t kExact = size_t{1} << 15;  // values kept as they are (256 KB)
  static constexpr double kLo = 1e-3, kHi = 1e9;      // us, span of the bins
  static constexpr double kBinRatio = 1.001;          // upper / lower edge of a bin

  void add(double us) {
    ++n_;
    if (bins_.empty()) {
      exact_.push_back(us);
      if (exact_.size() <= kExact) return;
      bins_.assign(bin_count(), 0);  // from here on only counts
      for (double v : exact_) ++bins_[bin_of(v)];
      std::vector<double>().swap(exact_);
      return;
    }
    ++bins_[bin_of(us)];
  }

  size_t count() const { return n_; }

  double median() const {
    if (bins_.empty()) return eval::stats_of(exact_).median;
    const size_t rank = n_ / 2;  // 0-based: the upper middle value
    size_t seen = 0;
    for (size_t i = 0; i < bins_.size(); ++i) {
      seen += bins_[i];
      if (seen > rank) return kLo * std::pow(kBinRatio, static_cast<double>(i) + 0.5);
    }
    return kHi;
  }

 private:
  static size_t bin_count() { return static_cast<size_t>(std::ceil(std::log(kHi / kLo) / std::log(kBinRatio))); }
  size_t bin_of(double us) const {  // bins_ sized
    if (!(us > kLo)) return 0;  // NaN too
    const double k = std::floor(std::log(us / kLo) / std::log(kBinRatio));
    const size_t last = bins_.size() - 1;
    return k >= static_cast<double>(last) ? last : static_cast<size_t>(k);
  }

  std::vector<double> exact_;
  std::vector<uint32_t> bins_;  // empty while exact
  size_t n_ = 0;
};

}  // namespace pipeline
