#include "mosaic/canvas.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

#include <fcntl.h>
#include <unistd.h>

#include <Eigen/LU>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/files.h"
#include "mosaic/tile_device.h"

namespace aeromosaic {

const char* to_string(BlendMode mode) {
  switch (mode) {
    case BlendMode::Overwrite: return "overwrite";
    case BlendMode::Nadir: return "nadir";
    default: return "feather";
  }
}

BlendMode blend_mode_from_string(const std::string& name) {
  for (BlendMode m : {BlendMode::Overwrite, BlendMode::Feather, BlendMode::Nadir})
    if (name == to_string(m)) return m;
  throw std::invalid_argument("unknown blend mode \"" + name + "\" (overwrite, feather or nadir)");
}

void validate(const CanvasOptions& o) {
  if (o.tile_size < 16 || o.tile_size > 4096)
    throw std::invalid_argument("tile size " + std::to_string(o.tile_size) + " is outside [16, 4096]");
  if (!(o.vignetting >= -0.9f && o.vignetting <= 2.f))
    throw std::invalid_argument("vignetting " + std::to_string(o.vignetting) + " is outside [-0.9, 2]");
}

void prepare_row(const WarpParams& p, const std::int16_t* xy, const std::uint16_t* frac, int n, int w, int h,
                 std::uint8_t* sample, float* a) {
  for (int i = 0; i < n; ++i) {
    // The point map_row() mapped: its top-left tap and 1/32 px fraction.
    const long long qx = 32LL * xy[2 * i] + (frac[i] & 31), qy = 32LL * xy[2 * i + 1] + (frac[i] >> 5);
    prepare_sample(p, qx, qy, w, h, sample + 3 * i, a[i]);
  }
}

void blend_row(std::uint8_t* colour, float* weight, const std::uint8_t* sample, const float* a, int n, BlendMode mode) {
  const bool overwrite = mode == BlendMode::Overwrite, nadir = mode == BlendMode::Nadir;
  int x = 0;
  // Where 128-bit vectors divide as IEEE does (x86-64's SSE2, AArch64's
  // NEON; 32-bit NEON only estimates a quotient).
#if CV_SIMD128 && CV_SIMD128_64F
  using namespace cv;
  const v_float32x4 half = v_setall_f32(0.5f), zero = v_setzero_f32(), one = v_setall_f32(1.f);
  const v_float32x4 least = v_setall_f32(1e-3f), most = v_setall_f32(1e6f), band = v_setall_f32(kSeamBand);
  const v_float32x4 all = v_reinterpret_as_f32(v_setall_s32(-1));
  for (; x + 16 <= n; x += 16) {
    v_uint8x16 c[3], s[3];
    v_load_deinterleave(colour + 3 * x, c[0], c[1], c[2]);
    v_load_deinterleave(sample + 3 * x, s[0], s[1], s[2]);
    // Per pixel: the sample's share (1 where the tile pixel is empty or
    // overwritten), the new weight, and whether the sample counts at all.
    v_float32x4 share[4];
    v_int32x4 use[4];
    for (int q = 0; q < 4; ++q) {
      const v_float32x4 aq = v_load(a + x + 4 * q), wq = v_load(weight + x + 4 * q);
      const v_float32x4 counts = aq >= half;
      const v_float32x4 fresh = overwrite ? all : (wq <= zero);
      // Nadir: the clamped share of the score's lead; feather: a / (a + w).
      const v_float32x4 mixed = nadir ? v_min(v_max(half + (aq - wq) / band, zero), one) : aq / (aq + wq);
      const v_float32x4 kept = nadir ? v_max(wq, aq) : v_min(wq + aq, most);
      share[q] = v_select(fresh, one, mixed);
      v_store(weight + x + 4 * q, v_select(counts, v_select(fresh, v_max(aq, least), kept), wq));
      use[q] = v_reinterpret_as_s32(counts);
    }
    const v_uint8x16 use8 = v_reinterpret_as_u8(v_pack(v_pack(use[0], use[1]), v_pack(use[2], use[3])));
    for (int ch = 0; ch < 3; ++ch) {
      v_uint16x8 c16[2], s16[2];
      v_expand(c[ch], c16[0], c16[1]);
      v_expand(s[ch], s16[0], s16[1]);
      v_int32x4 r[4];
      for (int h = 0; h < 2; ++h) {
        v_uint32x4 c32[2], s32[2];
        v_expand(c16[h], c32[0], c32[1]);
        v_expand(s16[h], s32[0], s32[1]);
        for (int j = 0; j < 2; ++j) {
          const v_float32x4 cf = v_cvt_f32(v_reinterpret_as_s32(c32[j]));
          const v_float32x4 sf = v_cvt_f32(v_reinterpret_as_s32(s32[j]));
          // A share of 1 gives the sample exactly; rounding to nearest even
          // is rintf's in the default rounding mode.
          r[2 * h + j] = v_round(cf + share[2 * h + j] * (sf - cf));
        }
      }
      c[ch] = v_select(use8, v_pack_u(v_pack(r[0], r[1]), v_pack(r[2], r[3])), c[ch]);
    }
    v_store_interleave(colour + 3 * x, c[0], c[1], c[2]);
  }
#endif
  for (; x < n; ++x) blend_pixel(colour + 3 * x, weight[x], sample + 3 * x, a[x], mode);
}

bool map_row(const double* m, int x, int y, int n, int w, int h, std::int16_t* xy, std::uint16_t* a, float* weight) {
  int i = 0;
  bool counts = false;
#if CV_SIMD128 && CV_SIMD128_64F
  using namespace cv;
  // The terms of the row's y once; per pixel (m[0] x + m[1] y) + m[2], in
  // warp_point()'s order, so the sums round as its do.
  const v_float64x2 m0 = v_setall_f64(m[0]), m3 = v_setall_f64(m[3]), m6 = v_setall_f64(m[6]);
  const v_float64x2 m1y = v_setall_f64(m[1] * y), m4y = v_setall_f64(m[4] * y), m7y = v_setall_f64(m[7] * y);
  const v_float64x2 m2 = v_setall_f64(m[2]), m5 = v_setall_f64(m[5]), m8 = v_setall_f64(m[8]);
  const v_float64x2 zero = v_setzero_f64(), q32 = v_setall_f64(32.0), lo = v_setall_f64(-32.0),
                    wq = v_setall_f64(32.0 * w), hq32 = v_setall_f64(32.0 * h), off = v_setall_f64(-64.0);
  const v_int32x4 i31 = v_setall_s32(31);
  const v_float32x4 one = v_setall_f32(1.f), two = v_setall_f32(2.f), inv32 = v_setall_f32(1.f / 32.f),
                    fzero = v_setzero_f32(), half = v_setall_f32(0.5f), wf = v_setall_f32(float(w)),
                    hf = v_setall_f32(float(h));
  const bool flat = m[6] == 0.0;
  const v_float64x2 flat_z = v_setall_f64(0.0 * x + m[7] * y + m[8]), flat_k = q32 / flat_z;
  v_float32x4 most = fzero;
  for (; i + 8 <= n; i += 8) {
    v_int32x4 qx[2], qy[2];
    for (int hq = 0; hq < 2; ++hq) {
      v_float64x2 px[2], py[2];
      for (int d = 0; d < 2; ++d) {
        const int xi = x + i + 4 * hq + 2 * d;
        const v_float64x2 X = v_float64x2(double(xi), double(xi + 1));
        // Z the same along the row where m[6] is 0 (affine maps: the
        // default similarity model's): one division a row.
        const v_float64x2 Z = flat ? flat_z : (m6 * X + m7y) + m8;
        const v_float64x2 k = flat ? flat_k : q32 / Z;
        const v_float64x2 sx = ((m0 * X + m1y) + m2) * k, sy = ((m3 * X + m4y) + m5) * k;
        // No point: a point two pixels outside, whose taps all weigh 0.
        const v_float64x2 in = (Z > zero) & (sx > lo) & (sy > lo) & (sx < wq) & (sy < hq32);
        px[d] = v_select(in, sx, off);
        py[d] = v_select(in, sy, off);
      }
      qx[hq] = v_round(px[0], px[1]);
      qy[hq] = v_round(py[0], py[1]);
    }
    v_int32x4 packed[2], index[2];
    for (int hq = 0; hq < 2; ++hq) {
      const v_int32x4 x0 = qx[hq] >> 5, y0 = qy[hq] >> 5, fxi = qx[hq] & i31, fyi = qy[hq] & i31;
      // (x0, y0) as two int16 in one int32, x first (little-endian).
      packed[hq] = (x0 & v_setall_s32(0xffff)) | (y0 << 16);
      index[hq] = (fyi << 5) | fxi;
      const v_float32x4 fx = v_cvt_f32(fxi) * inv32, fy = v_cvt_f32(fyi) * inv32;
      const v_float32x4 w4[4] = {(one - fx) * (one - fy), fx * (one - fy), (one - fx) * fy, fx * fy};
      // feather_weight() of a tap as max(0, min(g(x), g(y))), g(t) = min(t + 1, side - t) per axis
      // (at most 0 outside the frame), in floats: small integers, exact.
      const v_float32x4 xf = v_cvt_f32(x0), yf = v_cvt_f32(y0);
      const v_float32x4 gx[2] = {v_min(xf + one, wf - xf), v_min(xf + two, wf - one - xf)};
      const v_float32x4 gy[2] = {v_min(yf + one, hf - yf), v_min(yf + two, hf - one - yf)};
      v_float32x4 sum = fzero;
      for (int k = 0; k < 4; ++k) sum = sum + w4[k] * v_max(fzero, v_min(gx[k & 1], gy[k >> 1]));
      v_store(weight + i + 4 * hq, sum);
      most = v_max(most, sum);
    }
    v_store(reinterpret_cast<std::int32_t*>(xy + 2 * i), packed[0]);
    v_store(reinterpret_cast<std::int32_t*>(xy + 2 * i + 8), packed[1]);
    v_store(a + i, v_pack_u(index[0], index[1]));
  }
  counts = v_check_any(most >= half);
#endif
  for (; i < n; ++i) {
    long long qx, qy;
    if (!warp_point(m, x + i, y, w, h, qx, qy)) qx = qy = -64;
    int x0, y0;
    float w4[4];
    bilinear_taps(qx, qy, x0, y0, w4);
    xy[2 * i] = std::int16_t(x0);
    xy[2 * i + 1] = std::int16_t(y0);
    a[i] = std::uint16_t(((qy & 31) << 5) | (qx & 31));
    weight[i] = feather_sample(x0, y0, w4, w, h);
    counts = counts || weight[i] >= 0.5f;
  }
  return counts;
}

WorldRect WorldRect::united(const WorldRect& o) const {
  if (o.empty()) return *this;
  if (empty()) return o;
  return {std::min(x0, o.x0), std::min(y0, o.y0), std::max(x1, o.x1), std::max(y1, o.y1)};
}

namespace {

// Where a frame can give weight, in world px: bilinear sampling with a
// constant 0 border weighs the source points in (-1, width) x (-1, height),
// the frame grown by one pixel, here shrunk by a hair so that a pixel
// centre on its edge does not count. Its corners mapped by H (q) and their
// bounding box; false where a corner lies behind the camera.
struct Reach {
  double qx[4], qy[4];
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
};

bool frame_reach(const Eigen::Matrix3d& H, int width, int height, Reach& r) {
  constexpr double e = 1e-6;
  const double cx[4] = {-1 + e, width - e, width - e, -1 + e};
  const double cy[4] = {-1 + e, -1 + e, height - e, height - e};
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d q = H * Eigen::Vector3d(cx[i], cy[i], 1.0);
    if (q.z() <= 1e-9 || !q.allFinite()) return false;
    r.qx[i] = q.x() / q.z();
    r.qy[i] = q.y() / q.z();
    r.x0 = std::min(r.x0, r.qx[i]);
    r.x1 = std::max(r.x1, r.qx[i]);
    r.y0 = std::min(r.y0, r.qy[i]);
    r.y1 = std::max(r.y1, r.qy[i]);
  }
  return true;
}

}  // namespace

