#include "sim/render.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <stdexcept>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace sim {
namespace {

constexpr double kTexel = 0.01;  // m
constexpr double kTile = 0.5;    // m

uint8_t to_grey(float g) { return static_cast<uint8_t>(std::clamp(g + 0.5f, 0.0f, 255.0f)); }

struct Disc {
  double x = 0, y = 0, r = 0, g = 0;
};
struct Tile {
  int type = 0;  // 0 checker, 1 blobs
  double square = 0.1, lo = 0, hi = 0, bg = 0;
  std::vector<Disc> discs;
};

// Bilinear sample of a grey image at (x, y) in [0, 1]^2 (corners at the
// outer pixel centres).
double sample_image(const dataset::GreyImage& im, double x, double y) {
  const double fx = std::clamp(x, 0.0, 1.0) * (im.cols - 1), fy = std::clamp(y, 0.0, 1.0) * (im.rows - 1);
  const int ix = std::min(static_cast<int>(fx), im.cols - 2), iy = std::min(static_cast<int>(fy), im.rows - 2);
  const double ax = fx - ix, ay = fy - iy;
  const double top = im.at(iy, ix) + ax * (im.at(iy, ix + 1) - im.at(iy, ix));
  const double bot = im.at(iy + 1, ix) + ax * (im.at(iy + 1, ix + 1) - im.at(iy + 1, ix));
  return top + ay * (bot - top);
}

// One wall's texture, U x V metres: procedural tiles from `rng`, and posters
// (image index per poster_size cell, -1 for none) drawn from `poster_rng`.
std::vector<float> bake(double U, double V, int w, int h, std::mt19937_64& rng, const TextureOptions& to,
                        std::mt19937_64& poster_rng) {
  const int tu = static_cast<int>(std::ceil(U / kTile)), tv = static_cast<int>(std::ceil(V / kTile));
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  std::vector<Tile> tiles(static_cast<size_t>(tu) * static_cast<size_t>(tv));
  const double squares[3] = {0.05, 0.1, 0.2};
  for (Tile& t : tiles) {
    t.type = uni(rng) < 0.65 ? 0 : 1;
    t.square = squares[std::min(2, static_cast<int>(uni(rng) * 3.0))];
    t.lo = 15.0 + 85.0 * uni(rng);
    t.hi = 150.0 + 90.0 * uni(rng);
    t.bg = 40.0 + 170.0 * uni(rng);
    const int nd = 4 + static_cast<int>(uni(rng) * 5.0);
    for (int i = 0; i < nd; ++i) {
      Disc d;
      d.r = 0.03 + 0.09 * uni(rng);
      d.x = d.r + (kTile - 2 * d.r) * uni(rng);
      d.y = d.r + (kTile - 2 * d.r) * uni(rng);
      d.g = 255.0 * uni(rng);
      t.discs.push_back(d);
    }
  }
  const double P = to.poster_size_m;
  const int pu = static_cast<int>(std::ceil(U / P)), pv = static_cast<int>(std::ceil(V / P));
  std::vector<int> poster(static_cast<size_t>(pu) * static_cast<size_t>(pv), -1);
  if (!to.images.empty())
    for (int& idx : poster)
      if (uni(poster_rng) < to.image_share)
        idx = std::min(static_cast<int>(to.images.size()) - 1, static_cast<int>(uni(poster_rng) * to.images.size()));
  auto f = [&](double u, double v) {
    if (!to.images.empty()) {
      const int cu = std::clamp(static_cast<int>(std::floor(u / P)), 0, pu - 1);
      const int cv = std::clamp(static_cast<int>(std::floor(v / P)), 0, pv - 1);
      const int idx = poster[static_cast<size_t>(cv) * static_cast<size_t>(pu) + static_cast<size_t>(cu)];
      // Image rows run down the wall (v grows upwards on walls, so flip).
      if (idx >= 0) return sample_image(to.images[static_cast<size_t>(idx)], u / P - cu, 1.0 - (v / P - cv));
    }
    const int iu = std::clamp(static_cast<int>(std::floor(u / kTile)), 0, tu - 1);
    const int iv = std::clamp(static_cast<int>(std::floor(v / kTile)), 0, tv - 1);
    const Tile& t = tiles[static_cast<size_t>(iv) * static_cast<size_t>(tu) + static_cast<size_t>(iu)];
    const double lu = u - iu * kTile, lv = v - iv * kTile;
    if (t.type == 0) {
      const long a = static_cast<long>(std::floor(lu / t.square)) + static_cast<long>(std::floor(lv / t.square));
      return (a & 1) ? t.hi : t.lo;
    }
    double g = t.bg;
    for (const Disc& d : t.discs)
      if ((lu - d.x) * (lu - d.x) + (lv - d.y) * (lv - d.y) < d.r * d.r) g = d.g;
    return g;
  };
  std::vector<float> out(static_cast<size_t>(w) * static_cast<size_t>(h));
#pragma omp parallel for schedule(static)
  for (int j = 0; j < h; ++j)
    for (int i = 0; i < w; ++i) {
      double s = 0;
      for (int b = 0; b < 3; ++b)
        for (int a = 0; a < 3; ++a) s += f((i + (a + 0.5) / 3.0) * kTexel, (j + (b + 0.5) / 3.0) * kTexel);
      out[static_cast<size_t>(j) * static_cast<size_t>(w) + static_cast<size_t>(i)] = static_cast<float>(s / 9.0);
    }
  return out;
}

}  // namespace

