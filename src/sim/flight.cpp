#include "sim/flight.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <locale>
#include <random>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

#include "core/files.h"

namespace aeromosaic {

namespace {

constexpr double kPi = 3.14159265358979323846;

// Smooth noise in [0, 1]: random values on a coarse grid, cubic upsampling.
cv::Mat noise(int w, int h, int cell, std::mt19937_64& rng) {
  cv::Mat coarse(h / cell + 3, w / cell + 3, CV_32FC1);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  for (int y = 0; y < coarse.rows; ++y)
    for (int x = 0; x < coarse.cols; ++x) coarse.at<float>(y, x) = u(rng);
  cv::Mat fine;
  cv::resize(coarse, fine, cv::Size(coarse.cols * cell, coarse.rows * cell), 0, 0, cv::INTER_CUBIC);
  return fine(cv::Rect(cell, cell, w, h)).clone();
}

}  // namespace

cv::Mat make_terrain(const TerrainOptions& o) {
  if (o.width < 64 || o.height < 64 || o.width > 32768 || o.height > 32768)
    throw std::invalid_argument("terrain size must be within [64, 32768] pixels");
  std::mt19937_64 rng(o.seed);
  const int w = o.width, h = o.height;
  // Ground: soil-to-grass colour driven by large-scale noise, with texture.
  cv::Mat n1 = noise(w, h, 512, rng), n2 = noise(w, h, 64, rng), n3 = noise(w, h, 8, rng);
  cv::Mat img(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    const float* a = n1.ptr<float>(y);
    const float* b = n2.ptr<float>(y);
    const float* c = n3.ptr<float>(y);
    cv::Vec3b* p = img.ptr<cv::Vec3b>(y);
    for (int x = 0; x < w; ++x) {
      const float t = a[x];
      const float shade = 0.65f + 0.25f * b[x] + 0.2f * c[x];
      const float bl = (60 + 20 * t) * shade, gr = (95 + 40 * t) * shade, rd = (120 - 40 * t) * shade;
      p[x] = cv::Vec3b(cv::saturate_cast<uchar>(bl), cv::saturate_cast<uchar>(gr), cv::saturate_cast<uchar>(rd));
    }
  }
  std::uniform_real_distribution<double> U(0.0, 1.0);
  auto rnd = [&](double lo, double hi) { return lo + (hi - lo) * U(rng); };
  auto colour = [&](double lo, double hi) {
    return cv::Scalar(rnd(lo, hi) * 0.8, rnd(lo, hi), rnd(lo, hi) * 1.1);
  };
  const double area = double(w) * h;
  // Fields: rotated rectangles, some with crop rows.
  const int fields = static_cast<int>(area / (420.0 * 420.0));
  std::vector<cv::Point> ends;  // crop-row line endpoints
  for (int i = 0; i < fields; ++i) {
    const cv::RotatedRect r(cv::Point2f(float(rnd(0, w)), float(rnd(0, h))),
                            cv::Size2f(float(rnd(150, 600)), float(rnd(150, 600))), float(rnd(0, 180)));
    cv::Point2f pts[4];
    r.points(pts);
    std::vector<cv::Point> poly(pts, pts + 4);
    const cv::Scalar c = colour(40, 200);
    cv::fillConvexPoly(img, poly, c, cv::LINE_AA);
    if (U(rng) < 0.6) {  // crop rows
      const double spacing = rnd(6, 18);
      const double ang = r.angle * kPi / 180.0;
      const cv::Point2d d(std::cos(ang), std::sin(ang)), nrm(-d.y, d.x);
      const double half = std::max(r.size.width, r.size.height);
      // The rows are drawn in the box their lines span (clipped to the
      // image), not on a copy of the whole image, which made the terrain's
      // cost grow with the square of its area. The lines' whole-pixel
      // endpoints shift exactly, and the box's edges lie either past the
      // lines' reach or on the image's edges, where the whole-image drawing
      // clipped them too: the same pixels.
      ends.clear();
      for (double k = -half; k <= half; k += spacing) {
        const cv::Point2d c0 = cv::Point2d(r.center) + nrm * k;
        ends.emplace_back(c0 - d * half);
        ends.emplace_back(c0 + d * half);
      }
      const cv::Rect box = (cv::boundingRect(ends) + cv::Size(16, 16) - cv::Point(8, 8)) & cv::Rect(0, 0, w, h);
      std::vector<cv::Point> local(poly);
      for (cv::Point& q : local) q -= box.tl();
      cv::Mat mask = cv::Mat::zeros(box.size(), CV_8UC1);
      cv::fillConvexPoly(mask, local, 255);
      cv::Mat rows = img(box).clone();
      for (std::size_t e = 0; e + 1 < ends.size(); e += 2)
        cv::line(rows, ends[e] - box.tl(), ends[e + 1] - box.tl(), c * 0.7, 2, cv::LINE_AA);
      cv::Mat dst = img(box);
      rows.copyTo(dst, mask);
    }
  }
  // Roads and tracks: long polylines.
  const int roads = std::max(3, static_cast<int>(std::sqrt(area) / 500));
  for (int i = 0; i < roads; ++i) {
    std::vector<cv::Point> pl;
    cv::Point2d p(rnd(0, w), rnd(0, h));
    double heading = rnd(0, 2 * kPi);
    for (int s = 0; s < 30; ++s) {
      pl.emplace_back(p);
      heading += rnd(-0.3, 0.3);
      p += cv::Point2d(std::cos(heading), std::sin(heading)) * rnd(80, 200);
    }
    const int width = static_cast<int>(rnd(4, 14));
    cv::polylines(img, pl, false, cv::Scalar(150, 160, 165) * rnd(0.6, 1.1), width, cv::LINE_AA);
  }
  // Buildings: small rectangles with a darker outline; trees: dark blobs.
  const int houses = static_cast<int>(area / (90.0 * 90.0));
  for (int i = 0; i < houses; ++i) {
    const cv::RotatedRect r(cv::Point2f(float(rnd(0, w)), float(rnd(0, h))),
                            cv::Size2f(float(rnd(8, 40)), float(rnd(8, 40))), float(rnd(0, 180)));
    cv::Point2f pts[4];
    r.points(pts);
    std::vector<cv::Point> poly(pts, pts + 4);
    const cv::Scalar c = U(rng) < 0.5 ? cv::Scalar(rnd(40, 90), rnd(40, 90), rnd(120, 200))
                                      : cv::Scalar::all(rnd(120, 230));
    cv::fillConvexPoly(img, poly, c, cv::LINE_AA);
    cv::polylines(img, poly, true, c * 0.5, 1, cv::LINE_AA);
  }
  const int trees = static_cast<int>(area / (60.0 * 60.0));
  for (int i = 0; i < trees; ++i)
    cv::circle(img, cv::Point(int(rnd(0, w)), int(rnd(0, h))), int(rnd(2, 9)),
               cv::Scalar(rnd(20, 50), rnd(50, 90), rnd(20, 50)), cv::FILLED, cv::LINE_AA);
  return img;
}

const char* to_string(FlightPath path) {
  switch (path) {
    case FlightPath::Line: return "line";
    case FlightPath::Lawnmower: return "lawnmower";
    case FlightPath::Circle: return "circle";
  }
  return "?";
}

FlightPath flight_path_from_string(const std::string& name) {
  for (FlightPath p : {FlightPath::Line, FlightPath::Lawnmower, FlightPath::Circle})
    if (name == to_string(p)) return p;
  throw std::invalid_argument("unknown flight path '" + name + "' (line, lawnmower or circle)");
}

std::vector<Eigen::Matrix3d> plan_flight(const FlightOptions& o, int map_w, int map_h) {
  if (o.frames < 1 || o.width < 16 || o.height < 16) throw std::invalid_argument("flight needs frames and a frame size");
  if (!(o.ground_scale > 0) || !(o.step > 0)) throw std::invalid_argument("flight scale and step must be positive");
  if (!(o.altitude_swing >= 0 && o.altitude_swing <= 0.5)) throw std::invalid_argument("altitude swing must be in [0, 0.5]");
  if (!(o.tilt_deg >= 0 && o.tilt_deg <= 30)) throw std::invalid_argument("tilt must be in [0, 30] degrees");
  std::mt19937_64 rng(o.seed ^ 0x9e3779b97f4a7c15ULL);
  std::normal_distribution<double> N(0.0, 1.0);
  const double s_max = o.ground_scale * (1.0 + o.altitude_swing);
  // Keep the whole footprint inside the map: half its diagonal as margin.
  const double margin = 0.5 * std::hypot(o.width, o.height) * s_max + 2.0;
  const double x0 = margin, x1 = map_w - margin, y0 = margin, y1 = map_h - margin;
  if (x1 <= x0 || y1 <= y0) throw std::invalid_argument("map too small for this frame size and scale");
  const double step_px = o.step * o.height * o.ground_scale;

  std::vector<Eigen::Matrix3d> out;
  out.reserve(static_cast<std::size_t>(o.frames));
  const double spacing = 0.6 * o.width * o.ground_scale;  // 40 % side overlap
  const double row_len = o.row_length > 0 ? std::min(o.row_length, x1 - x0) : x1 - x0;
  const int rows_fit = std::max(1, static_cast<int>((y1 - y0) / spacing) + 1);
  const double radius = spacing / 2.0;
  for (int i = 0; i < o.frames; ++i) {
    const double s = i * step_px;
    double px = 0, py = 0, heading = 0;
    switch (o.path) {
      case FlightPath::Line: {
        const double len = std::min(row_len, (o.frames - 1) * step_px);
        const double start = 0.5 * (x0 + x1) - 0.5 * len;
        px = start + std::fmod(s, row_len);
        py = 0.5 * (y0 + y1);
        heading = 0;
        break;
      }
      case FlightPath::Lawnmower: {
        const double period = row_len + kPi * radius;
        const double total = rows_fit * period;
        const double u_all = std::fmod(s, total);
        const int row = static_cast<int>(u_all / period);
        const double u = u_all - row * period;
        const double ybase = y0 + row * spacing;
        const bool east = row % 2 == 0;
        if (u < row_len || row == rows_fit - 1) {
          const double along = std::min(u, row_len);
          px = east ? x0 + along : x0 + row_len - along;
          py = ybase;
          heading = east ? 0 : kPi;
        } else {  // semicircle turn to the next row
          const double phi = (u - row_len) / radius;
          const double cx = east ? x0 + row_len : x0, cy = ybase + radius;
          if (east) {
            px = cx + radius * std::sin(phi);
            py = cy - radius * std::cos(phi);
            heading = phi;
          } else {
            px = cx - radius * std::sin(phi);
            py = cy - radius * std::cos(phi);
            heading = kPi - phi;
          }
        }
        break;
      }
      case FlightPath::Circle: {
        const double cx = 0.5 * (x0 + x1), cy = 0.5 * (y0 + y1);
        const double r = 0.5 * std::min(x1 - x0, y1 - y0);
        const double phi = s / r;
        px = cx + r * std::cos(phi);
        py = cy + r * std::sin(phi);
        heading = phi + kPi / 2;
        break;
      }
    }
    const double scale = o.ground_scale * (1.0 + o.altitude_swing * std::sin(2 * kPi * i / std::max(1, o.frames)));
    heading += o.yaw_jitter_deg * kPi / 180.0 * N(rng);
    px += o.position_jitter * scale * N(rng);
    py += o.position_jitter * scale * N(rng);
    // Camera tilt: frame px -> the px a nadir camera would see, K R K^-1
    // with the focal length of a ~53 degree field of view.
    Eigen::Matrix3d tilt = Eigen::Matrix3d::Identity();
    if (o.tilt_deg > 0) {
      const double pitch = o.tilt_deg * kPi / 180.0 * std::sin(2 * kPi * i / 97.0);
      const double roll = o.tilt_deg * kPi / 180.0 * std::cos(2 * kPi * i / 61.0);
      const double f = o.width;
      Eigen::Matrix3d K;
      K << f, 0, 0.5 * o.width, 0, f, 0.5 * o.height, 0, 0, 1;
      Eigen::Matrix3d Rx, Ry;
      Rx << 1, 0, 0, 0, std::cos(pitch), -std::sin(pitch), 0, std::sin(pitch), std::cos(pitch);
      Ry << std::cos(roll), 0, std::sin(roll), 0, 1, 0, -std::sin(roll), 0, std::cos(roll);
      tilt = K * (Ry * Rx) * K.inverse();
    }
    // Frame "up" points along the heading; frame x to its right.
    const double c = -std::sin(heading), sn = std::cos(heading);
    Eigen::Matrix3d R;
    R << scale * c, -scale * sn, 0, scale * sn, scale * c, 0, 0, 0, 1;
    Eigen::Matrix3d Tc = Eigen::Matrix3d::Identity(), Tw = Eigen::Matrix3d::Identity();
    Tc(0, 2) = -0.5 * o.width;
    Tc(1, 2) = -0.5 * o.height;
    Tw(0, 2) = px;
    Tw(1, 2) = py;
    out.push_back(Tw * R * Tc * tilt);
  }
  return out;
}

void render_frame(const cv::Mat& map, const Eigen::Matrix3d& H, int width, int height, cv::Mat& out) {
  cv::Mat M(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) M.at<double>(r, c) = H(r, c);
  // H maps frame -> map, which is warpPerspective's inverse map.
  cv::warpPerspective(map, out, M, cv::Size(width, height), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                      cv::BORDER_REFLECT);
}

void degrade(cv::Mat& bgr, const Degradation& d, int index, int frames) {
  if (d.blur_px > 1) {
    // Travel is towards the frame top: blur along the columns.
    const cv::Mat k = cv::Mat::ones(d.blur_px, 1, CV_32F) / double(d.blur_px);
    cv::filter2D(bgr, bgr, -1, k, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
  }
  const double gain = exposure_gain(d, index, frames);
  if (d.noise_sigma > 0 || gain != 1.0 || d.vignetting != 0.0) {
    cv::Mat f;
    bgr.convertTo(f, CV_32F, gain);
    if (d.vignetting != 0.0) {
      const float cx = 0.5f * float(f.cols - 1), cy = 0.5f * float(f.rows - 1), k = float(d.vignetting);
      for (int y = 0; y < f.rows; ++y) {
        float* row = f.ptr<float>(y);
        for (int x = 0; x < f.cols; ++x) {
          const float dx = float(x) - cx, dy = float(y) - cy;
          const float shade = 1.f + k * (dx * dx + dy * dy) / (cx * cx + cy * cy);
          for (int c = 0; c < f.channels(); ++c) row[f.channels() * x + c] *= shade;
        }
      }
    }
    if (d.noise_sigma > 0) {
      cv::Mat n(f.size(), f.type());
      cv::RNG rng(d.seed * 1000003ULL + static_cast<std::uint64_t>(index));
      rng.fill(n, cv::RNG::NORMAL, 0.0, d.noise_sigma);
      f += n;
    }
    f.convertTo(bgr, CV_8U);
  }
}

double exposure_gain(const Degradation& d, int index, int frames) {
  double gain = 1.0 + d.exposure_swing * std::sin(2 * kPi * index / std::max(1, frames));
  if (d.exposure_jitter > 0) {
    // Its own generator per frame: the same gain whatever else is drawn.
    std::mt19937_64 rng(d.seed * 7919ULL + static_cast<std::uint64_t>(index) * 104729ULL + 17ULL);
    gain *= 1.0 + d.exposure_jitter * (2.0 * std::uniform_real_distribution<double>(0.0, 1.0)(rng) - 1.0);
  }
  return gain;
}

namespace {

// The cells of one CSV line as finite numbers (from_chars: '.' whatever
// the C locale; strtod reads the locale's point); `where` begins errors.
std::vector<double> csv_numbers(const std::string& line, const std::string& where, std::size_t most) {
  std::vector<double> v;
  std::size_t start = 0;
  while (start <= line.size()) {
    const std::size_t comma = std::min(line.find(',', start), line.size());
    const std::string cell = line.substr(start, comma - start);
    double d = 0.0;
    const auto [end, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), d);
    if (cell.empty() || ec != std::errc() || end != cell.data() + cell.size() || !std::isfinite(d))
      throw std::runtime_error(where + "not a finite number: \"" + cell + "\"");
    v.push_back(d);
    if (v.size() > most) break;
    start = comma + 1;
  }
  return v;
}

// The rows of a CSV of frames after its header, each `count` numbers, the
// first the frame's index 0, 1, ..., handed to `row`; `name` and the line
// begin errors, `shape` says what a row must hold.
template <typename Row>
void csv_frames(const std::string& text, const std::string& name, std::size_t count, const char* shape, Row row) {
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);  // header
  std::size_t frames = 0;
  for (int n = 2; std::getline(in, line); ++n) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::string where = name + ":" + std::to_string(n) + ": ";
    const std::vector<double> v = csv_numbers(line, where, count);
    if (v.size() != count) throw std::runtime_error(where + shape);
    if (v[0] != double(frames)) throw std::runtime_error(where + "frame index is not " + std::to_string(frames));
    row(v);
    ++frames;
  }
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open " + path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// A CSV writer's stream: the classic locale, digits as a CSV reader
// expects them whatever the application's global C++ locale (a decimal
// comma, thousands grouping).
void classic_numbers(std::ostringstream& s) {
  s.imbue(std::locale::classic());
  s.precision(17);
}

}  // namespace

