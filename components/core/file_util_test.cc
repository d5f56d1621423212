#include "emloc/core/file_util.h"

#include <fcntl.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <fstream>

#include "tests/testing/test_env.h"

namespace emloc::core {
namespace {

namespace fs = std::filesystem;

TEST(FileIdentityTest, ChangesWhenThePathIsReplacedOrRewritten) {
  testing::TempDir dir;
  const fs::path path = dir.path() / "map.emloc";
  std::ofstream(path) << "version one";
  const std::optional<FileIdentity> first = FileIdentity::Of(path);
  ASSERT_TRUE(first);
  EXPECT_EQ(FileIdentity::Of(path), first);  // nothing changed
  EXPECT_EQ(first->size, 11u);
  // The descriptor of the same file has the path's identity.
  const int fd = ::open(path.c_str(), O_RDONLY);
  ASSERT_GE(fd, 0);
  EXPECT_EQ(FileIdentity::OfDescriptor(fd), first);
  // An atomic replace: another inode; the open descriptor still names the old file.
  std::string error;
  ASSERT_TRUE(WriteFileAtomically(path, "version two", &error)) << error;
  const std::optional<FileIdentity> replaced = FileIdentity::Of(path);
  ASSERT_TRUE(replaced);
  EXPECT_NE(*replaced, *first);
  EXPECT_EQ(FileIdentity::OfDescriptor(fd), first);
  ::close(fd);
  // Rewritten in place with other contents: another size.
  std::ofstream(path, std::ios::trunc) << "version three, longer";
  EXPECT_NE(FileIdentity::Of(path), replaced);
  EXPECT_FALSE(FileIdentity::Of(dir.path() / "absent.emloc"));
  EXPECT_FALSE(FileIdentity::OfDescriptor(-1));
}

}  // namespace
}  // namespace emloc::core