dataset::PinholeRadTan default_camera() { return dataset::seed_sensor_camera(); }

eval::Pose camera_pose(const eval::Pose& T_w_b, const CameraExtrinsics& ext) {
  eval::Pose c;
  c.t_ns = T_w_b.t_ns;
  c.p_w_b = T_w_b.p_w_b + T_w_b.q_w_b * ext.p_b_c;
  c.q_w_b = (T_w_b.q_w_b * ext.q_b_c).normalized();
  return c;
}

void TextureOptions::validate() const {
  if (!(image_share >= 0 && image_share <= 1)) throw std::invalid_argument("TextureOptions: image_share must be in [0, 1]");
  if (!(poster_size_m > 0) || !std::isfinite(poster_size_m))
    throw std::invalid_argument("TextureOptions: poster_size_m must be > 0");
  for (size_t i = 0; i < images.size(); ++i)
    if (images[i].rows < 2 || images[i].cols < 2 ||
        images[i].data.size() != static_cast<size_t>(images[i].rows) * static_cast<size_t>(images[i].cols))
      throw std::invalid_argument("TextureOptions: images[" + std::to_string(i) + "] must be a grey image of at least 2x2");
}

Renderer::Renderer(const Room& room, const dataset::PinholeRadTan& cam, uint64_t texture_seed)
    : Renderer(room, cam, TextureOptions{texture_seed, {}, 0.5, 1.0}) {}

Renderer::Renderer(const Room& room, const dataset::PinholeRadTan& cam, const TextureOptions& textures) : room_(room), cam_(cam) {
  textures.validate();
  if (!(room.x_max > room.x_min && room.y_max > room.y_min && room.z_max > room.z_min))
    throw std::invalid_argument("sim::Renderer: empty room");
  if (cam.width <= 0 || cam.height <= 0) throw std::invalid_argument("sim::Renderer: bad camera size");
  const size_t n = static_cast<size_t>(cam.width) * static_cast<size_t>(cam.height);
  ray_x_.resize(n);
  ray_y_.resize(n);
  for (int r = 0; r < cam.height; ++r)
    for (int c = 0; c < cam.width; ++c) {
      const Eigen::Vector3d d = cam.unproject(Eigen::Vector2d(c, r));  // z = 1
      const size_t i = static_cast<size_t>(r) * static_cast<size_t>(cam.width) + static_cast<size_t>(c);
      ray_x_[i] = static_cast<float>(d.x());
      ray_y_[i] = static_cast<float>(d.y());
    }
  std::mt19937_64 rng(textures.seed);
  // A separate stream for posters keeps the procedural texture of a seed unchanged.
  std::mt19937_64 poster_rng(textures.seed ^ 0x9e3779b97f4a7c15ULL);
  const double X = room.x_max - room.x_min, Y = room.y_max - room.y_min, Z = room.z_max - room.z_min;
  const double dims[6][2] = {{Y, Z}, {Y, Z}, {X, Z}, {X, Z}, {X, Y}, {X, Y}};
  for (int k = 0; k < 6; ++k) {
    Texture& t = tex_[static_cast<size_t>(k)];
    t.w = static_cast<int>(std::ceil(dims[k][0] / kTexel));
    t.h = static_cast<int>(std::ceil(dims[k][1] / kTexel));
    t.offset = texels_.size();
    const std::vector<float> v = bake(dims[k][0], dims[k][1], t.w, t.h, rng, textures, poster_rng);
    texels_.insert(texels_.end(), v.begin(), v.end());
  }
  // The vector path indexes texels with 32-bit integers.
  if (texels_.size() > static_cast<size_t>(std::numeric_limits<int32_t>::max()))
    throw std::invalid_argument("sim::Renderer: the room's textures exceed 2^31 texels");
}

