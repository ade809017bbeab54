#include "io/trajectory.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "io/json.h"

namespace aeromosaic {

std::array<double, 9> to_row_major(const Eigen::Matrix3d& m) {
  std::array<double, 9> a{};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) a[static_cast<std::size_t>(r * 3 + c)] = m(r, c);
  return a;
}

Eigen::Matrix3d from_row_major(const std::array<double, 9>& a) {
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = a[static_cast<std::size_t>(r * 3 + c)];
  return m;
}

TrajectoryRecord make_record(const FrameResult& r, std::optional<std::int64_t> pts) {
  TrajectoryRecord t;
  t.frame = r.frame;
  t.pts = pts;
  t.status = r.status;
  t.keyframe = r.keyframe;
  t.segment = r.segment;
  t.ref = r.ref;
  t.features = r.features;
  t.matches = r.matches;
  t.inliers = r.inliers;
  t.rms = r.rms;
  t.model = to_string(r.model);
  t.recovered = r.recovered;
  t.lost_run = r.lost_run;
  if (r.status != FrameStatus::Lost) {
    t.H_ref = to_row_major(r.H_ref);
    t.H_world = to_row_major(r.H_world);
  }
  return t;
}

std::string to_json_line(const TrajectoryRecord& r) {
  const auto matrix = [](const std::optional<std::array<double, 9>>& h) { return h ? Json(*h) : Json(nullptr); };
  Json j;
  j["frame"] = r.frame;
  j["pts"] = r.pts ? Json(*r.pts) : Json(nullptr);
  j["status"] = to_string(r.status);
  j["keyframe"] = r.keyframe;
  j["segment"] = r.segment;
  j["ref"] = r.ref;
  j["features"] = r.features;
  j["matches"] = r.matches;
  j["inliers"] = r.inliers;
  j["rms"] = r.rms;
  j["model"] = r.model;
  j["recovered"] = r.recovered;
  j["lost_run"] = r.lost_run;
  j["H_ref"] = matrix(r.H_ref);
  j["H_world"] = matrix(r.H_world);
  return dump_json(j);
}

namespace {

// The member `k` of an object; nullptr when absent.
const Json* member(const Json& o, const char* k) {
  const auto it = o.find(k);
  return it == o.end() ? nullptr : &*it;
}

bool get_int(const Json& o, const char* k, std::int64_t& out, std::string& err) {
  const Json* v = member(o, k);
  const double d = v && v->is_number() ? v->get<double>() : std::numeric_limits<double>::quiet_NaN();
  if (!std::isfinite(d) || d != std::floor(d) || std::abs(d) > 9.0e15) {
    err = std::string("missing or non-integer \"") + k + "\"";
    return false;
  }
  out = static_cast<std::int64_t>(d);
  return true;
}

// An integer key that must fit an int within [lo, hi].
bool get_int_in(const Json& o, const char* k, std::int64_t lo, std::int64_t hi, int& out, std::string& err) {
  std::int64_t i = 0;
  if (!get_int(o, k, i, err)) return false;
  if (i < lo || i > hi) {
    err = std::string("\"") + k + "\" = " + std::to_string(i) + " is outside [" + std::to_string(lo) + ", " +
          std::to_string(hi) + "]";
    return false;
  }
  out = static_cast<int>(i);
  return true;
}

constexpr std::int64_t kIntMax = 2147483647;

bool get_matrix(const Json& o, const char* k, std::optional<std::array<double, 9>>& out, std::string& err) {
  const Json* v = member(o, k);
  if (!v) {
    err = std::string("missing \"") + k + "\"";
    return false;
  }
  if (v->is_null()) {
    out.reset();
    return true;
  }
  if (!v->is_array() || v->size() != 9) {
    err = std::string("\"") + k + "\" is not an array of 9 numbers";
    return false;
  }
  std::array<double, 9> a{};
  for (std::size_t i = 0; i < 9; ++i) {
    const Json& e = (*v)[i];
    if (!e.is_number() || !std::isfinite(e.get<double>())) {
      err = std::string("\"") + k + "\" holds a non-number";
      return false;
    }
    a[i] = e.get<double>();
  }
  out = a;
  return true;
}

}  // namespace

