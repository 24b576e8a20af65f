// The pipelined loop of tools/pipeline (pipeline/stages.hpp): the source and
// the emulated front end on threads of their own must hand the host side
// exactly what the one-thread loop does, in order, and errors on any side
// must stop every thread and reach the caller.
#include <catch2/catch.hpp>

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "dataset/camera.hpp"
#include "pipeline/stages.hpp"

namespace {

// Bright 8x8 squares on a dark ground, moving one pixel east a frame: each
// square's corners are FAST corners. Frame `throw_at` throws; frame
// `bad_size_at` has an image the sensor cannot expose.
class SquaresSource final : public pipeline::FrameSource {
 public:
  explicit SquaresSource(size_t frames, std::optional<size_t> throw_at = {}, std::optional<size_t> bad_size_at = {})
      : frames_(frames), throw_at_(throw_at), bad_size_at_(bad_size_at) {}
  bool next(pipeline::SourceFrame& f) override {
    if (served_ == throw_at_) throw std::runtime_error("squares: frame " + std::to_string(served_) + " is unreadable");
    if (served_ >= frames_) return false;
    const int n = served_ == bad_size_at_ ? 128 : 256;
    f.t_ns = static_cast<int64_t>(served_ + 1) * 3'333'333;
    f.image.rows = f.image.cols = n;
    f.image.data.assign(static_cast<size_t>(n) * static_cast<size_t>(n), 30);
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) {
        const int u = x + 40 - static_cast<int>(served_), v = y;
        if (u >= 0 && (u % 24) < 8 && (v % 24) >= 8 && (v % 24) < 16) f.image.data[static_cast<size_t>(y * n + x)] = 220;
      }
    f.imu.clear();
    f.imu_next.reset();
    f.gt_T_w_c.reset();
    ++served_;
    return true;
  }
  size_t size() const override { return frames_; }
  dataset::PinholeRadTan camera() const override { return dataset::seed_sensor_camera(); }
  std::string name() const override { return "squares"; }
  std::optional<pipeline::ImuInfo> imu() const override { return std::nullopt; }
  size_t served() const { return served_; }  // read only after the loop (its threads are joined)

 private:
  size_t frames_;
  std::optional<size_t> throw_at_, bad_size_at_;
  size_t served_ = 0;
};

struct Seen {
  int64_t t_ns = 0;
  std::vector<readout::Corner> corners;
  std::vector<uint8_t> edges;
  bool image_released = false;
  double source_us = 0, frontend_us = 0;
};

std::vector<Seen> run(SquaresSource& src, bool pipelined, size_t queue_frames = 4) {
  pipeline::SensorStage sensor(src.camera(), kernels::FrontEndOptions{}, "off");
  pipeline::StageLoopOptions o;
  o.pipelined = pipelined;
  o.queue_frames = queue_frames;
  std::vector<Seen> seen;
  pipeline::for_each_sensed(src, sensor, o, [&](pipeline::SensedFrame& f) {
    seen.push_back({f.source.t_ns, f.readout.corners, f.readout.edges, f.source.image.data.empty(), f.source_us,
                    f.frontend_us});
  });
  return seen;
}

}  // namespace

TEST_CASE("stages: pipelined, every frame reaches the host in order with the one-thread loop's readout",
          "[pipeline][stages]") {
  for (const size_t queue : {size_t{1}, size_t{4}}) {
    SquaresSource one(24), piped(24);
    const std::vector<Seen> a = run(one, false), b = run(piped, true, queue);
    INFO("queue_frames " << queue);
    REQUIRE(a.size() == 24);
    REQUIRE(b.size() == a.size());
    for (size_t i = 0; i < a.size(); ++i) {
      INFO("frame " << i);
      CHECK(b[i].t_ns == static_cast<int64_t>(i + 1) * 3'333'333);
      CHECK(a[i].t_ns == b[i].t_ns);
      CHECK(a[i].corners.size() > 20);  // the squares' corners: a comparison with substance
      CHECK(a[i].corners == b[i].corners);
      CHECK(a[i].edges == b[i].edges);
      CHECK(b[i].image_released);
      CHECK(b[i].source_us > 0);
      CHECK(b[i].frontend_us > 0);
    }
    CHECK(a[1].corners != a[0].corners);  // the squares move: frames are not all alike
  }
}

TEST_CASE("stages: an error of the source reaches the caller after the frames before it", "[pipeline][stages]") {
  for (const bool pipelined : {false, true}) {
    INFO("pipelined " << pipelined);
    SquaresSource src(20, 5);
    std::vector<int64_t> stamps;
    pipeline::SensorStage sensor(src.camera(), kernels::FrontEndOptions{}, "off");
    pipeline::StageLoopOptions o;
    o.pipelined = pipelined;
    CHECK_THROWS_WITH(pipeline::for_each_sensed(src, sensor, o,
                                                [&](pipeline::SensedFrame& f) { stamps.push_back(f.source.t_ns); }),
                      Catch::Contains("frame 5 is unreadable"));
    CHECK(stamps.size() == 5);
  }
}

TEST_CASE("stages: an error of the sensor side reaches the caller and stops the source", "[pipeline][stages]") {
  for (const bool pipelined : {false, true}) {
    INFO("pipelined " << pipelined);
    SquaresSource src(400, std::nullopt, 3);
    size_t consumed = 0;
    pipeline::SensorStage sensor(src.camera(), kernels::FrontEndOptions{}, "off");
    pipeline::StageLoopOptions o;
    o.pipelined = pipelined;
    CHECK_THROWS_AS(pipeline::for_each_sensed(src, sensor, o, [&](pipeline::SensedFrame&) { ++consumed; }),
                    std::invalid_argument);
    CHECK(consumed == 3);
    // The source runs at most its queue and one frame in hand past the failed frame.
    CHECK(src.served() <= 4 + o.queue_frames + 1);
  }
}

TEST_CASE("stages: an error of the host side stops the source and the sensor", "[pipeline][stages]") {
  for (const bool pipelined : {false, true}) {
    INFO("pipelined " << pipelined);
    SquaresSource src(400);
    size_t consumed = 0;
    pipeline::SensorStage sensor(src.camera(), kernels::FrontEndOptions{}, "off");
    pipeline::StageLoopOptions o;
    o.pipelined = pipelined;
    CHECK_THROWS_WITH(pipeline::for_each_sensed(src, sensor, o,
                                                [&](pipeline::SensedFrame&) {
                                                  if (++consumed == 3) throw std::runtime_error("host failed");
                                                }),
                      "host failed");
    CHECK(consumed == 3);
    // Ahead of the host by at most two queues and a frame in each thread's hands.
    CHECK(src.served() <= 3 + 2 * (o.queue_frames + 1));
    if (!pipelined) CHECK(src.served() == 3);
  }
}

TEST_CASE("stages: bad options are refused by name", "[pipeline][stages]") {
  pipeline::StageLoopOptions o;
  o.queue_frames = 0;
  CHECK_THROWS_WITH(o.validate(), Catch::Contains("queue_frames"));
  CHECK_THROWS_WITH(pipeline::SensorStage(dataset::seed_sensor_camera(), kernels::FrontEndOptions{}, "loud"),
                    Catch::Contains("noise"));
}
