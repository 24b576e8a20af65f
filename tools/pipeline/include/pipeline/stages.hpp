// The sensor side of the pipeline and the loop that runs it beside the host
// side (issue 6, "Speed": the whole pipeline at 300 FPS on a 2-core machine;
// docs/performance.md).
//
// The sensor side is what a real system has on the camera: the source (a
// renderer or an image reader) and the focal plane, here the emulated
// SCAMP-5 running the BIT-VO front end. Its output depends on the frames
// alone, never on the host's state, so it can run ahead of the host: the
// source and the front end each on a thread of their own, the host side
// (BIT-VO, the filter) on the calling thread, consuming the readouts in frame
// order. So a run's results are the same bit for bit pipelined or not (a
// test checks it), and a frame costs the slowest stage, not the sum.
//
// Conventions: timestamps int64_t ns; times in microseconds of host
// (steady-clock) time.
#pragma once

#include <cstddef>
#include <functional>
#include <string>

#include "dataset/camera.hpp"
#include "fpsp/device.hpp"
#include "kernels/front_end.hpp"
#include "pipeline/source.hpp"
#include "readout/sensor_frame.hpp"

namespace pipeline {

// One frame as the sensor side hands it to the host side.
struct SensedFrame {
  SourceFrame source;             // stamp, IMU samples, truth; the image is released once sensed
  readout::SensorFrame readout;   // all the host may see of the image
  double frontend_us = 0;         // host time of the emulated front end
  double source_us = 0;           // host time of the source (rendering or reading the image)
};

// The emulated focal plane running the BIT-VO front end on a source's frames.
class SensorStage {
 public:
  // noise: the emulator's noise preset ("off" or "device"); throws
  // std::invalid_argument for bad options (FrontEndOptions::validate, the preset).
  SensorStage(const dataset::PinholeRadTan& camera, const kernels::FrontEndOptions& o, const std::string& noise);
  // Runs the front end on f.image and moves f into out (the image cleared).
  void sense(SourceFrame&& f, SensedFrame* out);

 private:
  kernels::FrontEnd fe_;
  fpsp::Device dev_;
  fpsp::Image8 img_;
};

struct StageLoopOptions {
  // The source and the sensor stage each on a thread of their own, each at
  // most queue_frames frames ahead of the next stage; false: everything on
  // the calling thread, frame after frame (each stage's time undisturbed).
  bool pipelined = true;
  size_t queue_frames = 4;  // frames, >= 1, per queue (memory: ~75 KB a frame)
  void validate() const;    // throws std::invalid_argument naming the field
};

// Pulls every frame of src through sensor and hands it to consume, in frame
// order, on the calling thread. An exception from the source, the sensor or
// consume stops the loop (the sensor thread is joined) and propagates.
// src and sensor must not be used elsewhere during the call.
void for_each_sensed(FrameSource& src, SensorStage& sensor, const StageLoopOptions& o,
                     const std::function<void(SensedFrame&)>& consume);

}  // namespace pipeline
