// The trajectory file: JSON Lines, one object per input frame, flushed as
// frames pass so that a crash loses nothing already processed.
#pragma once

#include <array>
#include <cstdint>
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include "tracking/tracker.h"

namespace aeromosaic {

struct TrajectoryRecord {
  std::int64_t frame = 0;                 // 0-based index of the input frame
  std::optional<std::int64_t> pts;        // presentation time, ns; none when unknown
  FrameStatus status = FrameStatus::Lost;
  bool keyframe = false;
  int segment = -1;
  std::int64_t ref = -1;                  // frame index of the reference keyframe
  int features = 0;
  int matches = 0;
  int inliers = 0;
  double rms = 0.0;                       // inlier RMS reprojection error, px
  std::string model;                      // rigid, similarity, affine, homography
  bool recovered = false;                 // registered again after a loss (see FrameResult)
  int lost_run = 0;                       // lost frames just before this one
  std::optional<std::array<double, 9>> H_ref;    // row-major; none when lost
  std::optional<std::array<double, 9>> H_world;  // row-major; none when lost
};

// Row-major copy of a 3x3 matrix.
std::array<double, 9> to_row_major(const Eigen::Matrix3d& m);
Eigen::Matrix3d from_row_major(const std::array<double, 9>& a);

// The record of one frame; `model` is the model the frame was fitted with.
TrajectoryRecord make_record(const FrameResult& r, std::optional<std::int64_t> pts);

// One line of JSON, without the newline.
std::string to_json_line(const TrajectoryRecord& r);
// Parses one line; returns false with `error` set on anything malformed.
bool parse_trajectory_line(const std::string& line, TrajectoryRecord& out, std::string* error = nullptr);
// Reads a whole file; throws std::runtime_error naming the first bad line.
std::vector<TrajectoryRecord> read_trajectory(const std::string& path);
// The same from the file's text; errors name `name` and the line.
std::vector<TrajectoryRecord> parse_trajectory(const std::string& text, const std::string& name);

class TrajectoryWriter {
 public:
  TrajectoryWriter() = default;
  ~TrajectoryWriter();
  TrajectoryWriter(const TrajectoryWriter&) = delete;
  TrajectoryWriter& operator=(const TrajectoryWriter&) = delete;

  // Creates (truncates) the file, or with `append` adds to its end (a run
  // continued after a restart); throws std::runtime_error when it cannot.
  void open(const std::string& path, bool append = false);
  bool is_open() const { return file_ != nullptr; }
  // Appends one line and flushes it to the operating system.
  void write(const TrajectoryRecord& r);
  void close();

 private:
  std::FILE* file_ = nullptr;
  std::string path_;
  std::string line_;
};

}  // namespace aeromosaic