bool parse_trajectory_line(const std::string& line, TrajectoryRecord& out, std::string* error) {
  std::string err;
  Json v;
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (JsonError e; !parse_json(line, v, &e))
    return fail(e.column ? "not JSON at column " + std::to_string(e.column) + ": " + e.what : "not JSON: " + e.what);
  if (!v.is_object()) return fail("not a JSON object");
  TrajectoryRecord r;
  std::int64_t i = 0;
  if (!get_int(v, "frame", r.frame, err)) return fail(err);
  const Json* pts = member(v, "pts");
  if (!pts) return fail("missing \"pts\"");
  if (!pts->is_null()) {
    if (!get_int(v, "pts", i, err)) return fail(err);
    r.pts = i;
  }
  const Json* status = member(v, "status");
  if (!status || !status->is_string()) return fail("missing \"status\"");
  const std::string& s = status->get_ref<const std::string&>();
  if (s == "ok") r.status = FrameStatus::Ok;
  else if (s == "lost") r.status = FrameStatus::Lost;
  else if (s == "new-segment") r.status = FrameStatus::NewSegment;
  else return fail("unknown status \"" + s + "\"");
  const Json* kf = member(v, "keyframe");
  if (!kf || !kf->is_boolean()) return fail("missing \"keyframe\"");
  r.keyframe = kf->get<bool>();
  if (!get_int_in(v, "segment", -1, kIntMax, r.segment, err)) return fail(err);
  if (!get_int(v, "ref", r.ref, err)) return fail(err);
  if (!get_int_in(v, "matches", 0, kIntMax, r.matches, err)) return fail(err);
  if (!get_int_in(v, "inliers", 0, kIntMax, r.inliers, err)) return fail(err);
  if (member(v, "features") && !get_int_in(v, "features", 0, kIntMax, r.features, err)) return fail(err);
  if (const Json* rms = member(v, "rms")) {
    if (!rms->is_number() || !std::isfinite(rms->get<double>()) || rms->get<double>() < 0)
      return fail("\"rms\" is not a non-negative number");
    r.rms = rms->get<double>();
  }
  if (const Json* m = member(v, "model"); m && m->is_string()) r.model = m->get<std::string>();
  if (const Json* rec = member(v, "recovered")) {
    if (!rec->is_boolean()) return fail("\"recovered\" is not a boolean");
    r.recovered = rec->get<bool>();
  }
  if (member(v, "lost_run") && !get_int_in(v, "lost_run", 0, kIntMax, r.lost_run, err)) return fail(err);
  if (!get_matrix(v, "H_ref", r.H_ref, err) || !get_matrix(v, "H_world", r.H_world, err)) return fail(err);
  if (r.status != FrameStatus::Lost && (!r.H_ref || !r.H_world)) return fail("registered frame without H");
  out = r;
  return true;
}

std::vector<TrajectoryRecord> parse_trajectory(const std::string& text, const std::string& name) {
  std::vector<TrajectoryRecord> out;
  std::string err;
  std::size_t start = 0;
  for (int n = 1; start < text.size(); ++n) {
    const std::size_t nl = std::min(text.find('\n', start), text.size());
    std::string line = text.substr(start, nl - start);
    start = nl + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    TrajectoryRecord r;
    if (!parse_trajectory_line(line, r, &err)) throw std::runtime_error(name + ":" + std::to_string(n) + ": " + err);
    out.push_back(r);
  }
  return out;
}

std::vector<TrajectoryRecord> read_trajectory(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open trajectory " + path);
  std::stringstream text;
  text << in.rdbuf();
  return parse_trajectory(text.str(), path);
}

TrajectoryWriter::~TrajectoryWriter() { close(); }

void TrajectoryWriter::open(const std::string& path, bool append) {
  close();
  file_ = std::fopen(path.c_str(), append ? "a" : "w");
  if (!file_) throw std::runtime_error("cannot create trajectory file " + path + ": " + std::strerror(errno));
  path_ = path;
}

void TrajectoryWriter::write(const TrajectoryRecord& r) {
  if (!file_) throw std::runtime_error("trajectory file is not open");
  line_ = to_json_line(r);
  line_ += '\n';
  if (std::fwrite(line_.data(), 1, line_.size(), file_) != line_.size() || std::fflush(file_) != 0)
    throw std::runtime_error("cannot write trajectory file " + path_ + ": " + std::strerror(errno));
}

void TrajectoryWriter::close() {
  if (file_) {
    std::fclose(file_);
    file_ = nullptr;
  }
}

}  // namespace aeromosaic
