// SessionWriter: one session in one transaction.
#include <cmath>
#include <cstdio>
#include <utility>
#include <ctime>
#include <nlohmann/json.hpp>
#include <unordered_set>

#include "mozard/mapdb/map_store.h"
#include "store_impl.h"

namespace mozard::mapdb {

using internal::Statement;

struct SessionWriter::State {
  internal::Transaction tx;
  std::unordered_set<std::int64_t> vertices;  ///< this session's vertex ids
  bool started = false;
  bool pg = false;         ///< PostgreSQL: the transaction is the connection's (pg_store.cpp)
  bool pg_active = false;  ///< PostgreSQL: BEGIN done, no COMMIT or ROLLBACK yet
  explicit State(sqlite3* db) : tx(db) {}
  bool active() const { return pg ? pg_active : tx.active(); }
};

namespace {
bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

bool Finite(const double box[6]) {
  for (int i = 0; i < 6; ++i) {
    if (!std::isfinite(box[i])) return false;
  }
  return box[0] <= box[3] && box[1] <= box[4] && box[2] <= box[5];
}
}  // namespace

SessionWriter::SessionWriter(MapStore* store) : store_(store) {}

SessionWriter::~SessionWriter() { Rollback(); }

void SessionWriter::Rollback() {
  if (state_ && store_->impl()) {
    if (state_->pg && state_->pg_active) internal::pg::Rollback(store_->impl());
    state_->pg_active = false;
    state_->tx.Rollback();             // no-op when a failed COMMIT rolled back already
    store_->impl()->tile_ids.clear();  // tiles of the rolled back transaction are gone
    std::string ignored;
    store_->impl()->LoadLayers(&ignored);  // a layer registered in the transaction is gone
  }
  state_.reset();
}

void SessionWriter::Fail(const std::string& message) {
  if (error_.empty()) error_ = message;
  last_element_ = ElementId();
}

bool SessionWriter::AddSession(const SessionRecord& record, const std::vector<MapVertex>& vertices,
                               SessionId* session, std::vector<VertexId>* vertex_ids,
                               std::string* error) {
  if (!store_ || !store_->is_open()) return SetError(error, "map not open");
  if (store_->read_only()) return SetError(error, store_->path() + ": opened read-only");
  if (state_) return SetError(error, "AddSession: called twice on one writer");
  if (record.name.empty()) return SetError(error, "session name: must not be empty");
  MapStore::Impl* impl = store_->impl();
  sqlite3* db = impl->db;
  state_ = std::make_unique<State>(db);
  state_->started = true;
  impl->tile_ids.clear();  // another connection may have changed the tiles since
  int code = 0;
  std::string why;
  if (impl->pg) {
    state_->pg = true;
    if (!internal::pg::Begin(impl, &why)) {
      Fail(why);
      return SetError(error, why);
    }
    state_->pg_active = true;
    bool exists = false;
    std::int64_t id = 0;
    if (!internal::pg::InsertSession(impl, record, static_cast<std::int64_t>(vertices.size()), &id,
                                     &exists, &why)) {
      Fail(exists ? "session '" + record.name + "' exists" : why);
      return SetError(error, exists ? "session '" + record.name +
                                          "' is already in the map (remove it first or choose "
                                          "another name)"
                                    : why);
    }
    session_ = SessionId(id);
    if (vertex_ids) vertex_ids->clear();
    for (std::size_t i = 0; i < vertices.size(); ++i) {
      const MapVertex& v = vertices[i];
      if (!v.T_MB.translation().allFinite() || !v.T_MB.rotation().coeffs().allFinite()) {
        Fail("vertex " + std::to_string(i) + ": pose is not finite");
        return SetError(error, error_);
      }
    }
    std::vector<std::int64_t> ids;
    if (!internal::pg::InsertVertices(impl, session_.value, vertices, &ids, &why)) {
      Fail(why);
      return SetError(error, why);
    }
    for (std::int64_t vid : ids) {
      state_->vertices.insert(vid);
      if (vertex_ids) vertex_ids->push_back(VertexId(vid));
    }
    if (session) *session = session_;
    return true;
  }
  if (!state_->tx.Begin(true, &why, &code)) {
    impl->SetStatusFromCode(code);
    Fail(why);
    return SetError(error, store_->path() + ": " + why);
  }
  Statement* find = impl->Prepared("SELECT id FROM sessions WHERE name = ?1", &why);
  if (!find) return SetError(error, why);
  find->Bind(1, record.name);
  const bool exists = find->Step() == SQLITE_ROW;
  find->Reset();
  if (exists) {
    Fail("session '" + record.name + "' exists");
    return SetError(error, "session '" + record.name +
                               "' is already in the map (remove it first or choose another name)");
  }
  nlohmann::json conditions = record.conditions;
  Statement* ins = impl->Prepared(
      "INSERT INTO sessions(name, date, conditions, added, vertex_count) VALUES (?1,?2,?3,?4,?5)",
      &why);
  if (!ins) return SetError(error, why);
  ins->Bind(1, record.name);
  ins->Bind(2, record.date);
  ins->Bind(3, conditions.dump());
  ins->Bind(4, internal::NowUtc());
  ins->Bind(5, static_cast<std::int64_t>(vertices.size()));
  if (!ins->Run(db, "adding the session", &why)) {
    Fail(why);
    return SetError(error, why);
  }
  session_ = SessionId(sqlite3_last_insert_rowid(db));
  Statement* vins = impl->Prepared(
      "INSERT INTO vertices(session_id, stamp_ns, x, y, z, qx, qy, qz, qw, tile_id, yaw)"
      " VALUES (?1,?2,?3,?4,?5,?6,?7,?8,?9,?10,?11)",
      &why);
  Statement* bins = impl->Prepared(
      "INSERT INTO vertex_box(id, min_x, max_x, min_y, max_y, session_id) VALUES "
      "(?1,?2,?3,?4,?5,?6)",
      &why);
  if (!vins || !bins) return SetError(error, why);
  if (vertex_ids) vertex_ids->clear();
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    const MapVertex& v = vertices[i];
    const Eigen::Vector3d& t = v.T_MB.translation();
    const Eigen::Quaterniond& q = v.T_MB.rotation();
    if (!t.allFinite() || !q.coeffs().allFinite()) {
      Fail("vertex " + std::to_string(i) + ": pose is not finite");
      return SetError(error, error_);
    }
    std::int64_t tile = 0;
    if (!impl->TileId(impl->TileOf(t.x(), t.y()), &tile, &why)) {
      Fail(why);
      return SetError(error, why);
    }
    vins->Bind(1, session_.value);
    vins->Bind(2, v.stamp.ns);
    vins->Bind(3, t.x());
    vins->Bind(4, t.y());
    vins->Bind(5, t.z());
    vins->Bind(6, q.x());
    vins->Bind(7, q.y());
    vins->Bind(8, q.z());
    vins->Bind(9, q.w());
    vins->Bind(10, tile);
    vins->Bind(11, v.T_MB.yaw());
    if (!vins->Run(db, "adding vertex " + std::to_string(i), &why)) {
      Fail(why);
      return SetError(error, why);
    }
    const std::int64_t id = sqlite3_last_insert_rowid(db);
    bins->Bind(1, id);
    bins->Bind(2, static_cast<double>(internal::FloatDown(t.x())));
    bins->Bind(3, static_cast<double>(internal::FloatUp(t.x())));
    bins->Bind(4, static_cast<double>(internal::FloatDown(t.y())));
    bins->Bind(5, static_cast<double>(internal::FloatUp(t.y())));
    bins->Bind(6, session_.value);
    if (!bins->Run(db, "indexing vertex " + std::to_string(i), &why)) {
      Fail(why);
      return SetError(error, why);
    }
    state_->vertices.insert(id);
    if (vertex_ids) vertex_ids->push_back(VertexId(id));
  }
  if (session) *session = session_;
  return true;
}

