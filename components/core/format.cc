#include "components/core/format.h"

#include <cstdio>

namespace emloc::core {

std::string Num(double value, int significant_digits) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*g", significant_digits, value);
  return buffer;
}

}  // namespace emloc::core