namespace {

// Asks for the cache line at `p` ahead of its use (a hint: any address).
// Loops over the tile list ask for the tile kPrefetchAhead places on.
constexpr std::size_t kPrefetchAhead = 8;
inline void prefetch(const void* p) {
#if defined(__GNUC__)
  __builtin_prefetch(p);
#else
  (void)p;
#endif
}

// Halvings of a tile side down to 2 px (16 px tiles: 1/2, 1/4, 1/8).
int mip_levels_for(int tile_size, int most) {
  int levels = 0;
  while (levels < most && (tile_size >> (levels + 1)) >= 2) ++levels;
  return levels;
}

}  // namespace

Canvas::Canvas(const CanvasOptions& options)
    : options_(options), mip_levels_(mip_levels_for(options.tile_size, kMaxMipLevels)) {
  validate(options_);
  if (resolve(options_.backend) == Backend::Cuda)
    device_ = make_cuda_tile_device(options_.tile_size, options_.device_memory_limit);
}

Canvas::Canvas(const CanvasOptions& options, std::unique_ptr<TileDevice> device)
    : options_(options), mip_levels_(mip_levels_for(options.tile_size, kMaxMipLevels)), device_(std::move(device)) {
  validate(options_);
  if (!device_) throw std::invalid_argument("no tile device");
}

