// Synthetic flights with exact ground truth: a procedural aerial terrain and a
// nadir camera flying over it (line, lawnmower with turns, circle), each frame
// rendered with its exact homography frame px -> map px.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

namespace aeromosaic {

struct TerrainOptions {
  int width = 4096;   // map pixels
  int height = 4096;
  std::uint64_t seed = 1;
};

// Fields, tracks, roads, buildings, trees and noise texture at several scales,
// BGR 8-bit. Deterministic for a given seed.
cv::Mat make_terrain(const TerrainOptions& options);

enum class FlightPath { Line, Lawnmower, Circle };
const char* to_string(FlightPath path);
FlightPath flight_path_from_string(const std::string& name);  // throws std::invalid_argument

struct FlightOptions {
  FlightPath path = FlightPath::Lawnmower;
  int frames = 120;
  int width = 1280;             // frame size, pixels
  int height = 720;
  double ground_scale = 1.0;    // map px per frame px at the mean altitude
  double step = 0.04;           // flight distance per frame, fraction of the frame height
  double row_length = 0.0;      // lawnmower line length, map px (0: as long as the map allows)
  double altitude_swing = 0.0;  // relative altitude (scale) change, sinusoidal, [0, 0.5]
  double yaw_jitter_deg = 0.0;  // wind: random yaw wobble, degrees (standard deviation)
  double position_jitter = 0.0; // wind: random offset, frame pixels (standard deviation)
  double tilt_deg = 0.0;        // camera pitch/roll wobble amplitude, degrees, [0, 30]
  std::uint64_t seed = 1;
};

// Sensor and optics effects applied to rendered frames.
struct Degradation {
  double noise_sigma = 0.0;     // Gaussian sensor noise, grey levels
  int blur_px = 0;              // motion blur length along the flight direction, pixels
  double exposure_swing = 0.0;  // relative gain change over the flight, sinusoidal, [0, 0.9]
  double exposure_jitter = 0.0; // relative gain change of each frame on its own, uniform in [-F, F], [0, 0.9]
  // The lens's radial fall-off: brightness 1 + k r^2 of the centre's, r = 1
  // at the corners (the model mosaicstitch's `vignetting` takes out), [-0.9, 2].
  double vignetting = 0.0;
  std::uint64_t seed = 1;
};

// Applies `d` to frame `index` of `frames` in place (deterministic by seed and index).
void degrade(cv::Mat& bgr, const Degradation& d, int index, int frames);
// The exposure gain degrade() gives frame `index` (swing and jitter).
double exposure_gain(const Degradation& d, int index, int frames);

// Exposure truth CSV: "frame,gain,vignetting", each frame's exposure_gain()
// and the vignetting k, so estimated gains are scored against them.
void write_exposure_csv(const std::string& path, const Degradation& d, int frames);
struct ExposureTruth {
  std::vector<double> gain;
  double vignetting = 0.0;
};
ExposureTruth read_exposure_csv(const std::string& path);  // throws std::runtime_error

// The homography frame px -> map px of every frame, the path fitted into the map.
std::vector<Eigen::Matrix3d> plan_flight(const FlightOptions& options, int map_width, int map_height);

// Renders one frame: `out` becomes a width x height BGR image of `map` seen through H.
void render_frame(const cv::Mat& map, const Eigen::Matrix3d& H, int width, int height, cv::Mat& out);


// Ground truth CSV: "frame,h00,...,h22" with H frame px -> map px, row-major.
void write_truth_csv(const std::string& path, const std::vector<Eigen::Matrix3d>& truth);
std::vector<Eigen::Matrix3d> read_truth_csv(const std::string& path);  // throws std::runtime_error
// The same from the file's text; errors name `name` and the line.
std::vector<Eigen::Matrix3d> parse_truth_csv(const std::string& text, const std::string& name);

}  // namespace aeromosaic
