#include "io/json.h"

#include <algorithm>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <locale.h>

namespace aeromosaic {

namespace {

// nlohmann's writer formats doubles itself (shortest round trip), never
// through the locale. Its reader puts the C locale's decimal point where a
// number has '.' and calls strtod: right for one-byte decimal points, wrong
// where the point takes two bytes (glibc's fa_IR: U+066B), where "0.5" would
// read as 0. So a parse runs with the "C" numbers on its own thread only
// (uselocale), leaving the application's locale as it is.
class CNumbersOnThisThread {
 public:
  CNumbersOnThisThread() : previous_(::uselocale(c_locale())) {}
  ~CNumbersOnThisThread() { ::uselocale(previous_); }
  CNumbersOnThisThread(const CNumbersOnThisThread&) = delete;
  CNumbersOnThisThread& operator=(const CNumbersOnThisThread&) = delete;

 private:
  // glibc returns its static C locale object: nothing to free.
  static locale_t c_locale() {
    static const locale_t c = ::newlocale(LC_ALL_MASK, "C", locale_t(0));
    return c;
  }
  locale_t previous_;
};

struct TooDeep {};

// nlohmann's messages open with "[json.exception.NAME.ID] " and, for parse
// errors, "parse error at line L, column C: "; the place is reported apart.
std::string bare_message(const char* what) {
  std::string s(what);
  if (const std::size_t id = s.find("] "); s.rfind("[json.exception.", 0) == 0 && id != std::string::npos)
    s.erase(0, id + 2);
  if (s.rfind("parse error", 0) == 0)
    if (const std::size_t colon = s.find(": "); colon != std::string::npos) s.erase(0, colon + 2);
  return s;
}

}  // namespace

std::string dump_json(const Json& j) { return j.dump(-1, ' ', false, Json::error_handler_t::replace); }

bool parse_json(const std::string& text, Json& out, JsonError* error) {
  const auto depth_limit = [](int depth, Json::parse_event_t event, Json&) {
    if ((event == Json::parse_event_t::object_start || event == Json::parse_event_t::array_start) &&
        depth >= kJsonMaxDepth)
      throw TooDeep{};
    return true;
  };
  JsonError e;
  try {
    const CNumbersOnThisThread c_numbers;
    out = Json::parse(text, depth_limit, /*allow_exceptions=*/true, /*ignore_comments=*/false);
    return true;
  } catch (const Json::parse_error& p) {
    // p.byte: 1-based index of the character the parser stopped at (one
    // past the end at the end of the text).
    const std::size_t at = std::min<std::size_t>(p.byte > 0 ? p.byte - 1 : 0, text.size());
    const std::size_t line_start = at == 0 ? 0 : text.rfind('\n', at - 1) + 1;  // npos + 1 is 0
    e.line = 1 + static_cast<std::size_t>(std::count(text.begin(), text.begin() + std::ptrdiff_t(at), '\n'));
    e.column = at - line_start + 1;
    e.what = bare_message(p.what());
  } catch (const Json::exception& x) {
    e.what = bare_message(x.what());
  } catch (const TooDeep&) {
    e.what = "arrays and objects nested deeper than " + std::to_string(kJsonMaxDepth);
  }
  out = Json();
  if (error) *error = e;
  return false;
}

Json read_json_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open " + path);
  std::stringstream text;
  text << in.rdbuf();
  Json j;
  JsonError e;
  if (!parse_json(text.str(), j, &e)) {
    const std::string where = e.line ? ":" + std::to_string(e.line) + ":" + std::to_string(e.column) : "";
    throw std::runtime_error(path + where + ": " + e.what);
  }
  return j;
}

}  // namespace aeromosaic