Canvas::~Canvas() {
  if (spill_fd_ >= 0) ::close(spill_fd_);
}

std::size_t Canvas::device_bytes() const {
  return device_ ? std::size_t(device_->allocated()) * device_->bytes_per_tile() : 0;
}

std::size_t Canvas::tile_bytes() const {
  const std::size_t px = static_cast<std::size_t>(options_.tile_size) * options_.tile_size;
  return px * (3 + sizeof(float));
}

int Canvas::mip_level(double scale) const {
  int level = 0;
  while (level < mip_levels_ && scale * double(2 << level) <= 1.0) ++level;
  return level;
}

std::size_t Canvas::mip_bytes(int from_level) const {
  std::size_t bytes = 0;
  for (int l = from_level; l <= mip_levels_; ++l) {
    const std::size_t side = static_cast<std::size_t>(options_.tile_size >> l);
    bytes += side * side * 3;
  }
  return bytes;
}

std::size_t Canvas::thumb_bytes() const { return mip_bytes(kThumbLevel); }

std::size_t Canvas::resident_bytes() const { return tile_bytes() + mip_bytes(1); }

std::size_t Canvas::memory_bytes() const { return resident_ * resident_bytes() + spilled_ * thumb_bytes(); }

// The next preview level of a tile's colour: half the side, each pixel the
// mean of 2 x 2.
void Canvas::halve(const cv::Mat& from, cv::Mat& to) {
  cv::resize(from, to, cv::Size(from.cols / 2, from.rows / 2), 0, 0, cv::INTER_AREA);
}

// Brings the tile's previews up to `level` (1 .. mip_levels_), each from the
// one before (the first from the tile), INTER_AREA halving each time. The
// levels made already are remade inside the stale rectangle only: a 2 x 2
// mean does not depend on the pixels around it, so the part of a level
// over whole pixels of it is what halving the whole gives there.
void Canvas::refresh_mips(const Tile& t, int level) const {
  if (t.stale.empty()) {
    for (int l = t.mips_fresh; l < level; ++l) halve(l == 0 ? t.color : t.mips[l - 1], t.mips[l]);
    t.mips_fresh = std::max(t.mips_fresh, level);
    return;
  }
  const int kept = std::min(t.mips_fresh, level);
  for (int l = 1; l <= kept; ++l) {
    // The stale rectangle at level l, out to whole pixels, from twice it at l - 1.
    const int x0 = t.stale.x >> l, y0 = t.stale.y >> l;
    const int x1 = (t.stale.br().x + (1 << l) - 1) >> l, y1 = (t.stale.br().y + (1 << l) - 1) >> l;
    const cv::Mat& from = l == 1 ? t.color : t.mips[l - 2];
    cv::Mat to = t.mips[l - 1](cv::Rect(x0, y0, x1 - x0, y1 - y0));
    halve(from(cv::Rect(2 * x0, 2 * y0, 2 * (x1 - x0), 2 * (y1 - y0))), to);
  }
  for (int l = kept; l < level; ++l) halve(l == 0 ? t.color : t.mips[l - 1], t.mips[l]);
  // Levels made past `level` stay older inside the rectangle: remade whole when needed.
  t.mips_fresh = level;
  t.stale = cv::Rect();
}

void Canvas::drop_mips(Tile& t, bool keep_thumbs) {
  for (int l = 0; l < (keep_thumbs ? kThumbLevel - 1 : kMaxMipLevels); ++l) t.mips[l].release();
  t.mips_fresh = 0;
  t.stale = cv::Rect();
}

// Writes a resident tile to its slot of the spill file and frees its pixels.
void Canvas::spill(Tile& t) {
  if (spill_fd_ < 0) {
    const std::string dir = options_.spill_dir.empty() ? temp_folder() : options_.spill_dir;
    std::string name = dir + "/.aeromosaic-spill-XXXXXX";
    spill_fd_ = ::mkstemp(name.data());
    if (spill_fd_ < 0)
      throw std::runtime_error("cannot create a mosaic spill file in " + dir + ": " + std::strerror(errno));
    ::unlink(name.c_str());  // gone with the process, whatever happens
  }
  if (t.slot < 0) t.slot = slots_++;
  const std::size_t cbytes = t.color.total() * t.color.elemSize(), wbytes = t.weight.total() * t.weight.elemSize();
  const off_t at = static_cast<off_t>(t.slot) * static_cast<off_t>(tile_bytes());
  if (::pwrite(spill_fd_, t.color.data, cbytes, at) != static_cast<ssize_t>(cbytes) ||
      ::pwrite(spill_fd_, t.weight.data, wbytes, at + static_cast<off_t>(cbytes)) != static_cast<ssize_t>(wbytes))
    throw std::runtime_error(std::string("cannot spill mosaic tiles to disk: ") + std::strerror(errno ? errno : ENOSPC));
  refresh_mips(t, mip_levels_);  // those from kThumbLevel on stay
  t.color.release();
  t.weight.release();
  drop_mips(t, true);
  --resident_;
  ++spilled_;
  ++spilled_total_;
}