Wall Renderer::trace(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t_hit) const {
  const double lo[3] = {room_.x_min, room_.y_min, room_.z_min}, hi[3] = {room_.x_max, room_.y_max, room_.z_max};
  double best = INFINITY;
  Wall w = Wall::None;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-15) continue;
    const double t = ((d[a] > 0 ? hi[a] : lo[a]) - o[a]) / d[a];
    if (t >= 0 && t < best) {
      best = t;
      w = static_cast<Wall>(2 * a + (d[a] > 0 ? 1 : 0));
    }
  }
  if (t_hit) *t_hit = best;
  return w;
}

Wall Renderer::wall_at_pixel(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, const Eigen::Vector2d& uv) const {
  return trace(p_w_c, q_w_c * cam_.unproject(uv));
}

dataset::GreyImage Renderer::render(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c) const {
  dataset::GreyImage img;
  render(p_w_c, q_w_c, img);
  return img;
}

namespace {

// What one shade() call needs, flat, for the scalar and the vector loop.
struct ShadeSetup {
  float R[3][3];
  float o[3], lo[3], hi[3];
  float inv_texel;
  const float *ray_x, *ray_y, *texels;
  int w[6];
  int32_t offset[6];
  float u_max[6], v_max[6];  // the largest texel coordinate the bilinear lookup may start from
};

// Texture coordinates (u, v) of each wall: the axes other than its normal.
constexpr int kU[3] = {1, 0, 0}, kV[3] = {2, 2, 1};

// Pixel idx: the nearest exit plane of its ray and the bilinear texel there.
// The vector loop below does these operations in this order.
float shade_pixel(const ShadeSetup& k, size_t idx) {
  const float rx = k.ray_x[idx], ry = k.ray_y[idx];
  float d[3];
  for (int i = 0; i < 3; ++i) d[i] = k.R[i][0] * rx + k.R[i][1] * ry + k.R[i][2];
  float best = 3.0e38f;
  int axis = 0, side = 0;
  for (int a = 0; a < 3; ++a) {
    if (std::fabs(d[a]) < 1e-12f) continue;
    const int s = d[a] > 0 ? 1 : 0;
    const float t = ((s ? k.hi[a] : k.lo[a]) - k.o[a]) / d[a];
    if (t < best) {
      best = t;
      axis = a;
      side = s;
    }
  }
  const int wall = 2 * axis + side, au = kU[axis], av = kV[axis];
  float fu = (k.o[au] + best * d[au] - k.lo[au]) * k.inv_texel - 0.5f;
  float fv = (k.o[av] + best * d[av] - k.lo[av]) * k.inv_texel - 0.5f;
  fu = std::clamp(fu, 0.0f, k.u_max[wall]);
  fv = std::clamp(fv, 0.0f, k.v_max[wall]);
  const int iu = static_cast<int>(fu), iv = static_cast<int>(fv);
  const float au_ = fu - static_cast<float>(iu), av_ = fv - static_cast<float>(iv);
  const float* p = k.texels + k.offset[wall] + iv * k.w[wall] + iu;
  const float top = p[0] + au_ * (p[1] - p[0]);
  const float bot = p[k.w[wall]] + au_ * (p[k.w[wall] + 1] - p[k.w[wall]]);
  return top + av_ * (bot - top);
}

#if defined(__GNUC__) && defined(__x86_64__)
#define SIM_HAVE_AVX2_PATH 1
// target("avx2") leaves FMA off, so no multiply-add is fused (the file is
// also built with -ffp-contract=off).
#define SIM_AVX2 __attribute__((target("avx2")))
// yes where `when` is set, no elsewhere.
SIM_AVX2 inline __m256 pick(__m256 when, float yes, float no) {
  return _mm256_blendv_ps(_mm256_set1_ps(no), _mm256_set1_ps(yes), when);
}
// v[wall] in each lane (wall in 0..5).
SIM_AVX2 inline __m256 per_wall(const float* v, __m256i wall) {
  return _mm256_permutevar8x32_ps(_mm256_setr_ps(v[0], v[1], v[2], v[3], v[4], v[5], 0, 0), wall);
}
SIM_AVX2 inline __m256i per_wall(const int32_t* v, __m256i wall) {
  return _mm256_permutevar8x32_epi32(_mm256_setr_epi32(v[0], v[1], v[2], v[3], v[4], v[5], 0, 0), wall);
}

// Pixels [idx, idx + 8) as shade_pixel computes them; min/max give
// std::clamp's result as no value is NaN.
SIM_AVX2 void shade8_avx2(const ShadeSetup& k, size_t idx, float* g) {
  const __m256 rx = _mm256_loadu_ps(k.ray_x + idx), ry = _mm256_loadu_ps(k.ray_y + idx);
  __m256 d[3];
  for (int i = 0; i < 3; ++i)
    d[i] = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(_mm256_set1_ps(k.R[i][0]), rx), _mm256_mul_ps(_mm256_set1_ps(k.R[i][1]), ry)),
                         _mm256_set1_ps(k.R[i][2]));
  const __m256 zero = _mm256_setzero_ps(), abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  __m256 best = _mm256_set1_ps(3.0e38f);
  __m256i axis = _mm256_setzero_si256(), side = _mm256_setzero_si256();
  for (int a = 0; a < 3; ++a) {
    const __m256 valid = _mm256_cmp_ps(_mm256_and_ps(d[a], abs_mask), _mm256_set1_ps(1e-12f), _CMP_GE_OQ);
    const __m256 pos = _mm256_cmp_ps(d[a], zero, _CMP_GT_OQ);
    const __m256 bound = _mm256_blendv_ps(_mm256_set1_ps(k.lo[a]), _mm256_set1_ps(k.hi[a]), pos);
    const __m256 t = _mm256_div_ps(_mm256_sub_ps(bound, _mm256_set1_ps(k.o[a])), d[a]);
    const __m256 take = _mm256_and_ps(valid, _mm256_cmp_ps(t, best, _CMP_LT_OQ));
    best = _mm256_blendv_ps(best, t, take);
    const __m256i take_i = _mm256_castps_si256(take);
    axis = _mm256_blendv_epi8(axis, _mm256_set1_epi32(a), take_i);
    side = _mm256_blendv_epi8(side, _mm256_and_si256(_mm256_castps_si256(pos), _mm256_set1_epi32(1)), take_i);
  }
  const __m256i wall = _mm256_add_epi32(_mm256_add_epi32(axis, axis), side);
  const __m256 is0 = _mm256_castsi256_ps(_mm256_cmpeq_epi32(axis, _mm256_setzero_si256()));
  const __m256 is2 = _mm256_castsi256_ps(_mm256_cmpeq_epi32(axis, _mm256_set1_epi32(2)));
  // u is axis 1 on the x walls and axis 0 otherwise; v is axis 1 on the z walls and axis 2 otherwise.
  const __m256 du = _mm256_blendv_ps(d[0], d[1], is0), dv = _mm256_blendv_ps(d[2], d[1], is2);
  const __m256 ou = pick(is0, k.o[1], k.o[0]), lou = pick(is0, k.lo[1], k.lo[0]);
  const __m256 ov = pick(is2, k.o[1], k.o[2]), lov = pick(is2, k.lo[1], k.lo[2]);
  const __m256 inv = _mm256_set1_ps(k.inv_texel), half = _mm256_set1_ps(0.5f);
  __m256 fu = _mm256_sub_ps(_mm256_mul_ps(_mm256_sub_ps(_mm256_add_ps(ou, _mm256_mul_ps(best, du)), lou), inv), half);
  __m256 fv = _mm256_sub_ps(_mm256_mul_ps(_mm256_sub_ps(_mm256_add_ps(ov, _mm256_mul_ps(best, dv)), lov), inv), half);
  fu = _mm256_min_ps(_mm256_max_ps(fu, zero), per_wall(k.u_max, wall));
  fv = _mm256_min_ps(_mm256_max_ps(fv, zero), per_wall(k.v_max, wall));
  const __m256i iu = _mm256_cvttps_epi32(fu), iv = _mm256_cvttps_epi32(fv);
  const __m256 au_ = _mm256_sub_ps(fu, _mm256_cvtepi32_ps(iu)), av_ = _mm256_sub_ps(fv, _mm256_cvtepi32_ps(iv));
  const __m256i w = per_wall(k.w, wall);
  const __m256i p = _mm256_add_epi32(_mm256_add_epi32(per_wall(k.offset, wall), _mm256_mullo_epi32(iv, w)), iu);
  const __m256 p00 = _mm256_i32gather_ps(k.texels, p, 4), p01 = _mm256_i32gather_ps(k.texels + 1, p, 4);
  const __m256i pw = _mm256_add_epi32(p, w);
  const __m256 p10 = _mm256_i32gather_ps(k.texels, pw, 4), p11 = _mm256_i32gather_ps(k.texels + 1, pw, 4);
  const __m256 top = _mm256_add_ps(p00, _mm256_mul_ps(au_, _mm256_sub_ps(p01, p00)));
  const __m256 bot = _mm256_add_ps(p10, _mm256_mul_ps(au_, _mm256_sub_ps(p11, p10)));
  _mm256_storeu_ps(g, _mm256_add_ps(top, _mm256_mul_ps(av_, _mm256_sub_ps(bot, top))));
}
#endif

