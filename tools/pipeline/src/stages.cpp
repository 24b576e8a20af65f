#include "pipeline/stages.hpp"

#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <utility>

#include "fpsp/noise.hpp"

namespace pipeline {

namespace {

fpsp::DeviceOptions device_for(const dataset::PinholeRadTan& camera, const std::string& noise) {
  fpsp::DeviceOptions d;
  d.rows = camera.height;
  d.cols = camera.width;
  d.noise = fpsp::NoiseOptions::preset(noise);
  return d;
}

// Frames from one thread to the next, at most `depth` waiting. close() ends
// the stream (after the last frame, or with the error that stopped it);
// cancel() tells the producer to stop early (the consumer failed).
template <class T>
class FrameQueue {
 public:
  explicit FrameQueue(size_t depth) : depth_(depth) {}
  // False if cancelled: the frame is dropped and the producer should stop.
  bool push(T&& f) {
    std::unique_lock lock(m_);
    room_.wait(lock, [&] { return cancelled_ || q_.size() < depth_; });
    if (cancelled_) return false;
    q_.push_back(std::move(f));
    ready_.notify_one();
    return true;
  }
  // False once the stream is closed and drained.
  bool pop(T* f) {
    std::unique_lock lock(m_);
    ready_.wait(lock, [&] { return closed_ || !q_.empty(); });
    if (q_.empty()) return false;
    *f = std::move(q_.front());
    q_.pop_front();
    room_.notify_one();
    return true;
  }
  void close(std::exception_ptr error) {
    std::lock_guard lock(m_);
    closed_ = true;
    error_ = std::move(error);
    ready_.notify_all();
  }
  void cancel() {
    std::lock_guard lock(m_);
    cancelled_ = true;
    room_.notify_all();
  }
  std::exception_ptr error() {
    std::lock_guard lock(m_);
    return error_;
  }

 private:
  std::mutex m_;
  std::condition_variable ready_, room_;
  std::deque<T> q_;
  size_t depth_;
  bool closed_ = false, cancelled_ = false;
  std::exception_ptr error_;
};

// A thread that runs `produce(push)` into `out`, push returning false once
// the consumer has cancelled; the stream is closed with the error that
// stopped it, if any. `upstream` (may be null) is cancelled when this stage
// stops early, and its error, if it ended with one, is passed on.
template <class T, class Upstream, class Produce>
std::thread stage_thread(FrameQueue<T>& out, FrameQueue<Upstream>* upstream, Produce produce) {
  return std::thread([&out, upstream, produce]() mutable {
    std::exception_ptr error;
    try {
      produce([&](T&& f) { return out.push(std::move(f)); });
    } catch (...) {
      error = std::current_exception();
    }
    if (upstream) {
      upstream->cancel();  // a no-op if it ran to its end
      if (!error) error = upstream->error();
    }
    out.close(error);
  });
}

double us_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
}

// The source's next frame, timed; false at its end.
bool timed_next(FrameSource& src, SourceFrame& sf, double* us) {
  const auto t0 = std::chrono::steady_clock::now();
  if (!src.next(sf)) return false;
  *us = us_since(t0);
  return true;
}

struct TimedFrame {
  SourceFrame f;
  double source_us = 0;
};

}  // namespace

SensorStage::SensorStage(const dataset::PinholeRadTan& camera, const kernels::FrontEndOptions& o, const std::string& noise)
    : fe_(o), dev_(device_for(camera, noise)) {}

void SensorStage::sense(SourceFrame&& f, SensedFrame* out) {
  img_.rows = f.image.rows;
  img_.cols = f.image.cols;
  img_.data = std::move(f.image.data);  // the image is the front end's from here on
  f.image = dataset::GreyImage{};
  const auto t0 = std::chrono::steady_clock::now();
  out->readout = fe_.process(dev_, img_, f.t_ns);
  out->frontend_us = us_since(t0);
  out->source = std::move(f);
}

void StageLoopOptions::validate() const {
  if (queue_frames < 1) throw std::invalid_argument("StageLoopOptions: queue_frames must be >= 1");
}

void for_each_sensed(FrameSource& src, SensorStage& sensor, const StageLoopOptions& o,
                     const std::function<void(SensedFrame&)>& consume) {
  o.validate();
  SensedFrame f;
  if (!o.pipelined) {
    SourceFrame sf;
    double source_us = 0;
    while (timed_next(src, sf, &source_us)) {
      sensor.sense(std::move(sf), &f);
      f.source_us = source_us;
      consume(f);
    }
    return;
  }
  FrameQueue<TimedFrame> sources(o.queue_frames);
  FrameQueue<SensedFrame> sensed(o.queue_frames);
  std::thread source_thread = stage_thread(sources, static_cast<FrameQueue<int>*>(nullptr), [&](auto push) {
    TimedFrame t;
    while (timed_next(src, t.f, &t.source_us))
      if (!push(std::move(t))) return;
  });
  std::thread sensor_thread = stage_thread(sensed, &sources, [&](auto push) {
    TimedFrame t;
    SensedFrame out;
    while (sources.pop(&t)) {
      sensor.sense(std::move(t.f), &out);
      out.source_us = t.source_us;
      if (!push(std::move(out))) return;
    }
  });
  auto join = [&] {
    sensor_thread.join();
    source_thread.join();
  };
  try {
    while (sensed.pop(&f)) consume(f);
  } catch (...) {
    sensed.cancel();
    join();
    throw;
  }
  join();
  if (std::exception_ptr e = sensed.error()) std::rethrow_exception(e);
}

}  // namespace pipeline