void Canvas::load(const Tile& t, cv::Mat& color, cv::Mat& weight) const {
  color.create(options_.tile_size, options_.tile_size, CV_8UC3);
  weight.create(options_.tile_size, options_.tile_size, CV_32FC1);
  const std::size_t cbytes = color.total() * color.elemSize(), wbytes = weight.total() * weight.elemSize();
  const off_t at = static_cast<off_t>(t.slot) * static_cast<off_t>(tile_bytes());
  if (::pread(spill_fd_, color.data, cbytes, at) != static_cast<ssize_t>(cbytes) ||
      ::pread(spill_fd_, weight.data, wbytes, at + static_cast<off_t>(cbytes)) != static_cast<ssize_t>(wbytes))
    throw std::runtime_error(std::string("cannot read a spilled mosaic tile back: ") + std::strerror(errno ? errno : EIO));
}

void Canvas::pixels(const Tile& t, const cv::Mat*& color, const cv::Mat*& weight) const {
  if (!t.color.empty()) {
    color = &t.color;
    weight = &t.weight;
    return;
  }
  if (t.device_slot >= 0) {
    read_color_.create(options_.tile_size, options_.tile_size, CV_8UC3);
    read_weight_.create(options_.tile_size, options_.tile_size, CV_32FC1);
    device_->download(t.device_slot, {read_color_.data, read_weight_.ptr<float>()});
  } else {
    load(t, read_color_, read_weight_);
  }
  color = &read_color_;
  weight = &read_weight_;
}

// Spills least recently used resident tiles until one more fits.
template <typename Eligible>
Canvas::Tile* Canvas::least_recently_used(Eligible eligible) {
  Tile* oldest = nullptr;
  for (std::size_t i = 0; i < listed_.size(); ++i) {
    if (i + kPrefetchAhead < listed_.size()) prefetch(listed_[i + kPrefetchAhead].second);
    Tile& t = *listed_[i].second;
    if (eligible(t) && (!oldest || t.used < oldest->used)) oldest = &t;
  }
  return oldest;
}

void Canvas::make_room(const Tile* keep, WarpStats& stats) {
  while (resident_ > 0 && memory_bytes() + resident_bytes() > options_.memory_limit) {
    Tile* victim = least_recently_used([keep](const Tile& t) { return &t != keep && !t.color.empty(); });
    if (!victim) break;
    spill(*victim);
    ++stats.tiles_spilled;
  }
}

Canvas::Tile& Canvas::add_tile(std::int64_t key) {
  Tile& t = tiles_[key];
  listed_.emplace_back(key, &t);  // a map's elements stay where they are
  return t;
}

Canvas::Tile* Canvas::tile(std::int64_t tx, std::int64_t ty, WarpStats& stats) {
  auto it = tiles_.find(tile_key(tx, ty));
  Tile* t = it == tiles_.end() ? nullptr : &it->second;
  if (t && !t->color.empty()) {
    t->used = clock_;
    return t;
  }
  make_room(t, stats);
  if (!t) {
    t = &add_tile(tile_key(tx, ty));
    t->color = cv::Mat::zeros(options_.tile_size, options_.tile_size, CV_8UC3);
    t->weight = cv::Mat::zeros(options_.tile_size, options_.tile_size, CV_32FC1);
    ++stats.tiles_created;
  } else {
    load(*t, t->color, t->weight);
    drop_mips(*t, false);
    --spilled_;
    ++stats.tiles_loaded;
  }
  ++resident_;
  t->used = clock_;
  return t;
}

bool Canvas::takes(FrameLayout layout) const { return device_ || layout == FrameLayout::Bgr; }
bool Canvas::takes_device_memory() const { return device_ && device_->takes_device_memory(); }

WarpStats Canvas::warp(const cv::Mat& bgr, const Eigen::Matrix3d& H, const float* gain) {
  CV_Assert(bgr.type() == CV_8UC3);
  return warp(bgr_frame(bgr.data, bgr.step, bgr.cols, bgr.rows), H, gain);
}

bool Canvas::placeable(const FrameView& frame, const Eigen::Matrix3d& H, double box[4]) const {
  if (!takes(frame.layout))
    throw std::invalid_argument("the CPU mosaic canvas takes BGR frames only (the CUDA one converts grey and YUV)");
  if (frame.on_device && !takes_device_memory())
    throw std::invalid_argument("this mosaic canvas reads frames in host memory only (the CUDA one reads device memory)");
  if (frame.width <= 0 || frame.height <= 0) return false;
  // Frame corners in world coordinates give the tiles to visit.
  double minx = 1e300, miny = 1e300, maxx = -1e300, maxy = -1e300;
  const double cx[4] = {0, double(frame.width), double(frame.width), 0};
  const double cy[4] = {0, 0, double(frame.height), double(frame.height)};
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d q = H * Eigen::Vector3d(cx[i], cy[i], 1.0);
    if (q.z() <= 1e-9 || !q.allFinite()) return false;  // not a valid placement
    minx = std::min(minx, q.x() / q.z());
    maxx = std::max(maxx, q.x() / q.z());
    miny = std::min(miny, q.y() / q.z());
    maxy = std::max(maxy, q.y() / q.z());
  }
  const std::int64_t T = options_.tile_size;
  // A frame this large is a broken transform; tile indices must fit 32 bits.
  const double reach = double(T) * double(std::int64_t(1) << 30);
  if (maxx - minx > 1e6 || maxy - miny > 1e6 || std::abs(minx) > reach || std::abs(maxx) > reach ||
      std::abs(miny) > reach || std::abs(maxy) > reach)
    return false;
  box[0] = minx;
  box[1] = miny;
  box[2] = maxx;
  box[3] = maxy;
  return true;
}

WarpStats Canvas::warp(const FrameView& frame, const Eigen::Matrix3d& H, const float* gain) {
  WarpStats stats;
  double box[4];
  if (!placeable(frame, H, box)) return stats;
  ++clock_;
  WarpParams p;
  p.blend = options_.blend;
  p.vignetting = options_.vignetting;
  if (gain) std::copy(gain, gain + 3, p.gain);
  if (device_)
    warp_on_device(frame, H, p, stats);
  else
    warp_on_host(frame, H, p, stats);
  if (stats.tiles_touched > 0) {
    stats.covered = WorldRect{static_cast<std::int64_t>(std::floor(box[0])), static_cast<std::int64_t>(std::floor(box[1])),
                              static_cast<std::int64_t>(std::ceil(box[2])), static_cast<std::int64_t>(std::ceil(box[3]))};
    covered_ = covered_.united(stats.covered);
  }
  return stats;
}