bool cpu_has_avx2() {
#ifdef SIM_HAVE_AVX2_PATH
  return __builtin_cpu_supports("avx2");
#else
  return false;
#endif
}

}  // namespace

void Renderer::render(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, dataset::GreyImage& out) const {
  render_into(p_w_c, q_w_c, cpu_has_avx2(), out);
}

void Renderer::render_reference(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, dataset::GreyImage& out) const {
  render_into(p_w_c, q_w_c, false, out);
}

void Renderer::render_into(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, bool vector_path,
                           dataset::GreyImage& out) const {
  out.rows = cam_.height;
  out.cols = cam_.width;
  out.data.resize(static_cast<size_t>(cam_.width) * static_cast<size_t>(cam_.height));
  uint8_t* dst = out.data.data();
  shade(p_w_c, q_w_c, vector_path, [dst](size_t idx, float g) { dst[idx] = to_grey(g); });
}

void Renderer::accumulate(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, float weight,
                          std::vector<float>& acc) const {
  const size_t n = static_cast<size_t>(cam_.width) * static_cast<size_t>(cam_.height);
  if (acc.size() != n) acc.assign(n, 0.0f);
  float* a = acc.data();
  shade(p_w_c, q_w_c, cpu_has_avx2(), [a, weight](size_t idx, float g) { a[idx] += weight * g; });
}

