#pragma once

// Facts about the running process, for the evaluation tools' reports.

#include <sys/resource.h>

namespace emloc::core {

// Minor page faults of the whole process so far (all threads): each is a page the kernel mapped
// in, zeroed, for memory the process touched for the first time since it got it.
inline long MinorPageFaults() {
  rusage usage{};
  if (getrusage(RUSAGE_SELF, &usage) != 0) return 0;
  return usage.ru_minflt;
}

}  // namespace emloc::core