namespace {

// Whether the convex quadrilateral (qx, qy) meets the rectangle [x0, x1] x
// [y0, y1] that its bounding box already overlaps: no edge of the quad
// separates them (separating axis theorem).
bool quad_meets_rect(const double qx[4], const double qy[4], double x0, double y0, double x1, double y1) {
  const double rx[4] = {x0, x1, x1, x0}, ry[4] = {y0, y0, y1, y1};
  for (int i = 0; i < 4; ++i) {
    const int j = (i + 1) % 4;
    const double nx = qy[j] - qy[i], ny = qx[i] - qx[j];
    double qmin = 1e300, qmax = -1e300, rmin = 1e300, rmax = -1e300;
    for (int k = 0; k < 4; ++k) {
      qmin = std::min(qmin, nx * qx[k] + ny * qy[k]);
      qmax = std::max(qmax, nx * qx[k] + ny * qy[k]);
      rmin = std::min(rmin, nx * rx[k] + ny * ry[k]);
      rmax = std::max(rmax, nx * rx[k] + ny * ry[k]);
    }
    if (qmax < rmin || rmax < qmin) return false;
  }
  return true;
}

// A tile a frame reaches: its indices, tile px -> frame px (row-major),
// and the tile's pixels [x0, x1) x [y0, y1) inside the reach's box.
struct ReachedTile {
  std::int64_t tx, ty;
  double to_frame[9];
  int x0, y0, x1, y1;
};

// The tiles where a frame can give weight: those whose pixel centres the
// quad of the frame grown by one pixel meets (frame_reach()). None where
// the grown frame crosses the horizon.
std::vector<ReachedTile> reached_tiles(const Eigen::Matrix3d& H, int width, int height, std::int64_t T) {
  std::vector<ReachedTile> out;
  Reach r;
  if (!frame_reach(H, width, height, r)) return out;
  const Eigen::Matrix3d Hinv = H.inverse();
  const std::int64_t tx0 = floor_div_i64(static_cast<std::int64_t>(std::floor(r.x0)), T);
  const std::int64_t ty0 = floor_div_i64(static_cast<std::int64_t>(std::floor(r.y0)), T);
  const std::int64_t tx1 = floor_div_i64(static_cast<std::int64_t>(std::floor(r.x1)), T);
  const std::int64_t ty1 = floor_div_i64(static_cast<std::int64_t>(std::floor(r.y1)), T);
  for (std::int64_t ty = ty0; ty <= ty1; ++ty) {
    for (std::int64_t tx = tx0; tx <= tx1; ++tx) {
      const double X0 = double(tx * T), Y0 = double(ty * T);
      if (r.x1 < X0 || r.x0 > X0 + double(T - 1) || r.y1 < Y0 || r.y0 > Y0 + double(T - 1)) continue;
      if (!quad_meets_rect(r.qx, r.qy, X0, Y0, X0 + double(T - 1), Y0 + double(T - 1))) continue;
      ReachedTile t;
      t.tx = tx;
      t.ty = ty;
      // Tile px -> frame px: H^-1 after moving tile px to world px.
      Eigen::Matrix3d shift = Eigen::Matrix3d::Identity();
      shift(0, 2) = X0;
      shift(1, 2) = Y0;
      const Eigen::Matrix3d M = Hinv * shift;
      for (int i = 0; i < 9; ++i) t.to_frame[i] = M(i / 3, i % 3);
      t.x0 = int(std::clamp(std::floor(r.x0) - X0, 0.0, double(T)));
      t.x1 = int(std::clamp(std::ceil(r.x1) + 1.0 - X0, 0.0, double(T)));
      t.y0 = int(std::clamp(std::floor(r.y0) - Y0, 0.0, double(T)));
      t.y1 = int(std::clamp(std::ceil(r.y1) + 1.0 - Y0, 0.0, double(T)));
      if (t.x1 > t.x0 && t.y1 > t.y0) out.push_back(t);
    }
  }
  return out;
}

}  // namespace

// On the host: each reached tile's part in bands of rows on OpenCV's
// threads; a band is mapped as warp_pixel() maps it (map_row()), the
// frame's colour remapped there (cv::remap's fixed-point bilinear
// sampling, as cv::warpPerspective samples) and blended. Each pixel on its
// own: the same pixels whatever the split.
void Canvas::warp_on_host(const FrameView& frame, const Eigen::Matrix3d& H, const WarpParams& p, WarpStats& stats) {
  const cv::Mat bgr(frame.height, frame.width, CV_8UC3, const_cast<std::uint8_t*>(frame.plane[0]), frame.pitch[0]);
  const bool prepare = p.corrects() || p.blend == BlendMode::Nadir;
  constexpr int kBand = 8;
  const int T = options_.tile_size;
  // Scratch of a whole tile, made once: a part uses its top-left.
  scratch_xy_.create(T, T, CV_16SC2);
  scratch_a_.create(T, T, CV_16UC1);
  scratch_w_.create(T, T, CV_32FC1);
  scratch_bgr_.create(T, T, CV_8UC3);
  for (const ReachedTile& r : reached_tiles(H, frame.width, frame.height, T)) {
    Tile* t = tile(r.tx, r.ty, stats);
    ++stats.tiles_touched;
    mark_drawn(tile_key(r.tx, r.ty), *t);
    const int width = r.x1 - r.x0, rows = r.y1 - r.y0;
    cv::parallel_for_(
        cv::Range(0, rows),
        [&](const cv::Range& range) {
          for (int y = range.start; y < range.end; y += kBand) {
            const int n = std::min(kBand, range.end - y);
            bool counts = false;
            for (int j = y; j < y + n; ++j)
              counts |= map_row(r.to_frame, r.x0, r.y0 + j, width, frame.width, frame.height,
                                scratch_xy_.ptr<std::int16_t>(j), scratch_a_.ptr<std::uint16_t>(j),
                                scratch_w_.ptr<float>(j));
            if (!counts) continue;
            const cv::Rect band(0, y, width, n);
            cv::Mat sampled = scratch_bgr_(band);
            cv::remap(bgr, sampled, scratch_xy_(band), scratch_a_(band), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                      cv::Scalar());
            for (int j = y; j < y + n; ++j) {
              if (prepare)
                prepare_row(p, scratch_xy_.ptr<std::int16_t>(j), scratch_a_.ptr<std::uint16_t>(j), width, frame.width,
                            frame.height, scratch_bgr_.ptr<std::uint8_t>(j), scratch_w_.ptr<float>(j));
              blend_row(t->color.ptr<std::uint8_t>(r.y0 + j) + 3 * r.x0, t->weight.ptr<float>(r.y0 + j) + r.x0,
                        scratch_bgr_.ptr<std::uint8_t>(j), scratch_w_.ptr<float>(j), width, p.blend);
            }
          }
        },
        double(rows) / kBand);
    // The part drawn: its previews are remade there only.
    const cv::Rect drawn(r.x0, r.y0, width, rows);
    t->stale = t->stale.empty() ? drawn : (t->stale | drawn);
  }
}

