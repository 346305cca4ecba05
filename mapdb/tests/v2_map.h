#pragma once
// A schema-2 map file written the way MOZARD wrote it before schema 3 (one shared element R*Tree
// with a layer column, format 1 payloads), for the migration tests of the library and the CLI.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <string>
#include <vector>

#include "mozard/mapdb/map_store.h"
#include "store_impl.h"

namespace mozard::mapdb::test {

/// A schema-2 map written the way version 2 wrote it: one shared element R*Tree with a layer
/// column, format 1 payloads (f32 offsets), a plugin layer.
inline void WriteVersion2Map(const std::string& path, const CurbSpline& spline,
                             const CurbPoints& points, const VisualLandmark& landmark,
                             const GenericElement& generic) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  std::string error;
  ASSERT_TRUE(internal::Migrate(db, 0, 2, &error)) << error;
  ASSERT_TRUE(internal::Exec(
      db,
      "UPDATE schema_version SET version = 2;"
      "INSERT INTO meta VALUES ('format','mozard-map'),('tile_size_m','50'),"
      "('origin_x','0'),('origin_y','0'),('name','v2'),('created','2026');"
      "INSERT INTO sessions(id,name,date,conditions,added,vertex_count,element_count) VALUES "
      "(1,'s','','[]','',1,4);"
      "INSERT INTO tiles(id,ix,iy) VALUES (1,0,0);"
      "INSERT INTO vertices(id,session_id,stamp_ns,x,y,z,qx,qy,qz,qw,tile_id,yaw)"
      " VALUES (1,1,5,3,4,0,0,0,0,1,1,0);"
      "INSERT INTO vertex_box VALUES (1,3,3,4,4,1);"
      "INSERT INTO layers(id,name,kind) VALUES (4,'poles',4);",
      &error))
      << error;
  struct Row {
    std::int64_t id, layer;
    std::vector<std::uint8_t> data;
    double box[6];
    int observations;
  };
  std::vector<Row> rows;
  rows.push_back({10, 1, internal::EncodeSplineV1(spline), {}, 0});
  BoundingBox(spline, rows.back().box);
  rows.push_back({11, 2, internal::EncodePointsV1(points), {}, 0});
  BoundingBox(points, rows.back().box);
  rows.push_back({12, 3, internal::EncodeLandmark(landmark), {}, landmark.observation_count});
  BoundingBox(landmark, rows.back().box);
  rows.push_back({13, 4, internal::EncodeGeneric(generic), {}, 0});
  for (int i = 0; i < 3; ++i) {
    rows.back().box[i] = generic.box_min[i], rows.back().box[i + 3] = generic.box_max[i];
  }
  for (const Row& r : rows) {
    internal::Statement e(db,
                          "INSERT INTO elements(id,layer_id,session_id,vertex_id,tile_id,"
                          "observations,data) VALUES (?1,?2,1,1,1,?3,?4)",
                          &error);
    ASSERT_TRUE(e.ok()) << error;
    e.Bind(1, r.id);
    e.Bind(2, r.layer);
    e.Bind(3, r.observations);
    e.Bind(4, r.data);
    ASSERT_TRUE(e.Run(db, "element", &error)) << error;
    internal::Statement b(db, "INSERT INTO element_box VALUES (?1,?2,?3,?4,?5,?6,?7,?8,1)",
                          &error);
    ASSERT_TRUE(b.ok()) << error;
    b.Bind(1, r.id);
    for (int i = 0; i < 3; ++i) {
      b.Bind(2 + 2 * i, static_cast<double>(internal::FloatDown(r.box[i])));
      b.Bind(3 + 2 * i, static_cast<double>(internal::FloatUp(r.box[i + 3])));
    }
    b.Bind(8, r.layer);
    ASSERT_TRUE(b.Run(db, "box", &error)) << error;
  }
  sqlite3_close(db);
}

}  // namespace mozard::mapdb::test