void write_exposure_csv(const std::string& path, const Degradation& d, int frames) {
  std::ostringstream s;
  classic_numbers(s);
  s << "frame,gain,vignetting\n";
  for (int i = 0; i < frames; ++i) s << i << ',' << exposure_gain(d, i, frames) << ',' << d.vignetting << '\n';
  write_text_atomic(path, s.str());
}

ExposureTruth read_exposure_csv(const std::string& path) {
  ExposureTruth t;
  csv_frames(read_text(path), path, 3, "expected frame index, gain and vignetting", [&](const std::vector<double>& v) {
    t.gain.push_back(v[1]);
    t.vignetting = v[2];
  });
  return t;
}

void write_truth_csv(const std::string& path, const std::vector<Eigen::Matrix3d>& truth) {
  std::ostringstream s;
  classic_numbers(s);
  s << "frame,h00,h01,h02,h10,h11,h12,h20,h21,h22\n";
  for (std::size_t i = 0; i < truth.size(); ++i) {
    s << i;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) s << ',' << truth[i](r, c);
    s << '\n';
  }
  write_text_atomic(path, s.str());
}

std::vector<Eigen::Matrix3d> parse_truth_csv(const std::string& text, const std::string& name) {
  std::vector<Eigen::Matrix3d> out;
  csv_frames(text, name, 10, "expected frame index and 9 numbers", [&](const std::vector<double>& v) {
    Eigen::Matrix3d H;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) H(r, c) = v[static_cast<std::size_t>(1 + r * 3 + c)];
    out.push_back(H);
  });
  return out;
}

std::vector<Eigen::Matrix3d> read_truth_csv(const std::string& path) { return parse_truth_csv(read_text(path), path); }

}  // namespace aeromosaic
