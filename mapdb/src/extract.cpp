// ExtractMap: a box of a map into a new SQLite map (docs/mapdb.md, "Extracts").
#include "mozard/mapdb/extract.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <unordered_map>

#include "store_impl.h"

namespace mozard::mapdb {
namespace {
bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}
}  // namespace

bool ExtractBox::IsValid(std::string* error) const {
  if (!std::isfinite(min_x) || !std::isfinite(min_y) || !std::isfinite(max_x) ||
      !std::isfinite(max_y)) {
    return SetError(error, "box: the corners must be finite");
  }
  if (!(min_x <= max_x) || !(min_y <= max_y)) {
    return SetError(error, "box: needs min_x <= max_x and min_y <= max_y");
  }
  return true;
}

bool ExtractMap(const MapStore& source, const ExtractBox& box, const std::string& destination,
                ExtractSummary* summary, OpenStatus* status, std::string* error) {
  *summary = ExtractSummary();
  *status = OpenStatus::kFailed;
  if (!source.is_open()) return SetError(error, "map not open");
  if (!box.IsValid(error)) return false;
  if (IsDatabaseUrl(destination)) {
    return SetError(error, PrintableLocation(destination) +
                               ": an extract is an SQLite map file, not a database");
  }
  MapStore::Impl* impl = source.impl();
  if (!impl->RefreshLayers(error)) {
    *status = impl->status;
    return false;
  }
  MapCreateOptions options;
  options.tile_size_m = source.info().tile_size_m;
  options.origin_x = source.info().origin_x;
  options.origin_y = source.info().origin_y;
  options.geo_reference = source.info().geo_reference;
  options.name = source.info().name + " (extract)";
  MapStore out;
  if (!out.Create(destination, options, error)) {
    *status = out.status();
    return false;
  }
  auto fail = [&](const std::string& message) {
    out.Close();
    std::error_code ec;
    for (const char* suffix : {"", "-wal", "-shm"}) {
      std::filesystem::remove(destination + suffix, ec);
    }
    if (error) *error = message;
    return false;
  };
  std::vector<SessionRecord> sessions;
  std::string why;
  if (!source.Sessions(&sessions, &why)) return fail(why);
  const internal::Box region{box.min_x, box.min_y, box.max_x, box.max_y};
  for (const SessionRecord& session : sessions) {
    QueryResult elements;
    std::vector<MapVertex> in_box;
    if (!impl->QueryBox(region, {}, {session.id.value}, nullptr, &elements, nullptr, &why) ||
        !impl->VerticesInBox(region, {session.id.value}, &in_box, &why)) {
      return fail(why);
    }
    if (elements.size() == 0 && in_box.empty()) continue;
    // The vertices: those in the box and those the elements refer to, in time order.
    std::vector<MapVertex> all;
    if (!source.SessionVertices(session.id, &all, &why)) return fail(why);
    std::unordered_map<std::int64_t, bool> wanted;
    for (const auto& v : in_box) wanted[v.id.value] = true;
    auto want = [&](VertexId id) {
      if (id.valid()) wanted[id.value] = true;
    };
    for (const auto& e : elements.curb_splines) want(e.source_vertex);
    for (const auto& e : elements.curb_points) want(e.source_vertex);
    for (const auto& e : elements.landmarks) want(e.source_vertex);
    for (const auto& e : elements.generic) want(e.source_vertex);
    std::vector<MapVertex> vertices;
    for (const auto& v : all) {
      if (wanted.count(v.id.value)) vertices.push_back(v);
    }
    SessionWriter w(&out);
    SessionRecord record = session;
    std::vector<VertexId> new_ids;
    if (!w.AddSession(record, vertices, nullptr, &new_ids, &why)) return fail(why);
    std::unordered_map<std::int64_t, VertexId> id_of;
    for (std::size_t i = 0; i < vertices.size(); ++i) id_of[vertices[i].id.value] = new_ids[i];
    auto remap = [&](auto element) {
      element.source_vertex =
          element.source_vertex.valid() ? id_of[element.source_vertex.value] : VertexId();
      return element;
    };
    for (const auto& e : elements.curb_splines) w.AddCurbSpline(remap(e));
    for (const auto& e : elements.curb_points) w.AddCurbPoints(remap(e));
    for (const auto& e : elements.landmarks) w.AddLandmark(remap(e));
    for (const auto& e : elements.generic) w.AddGeneric(remap(e));
    if (!w.Commit(&why)) return fail("session '" + session.name + "': " + why);
    summary->sessions++;
    summary->vertices += static_cast<std::int64_t>(vertices.size());
    summary->elements += static_cast<std::int64_t>(elements.size());
  }
  *status = OpenStatus::kOk;
  return true;
}

}  // namespace mozard::mapdb
