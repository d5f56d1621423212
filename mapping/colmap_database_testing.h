#pragma once

// Test helpers for hand-made COLMAP databases (COLMAP 3.x table layout): run SQL, and the
// two_view_geometries pair id of two images.

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <algorithm>
#include <cstdint>
#include <string>

namespace emloc::mapping::testing_db {

inline void Exec(sqlite3* db, const std::string& sql) {
  char* message = nullptr;
  ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &message), SQLITE_OK)
      << (message ? message : "") << " in " << sql;
}

// COLMAP's pair id: smaller id * 2147483647 + larger id.
inline int64_t PairId(int64_t a, int64_t b) { return std::min(a, b) * 2147483647 + std::max(a, b); }

// The images / keypoints / descriptors tables ColmapDatabase::Open checks for.
inline void CreateImageTables(sqlite3* db) {
  Exec(db, "CREATE TABLE images (image_id INTEGER PRIMARY KEY, name TEXT, camera_id INTEGER)");
  Exec(db, "CREATE TABLE keypoints (image_id INTEGER, rows INTEGER, cols INTEGER, data BLOB)");
  Exec(db, "CREATE TABLE descriptors (image_id INTEGER, rows INTEGER, cols INTEGER, data BLOB)");
}

}  // namespace emloc::mapping::testing_db