bool SessionWriter::AddElement(const std::string& layer, int kind, VertexId vertex,
                               const double box[6], const std::vector<std::uint8_t>& data,
                               int observation_count) {
  last_element_ = ElementId();
  if (!error_.empty()) return false;
  if (!state_ || !state_->active()) {
    Fail("Add* before AddSession (or after Commit)");
    return false;
  }
  if (!Finite(box)) {
    Fail("layer '" + layer + "': element with an empty or non-finite bounding box");
    return false;
  }
  if (vertex.valid() && !state_->vertices.count(vertex.value)) {
    Fail("layer '" + layer + "': source vertex " + std::to_string(vertex.value) +
         " is not a vertex of this session");
    return false;
  }
  MapStore::Impl* impl = store_->impl();
  sqlite3* db = impl->db;
  std::string why;
  std::int64_t layer_id = 0, tile = 0;
  if (!impl->LayerId(layer, kind, &layer_id, &why) ||
      (!impl->pg && !impl->TileId(impl->TileOf(0.5 * (box[0] + box[3]), 0.5 * (box[1] + box[4])), &tile, &why))) {
    Fail(why);
    return false;
  }
  if (impl->pg) {
    std::int64_t id = 0;
    if (!internal::pg::InsertElement(impl, layer_id, session_.value, vertex, box, data,
                                     observation_count, &id, &why)) {
      Fail(why);
      return false;
    }
    last_element_ = ElementId(id);
    ++elements_;
    return true;
  }
  Statement* ins = impl->Prepared(
      "INSERT INTO elements(layer_id, session_id, vertex_id, tile_id, observations, data)"
      " VALUES (?1,?2,?3,?4,?5,?6)",
      &why);
  Statement* bins = impl->Prepared("INSERT INTO " + internal::BoxTable(layer_id) +
                                       "(id, min_x, max_x, min_y, max_y, min_z, max_z, session_id)"
                                       " VALUES (?1,?2,?3,?4,?5,?6,?7,?8)",
                                   &why);
  if (!ins || !bins) {
    Fail(why);
    return false;
  }
  ins->Bind(1, layer_id);
  ins->Bind(2, session_.value);
  if (vertex.valid())
    ins->Bind(3, vertex.value);
  else
    ins->BindNull(3);
  ins->Bind(4, tile);
  ins->Bind(5, observation_count);
  ins->Bind(6, data);
  if (!ins->Run(db, "adding an element of layer '" + layer + "'", &why)) {
    impl->SetStatusFromCode(sqlite3_extended_errcode(db));
    Fail(why);
    return false;
  }
  const std::int64_t id = sqlite3_last_insert_rowid(db);
  bins->Bind(1, id);
  for (int i = 0; i < 3; ++i) {
    bins->Bind(2 + 2 * i, static_cast<double>(internal::FloatDown(box[i])));
    bins->Bind(3 + 2 * i, static_cast<double>(internal::FloatUp(box[i + 3])));
  }
  bins->Bind(8, session_.value);
  if (!bins->Run(db, "indexing an element of layer '" + layer + "'", &why)) {
    impl->SetStatusFromCode(sqlite3_extended_errcode(db));
    Fail(why);
    return false;
  }
  last_element_ = ElementId(id);
  ++elements_;
  return true;
}

