#pragma once

// The tools write JSON with the core's helpers (components/core/json.h); the names in this
// namespace are the same functions.

#include "emloc/core/json.h"

namespace emloc::tools {

using core::Dump;
using core::Fixed;
using core::Json;
using core::Real;
using core::WriteJsonFile;

}  // namespace emloc::tools