template <class Store>
void Renderer::shade(const Eigen::Vector3d& p_w_c, const Eigen::Quaterniond& q_w_c, bool vector_path, Store store) const {
  if (!(p_w_c.x() > room_.x_min && p_w_c.x() < room_.x_max && p_w_c.y() > room_.y_min && p_w_c.y() < room_.y_max &&
        p_w_c.z() > room_.z_min && p_w_c.z() < room_.z_max))
    throw std::invalid_argument("sim::Renderer::render: the camera is not inside the room");
  const int W = cam_.width, H = cam_.height;
  ShadeSetup k;
  const Eigen::Matrix3f R = q_w_c.normalized().toRotationMatrix().cast<float>();
  const double lo[3] = {room_.x_min, room_.y_min, room_.z_min}, hi[3] = {room_.x_max, room_.y_max, room_.z_max};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) k.R[i][j] = R(i, j);
    k.o[i] = static_cast<float>(p_w_c[i]);
    k.lo[i] = static_cast<float>(lo[i]);
    k.hi[i] = static_cast<float>(hi[i]);
  }
  k.inv_texel = static_cast<float>(1.0 / kTexel);
  k.ray_x = ray_x_.data();
  k.ray_y = ray_y_.data();
  k.texels = texels_.data();
  for (size_t t = 0; t < 6; ++t) {
    k.w[t] = tex_[t].w;
    k.offset[t] = static_cast<int32_t>(tex_[t].offset);
    k.u_max[t] = static_cast<float>(tex_[t].w) - 1.001f;
    k.v_max[t] = static_cast<float>(tex_[t].h) - 1.001f;
  }
#ifndef SIM_HAVE_AVX2_PATH
  (void)vector_path;
#endif
#pragma omp parallel for schedule(static)
  for (int r = 0; r < H; ++r) {
    const size_t row = static_cast<size_t>(r) * static_cast<size_t>(W);
    int c = 0;
#ifdef SIM_HAVE_AVX2_PATH
    if (vector_path)
      for (; c + 8 <= W; c += 8) {
        float g[8];
        shade8_avx2(k, row + static_cast<size_t>(c), g);
        for (int i = 0; i < 8; ++i) store(row + static_cast<size_t>(c + i), g[i]);
      }
#endif
    for (; c < W; ++c) store(row + static_cast<size_t>(c), shade_pixel(k, row + static_cast<size_t>(c)));
  }
}

}  // namespace sim