void SessionWriter::AddCurbSpline(const CurbSpline& spline) {
  if (!internal::Encodable(spline)) {
    Fail(
        "curb spline: needs degree in [1, 255], at least degree + 1 control points, "
        "control points + degree + 1 finite non-decreasing knots and finite coordinates within "
        "1e9 m");
    return;
  }
  // The box of what is stored (coordinates on the 1 mm grid), so that it contains what a query
  // gives back.
  const std::vector<std::uint8_t> data = internal::EncodeSpline(spline);
  CurbSpline stored;
  if (!internal::DecodeSpline(data.data(), data.size(), &stored)) {
    Fail("curb spline: encoding failed");
    return;
  }
  double box[6];
  BoundingBox(stored, box);
  AddElement(layers::kCurbSplines, internal::kSpline, spline.source_vertex, box, data, 0);
}

void SessionWriter::AddCurbPoints(const CurbPoints& points) {
  if (points.points.empty() || !internal::Encodable(points)) {
    Fail("curb points: empty point set, or coordinates not finite or beyond 1e9 m");
    return;
  }
  const std::vector<std::uint8_t> data = internal::EncodePoints(points);
  CurbPoints stored;
  if (!internal::DecodePoints(data.data(), data.size(), &stored)) {
    Fail("curb points: encoding failed");
    return;
  }
  double box[6];
  BoundingBox(stored, box);
  AddElement(layers::kCurbPoints, internal::kPoints, points.source_vertex, box, data, 0);
}

