#pragma once
/// \file Extracts for vehicles: a region of a map (on either backend) copied into a new SQLite
/// map file, which a vehicle's daemon uses offline (docs/mapdb.md, "Extracts").

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "mozard/mapdb/map_store.h"

namespace mozard::mapdb {

/// The region: an axis-aligned box in M [m].
struct ExtractBox {
  double min_x = 0, min_y = 0, max_x = 0, max_y = 0;
  bool IsValid(std::string* error) const;
};

/// The region: a route (a polyline in M [m], at least 2 points) with a corridor: everything within
/// `corridor_m` of the route.
struct ExtractRoute {
  std::vector<std::array<double, 2>> points;
  double corridor_m = 20.0;
  bool IsValid(std::string* error) const;
};

struct ExtractSummary {
  std::int64_t sessions = 0;  ///< sessions with a vertex or an element in the region
  std::int64_t vertices = 0;  ///< vertices in the region, plus those elements refer to
  std::int64_t elements = 0;  ///< every element whose box meets the region, whole
};

/// Writes every element whose box meets `box` (the same test as a query: any query disc inside
/// the box gives the same elements on the extract as on the source), the vertices in the box and
/// the vertices those elements refer to, session by session (names, dates and conditions kept;
/// ids are new), into a new SQLite map at `destination` with the source's tile grid and
/// geo-reference. On failure nothing is left at `destination`; `*status` says why (kExists:
/// a file is there).
bool ExtractMap(const MapStore& source, const ExtractBox& box, const std::string& destination,
                ExtractSummary* summary, OpenStatus* status, std::string* error);

}  // namespace mozard::mapdb

namespace mozard::mapdb {
/// The same for a route with a corridor: every element whose box lies within `corridor_m` of the
/// route, the vertices within it and those the elements refer to. A query disc inside the
/// corridor gives the same elements on the extract as on the source.
bool ExtractMap(const MapStore& source, const ExtractRoute& route, const std::string& destination,
                ExtractSummary* summary, OpenStatus* status, std::string* error);
}  // namespace mozard::mapdb