// With a tile device: the tiles the frame reaches are found on the host,
// brought to the device, and drawn in one launch.
void Canvas::warp_on_device(const FrameView& frame, const Eigen::Matrix3d& H, const WarpParams& p, WarpStats& stats) {
  std::vector<TileDevice::WarpJob> jobs;
  for (const ReachedTile& r : reached_tiles(H, frame.width, frame.height, options_.tile_size)) {
    if (jobs.size() >= std::size_t(device_->capacity()))
      throw std::runtime_error("a frame reaches more mosaic tiles than the device memory limit holds (" +
                               std::to_string(device_->capacity()) + " of " + std::to_string(options_.tile_size) +
                               " px): raise the device memory limit or the tile size");
    Tile* t = device_tile(r.tx, r.ty, stats);
    ++stats.tiles_touched;
    mark_drawn(tile_key(r.tx, r.ty), *t);
    TileDevice::WarpJob job;
    job.slot = t->device_slot;
    std::copy(r.to_frame, r.to_frame + 9, job.to_frame);
    jobs.push_back(job);
  }
  device_->warp(frame, jobs, p);
}

OverlapSums Canvas::overlap(const FrameView& frame, const Eigen::Matrix3d& H) {
  OverlapSums sums;
  double box[4];
  if (!placeable(frame, H, box)) return sums;
  const int T = options_.tile_size;
  std::vector<TileDevice::WarpJob> jobs;
  for (const ReachedTile& r : reached_tiles(H, frame.width, frame.height, T)) {
    const auto it = tiles_.find(tile_key(r.tx, r.ty));
    if (it == tiles_.end()) continue;  // nothing drawn there yet
    const Tile& t = it->second;
    if (t.device_slot >= 0) {
      TileDevice::WarpJob job;
      job.slot = t.device_slot;
      std::copy(r.to_frame, r.to_frame + 9, job.to_frame);
      jobs.push_back(job);
      continue;
    }
    const cv::Mat* color = nullptr;
    const cv::Mat* weight = nullptr;
    pixels(t, color, weight);
    // The grid of kOverlapStride from the tile's origin, inside the reach.
    const auto first = [](int v) { return (v + kOverlapStride - 1) / kOverlapStride * kOverlapStride; };
    for (int y = first(r.y0); y < r.y1; y += kOverlapStride)
      for (int x = first(r.x0); x < r.x1; x += kOverlapStride) {
        const std::uint8_t* c = color->ptr<std::uint8_t>(y) + 3 * x;
        std::uint8_t f[3];
        if (!overlap_pixel(frame, r.to_frame, x, y, c, weight->at<float>(y, x), options_.vignetting, f)) continue;
        ++sums.n;
        for (int k = 0; k < 3; ++k) {
          sums.frame[k] += f[k];
          sums.mosaic[k] += c[k];
        }
      }
  }
  if (!jobs.empty()) device_->overlap(frame, jobs, options_.vignetting, sums);
  return sums;
}

Canvas::Tile* Canvas::device_tile(std::int64_t tx, std::int64_t ty, WarpStats& stats) {
  auto it = tiles_.find(tile_key(tx, ty));
  Tile* t = it == tiles_.end() ? nullptr : &it->second;
  if (t && t->device_slot >= 0) {
    t->used = clock_;
    return t;
  }
  if (free_device_slots_.empty() && device_slots_used_ >= device_->capacity()) evict_device_tile(stats);
  int slot;
  if (!free_device_slots_.empty()) {
    slot = free_device_slots_.back();
    free_device_slots_.pop_back();
  } else {
    slot = device_slots_used_++;
  }
  try {
    if (!t) {
      device_->clear(slot);
      t = &add_tile(tile_key(tx, ty));
      ++stats.tiles_created;
    } else if (!t->color.empty()) {
      device_->upload(slot, {t->color.data, t->weight.ptr<float>()});
      t->color.release();
      t->weight.release();
      drop_mips(*t, false);
      --resident_;
    } else {
      load(*t, read_color_, read_weight_);
      device_->upload(slot, {read_color_.data, read_weight_.ptr<float>()});
      drop_mips(*t, false);
      --spilled_;
      ++stats.tiles_loaded;
    }
  } catch (...) {
    free_device_slots_.push_back(slot);
    throw;
  }
  t->device_slot = slot;
  ++on_device_;
  t->used = clock_;
  return t;
}

void Canvas::evict_device_tile(WarpStats& stats) {
  Tile* victim = least_recently_used([this](const Tile& t) { return t.device_slot >= 0 && t.used != clock_; });
  if (!victim) throw std::logic_error("no device tile to move to host memory");
  make_room(nullptr, stats);
  victim->color.create(options_.tile_size, options_.tile_size, CV_8UC3);
  victim->weight.create(options_.tile_size, options_.tile_size, CV_32FC1);
  device_->download(victim->device_slot, {victim->color.data, victim->weight.ptr<float>()});
  drop_mips(*victim, false);
  ++resident_;
  free_device_slots_.push_back(victim->device_slot);
  victim->device_slot = -1;
  --on_device_;
  ++stats.tiles_evicted;
}

