// ColmapDatabase::ReadVerifiedPartnerCounts on a hand-made database with COLMAP's table layout
// (the real one is exercised by map_build_test (tools/map)'s no-overlap case, which runs colmap).

#include "emloc/mapping/colmap_database.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include "emloc/mapping/colmap_database_testing.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

using testing_db::CreateImageTables;
using testing_db::Exec;
using testing_db::PairId;

TEST(ColmapDatabase, VerifiedPartnerCounts) {
  testing::TempDir dir;
  const auto path = dir.path() / "database.db";
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.string().c_str(), &db), SQLITE_OK);
  CreateImageTables(db);
  Exec(db, "CREATE TABLE two_view_geometries (pair_id INTEGER PRIMARY KEY, rows INTEGER)");
  Exec(db, "INSERT INTO images VALUES (1, 't/a.png', 1), (2, 't/b.png', 1), (3, 't/c.png', 1), "
           "(4, 't/d.png', 1)");
  Exec(db, "INSERT INTO two_view_geometries VALUES (" + std::to_string(PairId(1, 2)) + ", 40), (" +
               std::to_string(PairId(2, 4)) + ", 25), (" + std::to_string(PairId(1, 3)) + ", 0)");
  sqlite3_close(db);

  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(path, &error)) << error;
  const auto counts = database.ReadVerifiedPartnerCounts(&error);
  ASSERT_TRUE(counts) << error;
  const std::map<uint32_t, size_t> expected = {{1, 1}, {2, 2}, {4, 1}};  // 3: no verified pair
  EXPECT_EQ(*counts, expected);

  ColmapDatabase closed;
  EXPECT_FALSE(closed.ReadVerifiedPartnerCounts(&error));
  EXPECT_NE(error.find("not open"), std::string::npos);
}

TEST(ColmapDatabase, MissingTwoViewTableIsAnError) {
  testing::TempDir dir;
  const auto path = dir.path() / "database.db";
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.string().c_str(), &db), SQLITE_OK);
  CreateImageTables(db);
  sqlite3_close(db);
  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(path, &error)) << error;
  EXPECT_FALSE(database.ReadVerifiedPartnerCounts(&error));
  EXPECT_NE(error.find("two_view_geometries"), std::string::npos) << error;
}

}  // namespace
}  // namespace emloc::mapping
