#pragma once

// The sensing streams' topic names; all topic names live in
// components/runtime/topic_names.h.

#include "emloc/runtime/topic_names.h"

namespace emloc::sensing {

using runtime::GroundTruthTopic;
using runtime::ImuTopic;
using runtime::kSensorDepth;
using runtime::kWifiDepth;
using runtime::MagneticTopic;
using runtime::WifiTopic;

}  // namespace emloc::sensing
