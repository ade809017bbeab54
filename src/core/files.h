// Files written so that readers never see a partial one, and the paths
// the elements derive from a location.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace aeromosaic {

// Writes `image` to `path` atomically: a temporary file in the same folder,
// then a rename, so readers never see a partial file. The format follows the
// extension (.png, .tif/.tiff, .jpg). Throws std::runtime_error on failure.
void write_image_atomic(const std::string& path, const cv::Mat& image, const std::vector<int>& params = {});
// Same for a text file.
void write_text_atomic(const std::string& path, const std::string& text);
// Throws std::runtime_error unless a file can be created next to `path`
// (checked at start so that a bad location fails before the flight, not at EOS).
void check_writable(const std::string& path);
// A path's folder (with its '/', or empty), file name, and the name's
// extension from its last '.' (empty without one).
struct PathParts {
  std::string dir, base, ext;
};
PathParts split_path(const std::string& path);
// The folder for temporary files: $TMPDIR, else /tmp.
std::string temp_folder();
// Where a file that cannot be written at `path` is written instead: its
// name in temp_folder(), with the process id before the extension
// ("out/m.png" -> "/tmp/m-1234.png"), so two runs never clash.
std::string rescue_path(const std::string& path);

}  // namespace aeromosaic
