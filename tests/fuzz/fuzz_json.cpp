// Fuzz target: the strict JSON parser every project file reader builds on.
#include <cstddef>
#include <cstdint>
#include <string>

#include "io/json.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  aeromosaic::JsonValue v;
  std::string error;
  if (!aeromosaic::parse_json(text, v, &error) && error.empty()) __builtin_trap();  // a failure must say why
  return 0;
}
