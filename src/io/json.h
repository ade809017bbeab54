// JSON for the files the project writes (trajectory lines, the mosaic
// sidecar, reports) and reads back: nlohmann::json (Debian's
// nlohmann-json3-dev) behind one writer and one strict reader, so that
// numbers are written and read as JSON has them, whatever the C and C++
// locales of the application the elements run in.
#pragma once

#include <cstddef>
#include <string>

#include <nlohmann/json.hpp>

namespace aeromosaic {

// Objects keep their keys in the order they were set: the files' documented
// order.
using Json = nlohmann::ordered_json;

// Deepest nesting of arrays and objects the reader accepts.
constexpr int kJsonMaxDepth = 64;

// One line of compact JSON: numbers in their shortest form that reads back
// to the same double, non-finite numbers as null, bytes that are not UTF-8
// as U+FFFD. Never throws.
std::string dump_json(const Json& j);

// Why a text is not JSON, and where: the 1-based line and column of the
// character the parser stopped at (0 where the fault has no one place: a
// number beyond a double's range, nesting too deep), and what it found.
struct JsonError {
  std::size_t line = 0;
  std::size_t column = 0;
  std::string what;
};

// Parses one JSON document strictly (RFC 8259: no comments, nothing after
// it but whitespace, at most kJsonMaxDepth nested arrays and objects, UTF-8
// strings). Returns false with `error` set on malformed input; never throws
// (but std::bad_alloc).
bool parse_json(const std::string& text, Json& out, JsonError* error = nullptr);

// A file holding one JSON document (the mosaic sidecar). Throws
// std::runtime_error when it cannot be read, or "PATH:LINE:COLUMN: what"
// when it is not JSON.
Json read_json_file(const std::string& path);

}  // namespace aeromosaic