void SessionWriter::AddLandmark(const VisualLandmark& landmark) {
  if (landmark.descriptor_bytes <= 0 || landmark.descriptor_bytes > 65535 ||
      landmark.descriptors.empty() ||
      landmark.descriptors.size() % static_cast<std::size_t>(landmark.descriptor_bytes) != 0 ||
      landmark.descriptors.size() / static_cast<std::size_t>(landmark.descriptor_bytes) > 65535) {
    Fail("landmark: descriptors must be n * descriptor_bytes bytes with 1 <= n <= 65535");
    return;
  }
  double box[6];
  BoundingBox(landmark, box);
  AddElement(layers::kLandmarks, internal::kLandmark, landmark.source_vertex, box,
             internal::EncodeLandmark(landmark), landmark.observation_count);
}

void SessionWriter::AddGeneric(const GenericElement& element) {
  if (element.layer.empty()) {
    Fail("generic element: empty layer name");
    return;
  }
  static const char* const kBuiltin[] = {layers::kCurbSplines, layers::kCurbPoints,
                                         layers::kLandmarks};
  for (const char* builtin : kBuiltin) {
    if (element.layer == builtin) {
      Fail("generic element: layer '" + element.layer + "' is a built-in layer");
      return;
    }
  }
  double box[6];
  for (int i = 0; i < 3; ++i) box[i] = element.box_min[i], box[i + 3] = element.box_max[i];
  AddElement(element.layer, internal::kGeneric, element.source_vertex, box,
             internal::EncodeGeneric(element), 0);
}

void SessionWriter::UpdateLandmark(LandmarkId id, int added_observations,
                                   const std::vector<std::uint8_t>& extra_descriptors) {
  last_element_ = ElementId();
  if (!error_.empty()) return;
  if (!state_ || !state_->active()) {
    Fail("UpdateLandmark before AddSession (or after Commit)");
    return;
  }
  MapStore::Impl* impl = store_->impl();
  std::string why;
  std::int64_t layer_id = 0;
  if (!impl->LayerId(layers::kLandmarks, 0, &layer_id, &why)) {
    Fail(why);
    return;
  }
  if (impl->pg) {
    std::vector<std::uint8_t> data;
    std::int64_t observations = 0;
    bool found = false;
    VisualLandmark l;
    if (!internal::pg::LockLandmark(impl, layer_id, id.value, &data, &observations, &found,
                                    &why)) {
      Fail(why);
      return;
    }
    if (!found) {
      Fail("UpdateLandmark: no landmark with id " + std::to_string(id.value));
      return;
    }
    if (!internal::DecodeLandmark(data.data(), data.size(), &l)) {
      Fail("UpdateLandmark: landmark " + std::to_string(id.value) + " has a corrupt payload");
      return;
    }
    const std::size_t n = static_cast<std::size_t>(l.descriptor_bytes);
    if (extra_descriptors.size() % n != 0 ||
        (l.descriptors.size() + extra_descriptors.size()) / n > 65535) {
      Fail("UpdateLandmark: extra descriptors must be a multiple of " + std::to_string(n) +
           " bytes");
      return;
    }
    l.descriptors.insert(l.descriptors.end(), extra_descriptors.begin(), extra_descriptors.end());
    if (!internal::pg::UpdateLandmark(impl, layer_id, id.value, internal::EncodeLandmark(l),
                                      observations + added_observations, &why)) {
      Fail(why);
      return;
    }
    last_element_ = ElementId(id.value);
    return;
  }
  Statement* get = impl->Prepared(
      "SELECT data, observations FROM elements WHERE id = ?1 AND layer_id = ?2", &why);
  if (!get) {
    Fail(why);
    return;
  }
  get->Bind(1, id.value);
  get->Bind(2, layer_id);
  if (get->Step() != SQLITE_ROW) {
    get->Reset();
    Fail("UpdateLandmark: no landmark with id " + std::to_string(id.value));
    return;
  }
  VisualLandmark l;
  std::size_t size = 0;
  const std::uint8_t* data = get->Blob(0, &size);
  const bool ok = internal::DecodeLandmark(data, size, &l);
  const std::int64_t observations = get->Int(1);
  get->Reset();
  if (!ok) {
    Fail("UpdateLandmark: landmark " + std::to_string(id.value) + " has a corrupt payload");
    return;
  }
  const std::size_t db = static_cast<std::size_t>(l.descriptor_bytes);
  if (extra_descriptors.size() % db != 0 ||
      (l.descriptors.size() + extra_descriptors.size()) / db > 65535) {
    Fail("UpdateLandmark: extra descriptors must be a multiple of " + std::to_string(db) +
         " bytes");
    return;
  }
  l.descriptors.insert(l.descriptors.end(), extra_descriptors.begin(), extra_descriptors.end());
  Statement* put =
      impl->Prepared("UPDATE elements SET data = ?1, observations = ?2 WHERE id = ?3", &why);
  if (!put) {
    Fail(why);
    return;
  }
  put->Bind(1, internal::EncodeLandmark(l));
  put->Bind(2, observations + added_observations);
  put->Bind(3, id.value);
  if (!put->Run(impl->db, "updating landmark " + std::to_string(id.value), &why)) {
    Fail(why);
    return;
  }
  last_element_ = ElementId(id.value);
}

