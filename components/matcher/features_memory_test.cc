// ExtractFeatures keeps the memory of OpenCV's scale space between calls
// (RetainExtractionMemory, features.cc), on the main thread and on worker threads alike.

#include <gtest/gtest.h>

#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include "emloc/core/process.h"
#include "emloc/matcher/features.h"
#include "emloc/matcher/image_input.h"
#include "tests/testing/test_env.h"

namespace emloc::matcher {
namespace {

// The pose matcher extracts on worker threads, whose malloc arenas are not the main one: there
// glibc deletes and shrinks heaps by its own rules (M_TOP_PAD), not the trim threshold, so
// without RetainExtractionMemory's settings every extraction faulted most of its scale space in
// again (load test: 5,000-7,400 faults per request against 1,900 with them). Four extractions of
// a REAL bundled corridor frame on one worker thread: the later ones fault far fewer pages in
// than the first.
TEST(FeaturesTest, ExtractionOnAWorkerThreadReusesItsMemory) {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  GTEST_SKIP() << "the sanitizer's own allocator ignores glibc's mallopt settings";
#endif
  const std::string bytes = testing::ReadFile(testing::SourceDir() / "data/sample/corridor_floor1/frame00002.jpg");
  ASSERT_FALSE(bytes.empty());
  std::string error;
  const auto gray = DecodeQueryImage(std::vector<uint8_t>(bytes.begin(), bytes.end()), {}, &error);
  ASSERT_TRUE(gray) << error;
  std::vector<long> faults;
  size_t keypoints = 0;
  std::thread worker([&] {
    for (int i = 0; i < 4; ++i) {
      const long before = core::MinorPageFaults();
      keypoints = ExtractFeatures(*gray, {}).keypoints.size();
      faults.push_back(core::MinorPageFaults() - before);
    }
  });
  worker.join();
  ASSERT_EQ(faults.size(), 4u);
  EXPECT_GT(keypoints, 100u);
  const double later = (faults[1] + faults[2] + faults[3]) / 3.0;
  std::cout << keypoints << " keypoints; minor page faults per extraction on a worker thread: " << faults[0] << ", "
            << faults[1] << ", " << faults[2] << ", " << faults[3] << "\n";
  // Measured: about 30,000 for the first, then 1,400-1,700 on average with the settings and
  // 5,400-6,100 without them.
  EXPECT_LT(later, faults[0] / 8.0);
}

}  // namespace
}  // namespace emloc::matcher
