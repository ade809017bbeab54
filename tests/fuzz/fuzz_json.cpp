// Fuzz target: the engine's one JSON reader (io/json.h), which every project
// file reader builds on. A failure must say why; whatever it accepts must
// survive the engine's writer and a second read unchanged.
#include <cstddef>
#include <cstdint>
#include <string>

#include "io/json.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  aeromosaic::Json v;
  aeromosaic::JsonError error;
  if (!aeromosaic::parse_json(text, v, &error)) {
    if (error.what.empty() || !v.is_null()) __builtin_trap();
    return 0;
  }
  aeromosaic::Json back;
  if (!aeromosaic::parse_json(aeromosaic::dump_json(v), back) || back != v) __builtin_trap();
  return 0;
}
