#include "core/files.h"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

#include <fcntl.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

namespace aeromosaic {

PathParts split_path(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  PathParts p;
  p.dir = slash == std::string::npos ? "" : path.substr(0, slash + 1);
  p.base = slash == std::string::npos ? path : path.substr(slash + 1);
  const std::size_t dot = p.base.find_last_of('.');
  p.ext = dot == std::string::npos ? "" : p.base.substr(dot);
  return p;
}

namespace {

std::string temp_name(const std::string& path) {
  const PathParts p = split_path(path);
  return p.dir + "." + p.base + ".tmp-" + std::to_string(::getpid()) + p.ext;
}

void commit(const std::string& tmp, const std::string& path) {
  const int fd = ::open(tmp.c_str(), O_RDONLY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string err = std::strerror(errno);
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot rename " + tmp + " to " + path + ": " + err);
  }
}

}  // namespace

void write_image_atomic(const std::string& path, const cv::Mat& image, const std::vector<int>& params) {
  const std::string tmp = temp_name(path);
  bool ok = false;
  try {
    ok = cv::imwrite(tmp, image, params);
  } catch (const cv::Exception& e) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write " + path + ": " + e.what());
  }
  if (!ok) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write " + path + " (unknown extension or unwritable folder)");
  }
  commit(tmp, path);
}

void write_text_atomic(const std::string& path, const std::string& text) {
  const std::string tmp = temp_name(path);
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error("cannot create " + tmp + ": " + std::strerror(errno));
  const bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  if (std::fclose(f) != 0 || !ok) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write " + path);
  }
  commit(tmp, path);
}

std::string temp_folder() {
  const char* env = std::getenv("TMPDIR");
  return env && *env ? env : "/tmp";
}

std::string rescue_path(const std::string& path) {
  const PathParts p = split_path(path);
  return temp_folder() + "/" + p.base.substr(0, p.base.size() - p.ext.size()) + "-" + std::to_string(::getpid()) +
         p.ext;
}

void check_writable(const std::string& path) {
  if (path.empty()) throw std::runtime_error("empty file name");
  const std::string tmp = temp_name(path) + ".probe";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error("cannot write next to " + path + ": " + std::strerror(errno));
  std::fclose(f);
  std::remove(tmp.c_str());
}

}  // namespace aeromosaic
