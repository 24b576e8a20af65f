// Renderer of the sequence simulator (issue 4): 8-bit grey images of a box
// room of six textured planes, by ray casting every pixel.
//
// - The room is the axis-aligned box [x_min, x_max] x [y_min, y_max] x [z_min, z_max]
//   in the world frame (default 6 m x 6 m x 3 m, floor at z = 0); the camera must be inside.
// - Textures are procedural (seeded, deterministic): each wall is cut into
//   0.5 m tiles, each either a checkerboard (squares of 5, 10 or 20 cm, random
//   contrast) or random grey discs (blobs) on a random grey. They are baked once
//   into texel grids (1 cm texels, 3x3 supersampled, so edges are anti-aliased)
//   and looked up with bilinear filtering.
// - Image textures (optional, TextureOptions::images): each wall is also cut
//   into square "posters" of poster_size_m; a seeded share of them shows one
//   of the given grey images, stretched over the poster and baked with the
//   same 3x3 supersampling (bilinear in the image). With no images the
//   procedural texture is exactly the one of the texture seed alone.
// - Each pixel's ray (precomputed from the camera, distortion included, via
//   PinholeRadTan::unproject) is intersected with the box; the nearest exit
//   plane is the visible wall. Rows run in parallel with OpenMP.
// - On CPUs with AVX2 eight pixels are shaded at a time (texels fetched by
//   gathers). That path does the scalar loop's float operations in the same
//   order, without fused multiply-adds, so its images are the same bit for
//   bit; render_reference() is the scalar loop, for tests.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <vector>

#include "dataset/camera.hpp"
#include "eval/trajectory.hpp"

namespace sim {

// The seed paper's sensor: 256x256, fx 257.27, fy 258.00, cx 127.44, cy 128.17, no distortion.
dataset::PinholeRadTan default_camera();

// Camera in IMU (body): default translation (0.006, 0.04, 0.07) m, identity rotation.
struct CameraExtrinsics {
  Eigen::Vector3d p_b_c = Eigen::Vector3d(0.006, 0.04, 0.07);
  Eigen::Quaterniond q_b_c = Eigen::Quaterniond::Identity();
};
// T_w_c = T_w_b * T_b_c (the pose's p_w_b / q_w_b fields then hold the camera's).
eval::Pose camera_pose(const eval::Pose& T_w_b, const CameraExtrinsics& ext = {});

struct Room {
  double x_min = -3.0, x_max = 3.0, y_min = -3.0, y_max = 3.0, z_min = 0.0, z_max = 3.0;  // m
};

enum class Wall { XMin = 0, XMax, YMin, YMax, ZMin, ZMax, None };

struct TextureOptions {
  uint64_t seed = 1;                        // procedural tiles and poster placement
  std::vector<dataset::GreyImage> images;   // real image textures (any size >= 2x2); none: procedural only
  double image_share = 0.5;                 // share of posters showing an image, in [0, 1]
  double poster_size_m = 1.0;               // m, side of a poster cell on the walls, > 0
  void validate() const;                    // throws std::invalid_argument naming the field
};

class Renderer {
 public:
  explicit Renderer(const Room& room = {}, const dataset::PinholeRadTan& cam = default_camera(), uint64_t texture_seed = 1);
  Renderer(const Room& room, const dataset::PinholeRadTan& cam, const TextureOptions& textures);

  // The image seen from camera pose T_w_c. Throws std::invalid_argument if
  // the camera is not strictly inside the room.
  dataset::GreyImage render(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c) const;
  dataset::GreyImage render(const eval::Pose& T_w_c) const { return render(T_w_c.p_w_b, T_w_c.q_w_b); }
  // Into an existing image (resized if needed; no allocation when already sized).
  void render(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, dataset::GreyImage& out) const;
  // The same image from the plain per-pixel loop, whatever the CPU.
  void render_reference(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, dataset::GreyImage& out) const;

  // Adds weight * intensity (0..255, unclamped, unrounded) of the view from
  // T_w_c to acc (resized to width * height and zeroed if its size differs):
  // the building block of motion blur (sim/sequence.hpp).
  void accumulate(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, float weight, std::vector<float>& acc) const;

  // The wall hit by the ray o + t d (world frame, o inside the room), and t.
  Wall trace(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t_hit = nullptr) const;
  // The wall seen at pixel (u, v) from T_w_c.
  Wall wall_at_pixel(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, const Eigen::Vector2d& uv) const;

  const dataset::PinholeRadTan& camera() const { return cam_; }
  const Room& room() const { return room_; }

 private:
  void render_into(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, bool vector_path,
                   dataset::GreyImage& out) const;
  template <class Store>
  void shade(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, bool vector_path, Store store) const;
  struct Texture {
    int w = 0, h = 0;
    size_t offset = 0;  // of texel (0, 0) in texels_; row-major, rows along the wall's second coordinate
  };
  Room room_;
  dataset::PinholeRadTan cam_;
  std::vector<float> ray_x_, ray_y_;  // per pixel, camera frame, the ray (x, y, 1)
  std::vector<float> texels_;         // grey 0..255, the six walls one after the other
  std::array<Texture, 6> tex_;
};

}  // namespace sim