bool SessionWriter::AdoptGeoReference(const GeoReference& geo, bool* adopted, std::string* error) {
  *adopted = false;
  if (!state_ || !state_->active()) return SetError(error, "AdoptGeoReference: no session was added");
  if (!error_.empty()) return SetError(error, error_);
  MapStore::Impl* impl = store_->impl();
  std::string why;
  if (impl->pg) {
    if (!internal::pg::AdoptGeoReference(impl, session_.value, geo, adopted, &why)) {
      Fail(why);
      return SetError(error, why);
    }
    geo_changed_ = geo_changed_ || *adopted;
    return true;
  }
  Statement* has_geo = impl->Prepared("SELECT COUNT(*) FROM meta WHERE key = 'geo_latitude_deg'", &why);
  Statement* others = impl->Prepared("SELECT COUNT(*) FROM sessions WHERE id != ?1", &why);
  if (!has_geo || !others) return SetError(error, why);
  const bool geo_known = has_geo->Step() == SQLITE_ROW && has_geo->Int(0) > 0;
  has_geo->Reset();
  others->Bind(1, session_.value);
  const bool other_sessions = others->Step() == SQLITE_ROW && others->Int(0) > 0;
  others->Reset();
  if (geo_known || other_sessions) return true;
  Statement* ins = impl->Prepared("INSERT INTO meta(key, value) VALUES (?1, ?2)", &why);
  if (!ins) return SetError(error, why);
  char buf[64];
  for (const auto& [key, value] : {std::pair<const char*, double>{"geo_latitude_deg", geo.latitude_deg},
                                   {"geo_longitude_deg", geo.longitude_deg},
                                   {"geo_altitude_m", geo.altitude_m}}) {
    std::snprintf(buf, sizeof(buf), "%.17g", value);
    ins->Bind(1, std::string(key));
    ins->Bind(2, std::string(buf));
    if (!ins->Run(impl->db, "writing the geo-reference", &why)) {
      Fail(why);
      return SetError(error, why);
    }
  }
  geo_changed_ = true;
  *adopted = true;
  return true;
}

bool SessionWriter::Commit(std::string* error) {
  if (!state_ || !state_->active()) return SetError(error, "Commit: no session was added");
  if (!error_.empty()) {
    Rollback();
    return SetError(error, error_);
  }
  MapStore::Impl* impl = store_->impl();
  std::string why;
  if (impl->pg) {
    if (!internal::pg::FinishSession(impl, session_.value, elements_, &why) ||
        !internal::pg::Commit(impl, &why)) {
      Rollback();
      return SetError(error, why);
    }
    state_->pg_active = false;
    state_.reset();
    if (geo_changed_ && !impl->LoadInfo(&why)) return SetError(error, why);
    return true;
  }
  Statement* count = impl->Prepared("UPDATE sessions SET element_count = ?1 WHERE id = ?2", &why);
  if (!count) return SetError(error, why);
  count->Bind(1, elements_);
  count->Bind(2, session_.value);
  int code = 0;
  if (!count->Run(impl->db, "finishing the session", &why) || !state_->tx.Commit(&why, &code)) {
    impl->SetStatusFromCode(code ? code : sqlite3_extended_errcode(impl->db));
    Rollback();
    return SetError(error, why);
  }
  impl->own_commits++;
  state_.reset();
  if (geo_changed_ && !impl->LoadInfo(&why)) return SetError(error, why);
  return true;
}

}  // namespace mozard::mapdb