// The device draws its tiles into the region's rectangle of `out`; the
// pixels it leaves (alpha 0) are the host's.
void Canvas::render_on_device(const WorldRect& region, double scale, cv::Point2d at, cv::Mat& out) const {
  const std::int64_t T = options_.tile_size;
  const int ix0 = std::max(0, int(std::floor(at.x))), iy0 = std::max(0, int(std::floor(at.y)));
  const int ix1 = std::min(out.cols, int(std::ceil(at.x + scale * double(region.width()))));
  const int iy1 = std::min(out.rows, int(std::ceil(at.y + scale * double(region.height()))));
  if (ix1 <= ix0 || iy1 <= iy0) return;
  std::vector<TileDevice::Placed> placed;
  for (const auto& kv : tiles_) {
    const std::int64_t tx = key_x(kv.first), ty = key_y(kv.first);
    if ((tx + 1) * T <= region.x0 || tx * T >= region.x1 || (ty + 1) * T <= region.y0 || ty * T >= region.y1) continue;
    placed.push_back({kv.first, kv.second.device_slot});
  }
  std::sort(placed.begin(), placed.end(),
            [](const TileDevice::Placed& a, const TileDevice::Placed& b) { return a.key < b.key; });
  const RenderJob job{region.x0, region.y0, region.x1, region.y1, scale, at.x, at.y,
                                  ix0, iy0, ix1 - ix0, iy1 - iy0};
  const cv::Mat device_render(iy1 - iy0, ix1 - ix0, CV_8UC4, const_cast<std::uint8_t*>(device_->render(job, placed)));
  // The covered pixels (alpha 255) over `out`, a vectorised masked copy (at
  // 1280x720 BGRx 0.74 ms against 1.18 ms for a loop over the pixels on the
  // 2-core AMD EPYC CI machine).
  cv::extractChannel(device_render, device_mask_, 3);
  cv::Mat dst = out(cv::Rect(ix0, iy0, device_render.cols, device_render.rows));
  if (out.type() == CV_8UC4) {
    device_render.copyTo(dst, device_mask_);
  } else {
    cv::cvtColor(device_render, device_bgr_, cv::COLOR_BGRA2BGR);
    device_bgr_.copyTo(dst, device_mask_);
  }
}

void Canvas::render_region(const WorldRect& region, double scale, cv::Point2d at, cv::Mat& out) const {
  CV_Assert(out.type() == CV_8UC3 || out.type() == CV_8UC4);
  if (region.empty() || out.empty() || !(scale > 0)) return;
  // Resident tiles are drawn from the preview level of the scale, so a
  // tile costs a few output pixels' work however large the mosaic; spilled
  // ones from their thumbnails at 1/8 and below, else from disk.
  const int level = mip_level(scale);
  if (on_device_ > 0) render_on_device(region, scale, at, out);
  // The tiles from their list, not the map: the keys are read without
  // touching the tiles, and the tiles a few places ahead are fetched while
  // this one is drawn (each is a cache miss or two, most of a tile's cost
  // when the mosaic has thousands).
  for (std::size_t i = 0; i < listed_.size(); ++i) {
    if (i + kPrefetchAhead < listed_.size()) prefetch(listed_[i + kPrefetchAhead].second);
    if (i + kPrefetchAhead / 2 < listed_.size()) {
      // Its first line is here by now: its pixels at this level next.
      const Tile& next = *listed_[i + kPrefetchAhead / 2].second;
      prefetch((level == 0 ? next.color : next.mips[level - 1]).data);
    }
    render_tile(listed_[i].first, *listed_[i].second, region, scale, at, level, out);
  }
}

void Canvas::render_region(const WorldRect& region, double scale, cv::Point2d at, cv::Mat& out,
                           const std::vector<std::int64_t>& keys) const {
  CV_Assert(out.type() == CV_8UC3 || out.type() == CV_8UC4);
  if (region.empty() || out.empty() || !(scale > 0)) return;
  const int level = mip_level(scale);
  for (const std::int64_t key : keys) {
    const auto it = tiles_.find(key);
    if (it != tiles_.end()) render_tile(key, it->second, region, scale, at, level, out);
  }
}

std::vector<std::int64_t> Canvas::take_drawn() const {
  for (const std::int64_t key : drawn_) tiles_.find(key)->second.drawn = false;
  std::vector<std::int64_t> keys;
  keys.swap(drawn_);
  return keys;
}

void Canvas::mark_drawn(std::int64_t key, Tile& t) {
  if (t.drawn) return;
  t.drawn = true;
  drawn_.push_back(key);
}

