// Minimal JSON: a streaming writer for the files the project writes
// (trajectory lines, sidecars) and a strict parser for the files it reads back.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace aeromosaic {

class JsonWriter {
 public:
  JsonWriter& begin_object();
  JsonWriter& end_object();
  JsonWriter& begin_array();
  JsonWriter& end_array();
  JsonWriter& key(const std::string& k);
  JsonWriter& value(const std::string& s);
  JsonWriter& value(const char* s);
  JsonWriter& value(double d);  // non-finite values are written as null
  JsonWriter& value(std::int64_t i);
  JsonWriter& value(int i) { return value(static_cast<std::int64_t>(i)); }
  JsonWriter& value(bool b);
  JsonWriter& null();
  // A value already written as JSON by another JsonWriter, inserted as is.
  JsonWriter& raw(const std::string& json);
  const std::string& str() const { return out_; }
  void clear();

 private:
  void separate();
  void write_string(const std::string& s);
  std::string out_;
  std::vector<bool> first_;  // per open container: nothing written yet
  bool after_key_ = false;
};

struct JsonValue {
  enum class Type { Null, Bool, Number, String, Array, Object };
  Type type = Type::Null;
  bool boolean = false;
  double number = 0.0;
  std::string string;
  std::vector<JsonValue> array;
  std::map<std::string, JsonValue> object;

  bool is_null() const { return type == Type::Null; }
  // Member lookup; nullptr when absent or when this is not an object.
  const JsonValue* find(const std::string& k) const;
};

// Parses one JSON document (trailing whitespace allowed). Returns false and
// sets `error` on malformed input; never throws, bounded nesting depth.
bool parse_json(const std::string& text, JsonValue& out, std::string* error = nullptr);

}  // namespace aeromosaic