void Canvas::render_tile(std::int64_t key, const Tile& t, const WorldRect& region, double scale, cv::Point2d at,
                         int level, cv::Mat& out) const {
  const std::int64_t T = options_.tile_size;
  const std::int64_t tx = key_x(key), ty = key_y(key);
  // The part of the tile inside the region, in world px.
  const std::int64_t wx0 = std::max(tx * T, region.x0), wy0 = std::max(ty * T, region.y0);
  const std::int64_t wx1 = std::min((tx + 1) * T, region.x1), wy1 = std::min((ty + 1) * T, region.y1);
  if (wx1 <= wx0 || wy1 <= wy0) return;
  const double x0 = at.x + scale * double(wx0 - region.x0), y0 = at.y + scale * double(wy0 - region.y0);
  const double x1 = at.x + scale * double(wx1 - region.x0), y1 = at.y + scale * double(wy1 - region.y0);
  const int ix0 = std::max(0, int(std::floor(x0))), iy0 = std::max(0, int(std::floor(y0)));
  const int ix1 = std::min(out.cols, int(std::floor(x1))), iy1 = std::min(out.rows, int(std::floor(y1)));
  if (ix1 <= ix0 || iy1 <= iy0) return;
  if (t.device_slot >= 0) return;  // drawn by the device
  const cv::Mat* color = level == 0 ? &t.color : &t.mips[level - 1];
  const int div = 1 << level;
  if (!t.color.empty()) {
    refresh_mips(t, level);
  } else if (level < kThumbLevel) {
    // Spilled, above its thumbnails: read back and halved as a resident
    // tile's levels are, so it draws the same.
    const cv::Mat* weight = nullptr;
    pixels(t, color, weight);
    for (int l = 0; l < level; ++l) {
      halve(*color, read_levels_[l & 1]);
      color = &read_levels_[l & 1];
    }
  }
  // Source pixels (in the stored image) that land in [ix0, ix1) x [iy0, iy1).
  const int side = int(T) / div;
  const double s = scale * div;  // output px per stored px
  const double ox = x0 - s * double(wx0 - tx * T) / div, oy = y0 - s * double(wy0 - ty * T) / div;
  const int sx0 = std::clamp(int((ix0 - ox) / s), 0, side - 1);
  const int sy0 = std::clamp(int((iy0 - oy) / s), 0, side - 1);
  const int sx1 = std::clamp(int(std::ceil((ix1 - ox) / s)), sx0 + 1, side);
  const int sy1 = std::clamp(int(std::ceil((iy1 - oy) / s)), sy0 + 1, side);
  // A header without a reference count (a counted one reads and writes
  // the count's own cache line, per tile).
  const cv::Mat src(sy1 - sy0, sx1 - sx0, CV_8UC3, const_cast<uchar*>(color->ptr(sy0, sx0)), color->step);
  // Down by at most 2 from the level drawn from: bilinear (a box filter of
  // a non-integer ratio costs ten times more, per tile); further down
  // (below the last level), the box filter, which leaves no stored pixel
  // out.
  // Straight into the output (a part of it has the size and type asked
  // for, so nothing is allocated), through a kept buffer for BGRx.
  const int interpolation = s * 2.0 >= 1.0 ? cv::INTER_LINEAR : cv::INTER_AREA;
  const cv::Size size(ix1 - ix0, iy1 - iy0);
  cv::Mat dst = out(cv::Rect(ix0, iy0, size.width, size.height));
  if (out.type() == CV_8UC4) {
    if (render_bgr_.cols < size.width || render_bgr_.rows < size.height)
      render_bgr_.create(std::max(render_bgr_.rows, size.height), std::max(render_bgr_.cols, size.width), CV_8UC3);
    cv::Mat bgr = render_bgr_(cv::Rect(0, 0, size.width, size.height));
    cv::resize(src, bgr, size, 0, 0, interpolation);
    cv::cvtColor(bgr, dst, cv::COLOR_BGR2BGRA);
  } else {
    cv::resize(src, dst, size, 0, 0, interpolation);
  }
}

void Canvas::render_preview(cv::Mat& out) const {
  CV_Assert(out.type() == CV_8UC3 || out.type() == CV_8UC4);
  out.setTo(cv::Scalar::all(0));
  if (covered_.empty() || out.empty()) return;
  const double scale = std::min(double(out.cols) / double(covered_.width()), double(out.rows) / double(covered_.height()));
  const cv::Point2d at((out.cols - scale * double(covered_.width())) / 2.0,
                       (out.rows - scale * double(covered_.height())) / 2.0);
  render_region(covered_, scale, at, out);
}

void Canvas::compose_region(const WorldRect& region, double scale, cv::Point at, cv::Mat& out) const {
  CV_Assert(out.type() == CV_8UC4);
  if (region.empty()) return;
  const std::int64_t T = options_.tile_size;
  cv::Mat c, m, cov;
  for (const auto& kv : tiles_) {
    const std::int64_t tx = key_x(kv.first), ty = key_y(kv.first);
    if ((tx + 1) * T <= region.x0 || tx * T >= region.x1 || (ty + 1) * T <= region.y0 || ty * T >= region.y1) continue;
    const cv::Mat* color = nullptr;
    const cv::Mat* weight = nullptr;
    pixels(kv.second, color, weight);
    // The tile's rectangle in output px, clipped to the region and to `out`.
    const int x0 = at.x + int(std::floor(double(tx * T - region.x0) * scale));
    const int y0 = at.y + int(std::floor(double(ty * T - region.y0) * scale));
    const int x1 = at.x + int(std::floor(double((tx + 1) * T - region.x0) * scale));
    const int y1 = at.y + int(std::floor(double((ty + 1) * T - region.y0) * scale));
    if (x1 <= x0 || y1 <= y0) continue;
    const int rw = int(std::ceil(double(region.width()) * scale)), rh = int(std::ceil(double(region.height()) * scale));
    const cv::Rect dst = cv::Rect(x0, y0, x1 - x0, y1 - y0) & cv::Rect(at.x, at.y, rw, rh) & cv::Rect(0, 0, out.cols, out.rows);
    if (dst.width <= 0 || dst.height <= 0) continue;
    const cv::Mat* cp_img = color;
    if (scale == 1.0) {
      cov = *weight > 0.f;
    } else {
      cv::resize(*color, c, cv::Size(x1 - x0, y1 - y0), 0, 0, cv::INTER_AREA);
      cv::resize(*weight > 0.f, m, cv::Size(x1 - x0, y1 - y0), 0, 0, cv::INTER_AREA);
      cov = m >= 128;
      cp_img = &c;
    }
    for (int y = 0; y < dst.height; ++y) {
      const cv::Vec3b* cp = cp_img->ptr<cv::Vec3b>(dst.y - y0 + y) + (dst.x - x0);
      const uchar* mp = cov.ptr<uchar>(dst.y - y0 + y) + (dst.x - x0);
      cv::Vec4b* o = out.ptr<cv::Vec4b>(dst.y + y) + dst.x;
      for (int x = 0; x < dst.width; ++x)
        if (mp[x]) o[x] = cv::Vec4b(cp[x][0], cp[x][1], cp[x][2], 255);
    }
  }
}

cv::Mat Canvas::compose(double scale) const {
  if (covered_.empty()) return cv::Mat();
  const int W = std::max(1, int(std::ceil(double(covered_.width()) * scale)));
  const int H = std::max(1, int(std::ceil(double(covered_.height()) * scale)));
  cv::Mat img = cv::Mat::zeros(H, W, CV_8UC4);
  compose_region(covered_, scale, cv::Point(0, 0), img);
  return img;
}

}  // namespace aeromosaic
