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

struct SessionWriter::State {
  std::unordered_set<std::int64_t> vertices;  ///< this session's vertex ids
  bool active = false;                        ///< the backend's transaction is open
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
  if (state_ && store_->impl() && store_->impl()->backend) {
    if (state_->active) store_->impl()->backend->Rollback();
    state_->active = false;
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
  internal::StoreBackend* backend = impl->backend.get();
  state_ = std::make_unique<State>();
  std::string why;
  if (!backend->Begin(&why)) {
    Fail(why);
    return SetError(error, why);
  }
  state_->active = true;
  bool exists = false;
  std::int64_t id = 0;
  if (!backend->InsertSession(record, static_cast<std::int64_t>(vertices.size()), &id, &exists,
                              &why)) {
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
  if (!backend->InsertVertices(session_.value, vertices, &ids, &why)) {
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

bool SessionWriter::AddElement(const std::string& layer, int kind, VertexId vertex,
                               const double box[6], const std::vector<std::uint8_t>& data,
                               int observation_count) {
  last_element_ = ElementId();
  if (!error_.empty()) return false;
  if (!state_ || !state_->active) {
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
  std::string why;
  std::int64_t layer_id = 0, id = 0;
  if (!impl->LayerId(layer, kind, &layer_id, &why) ||
      !impl->backend->InsertElement(layer_id, session_.value, vertex, box, data,
                                    observation_count, &id, &why)) {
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
  if (!state_ || !state_->active) {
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
  std::vector<std::uint8_t> data;
  std::int64_t observations = 0;
  bool found = false;
  if (!impl->backend->ReadLandmarkForUpdate(layer_id, id.value, &data, &observations, &found,
                                            &why)) {
    Fail(why);
    return;
  }
  if (!found) {
    Fail("UpdateLandmark: no landmark with id " + std::to_string(id.value));
    return;
  }
  VisualLandmark l;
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
  if (!impl->backend->UpdateLandmark(layer_id, id.value, internal::EncodeLandmark(l),
                                     observations + added_observations, &why)) {
    Fail(why);
    return;
  }
  last_element_ = ElementId(id.value);
}

bool SessionWriter::AdoptGeoReference(const GeoReference& geo, bool* adopted, std::string* error) {
  *adopted = false;
  if (!state_ || !state_->active) return SetError(error, "AdoptGeoReference: no session was added");
  if (!error_.empty()) return SetError(error, error_);
  internal::StoreBackend* backend = store_->impl()->backend.get();
  std::string why;
  bool has_geo = false, other_sessions = false;
  if (!backend->GeoState(session_.value, &has_geo, &other_sessions, &why)) {
    Fail(why);
    return SetError(error, why);
  }
  if (has_geo || other_sessions) return true;
  for (const auto& [key, value] :
       {std::pair<const char*, double>{"geo_latitude_deg", geo.latitude_deg},
        {"geo_longitude_deg", geo.longitude_deg},
        {"geo_altitude_m", geo.altitude_m}}) {
    if (!backend->InsertMeta(key, internal::FormatDouble(value), &why)) {
      Fail(why);
      return SetError(error, why);
    }
  }
  geo_changed_ = true;
  *adopted = true;
  return true;
}

bool SessionWriter::Commit(std::string* error) {
  if (!state_ || !state_->active) return SetError(error, "Commit: no session was added");
  if (!error_.empty()) {
    Rollback();
    return SetError(error, error_);
  }
  MapStore::Impl* impl = store_->impl();
  std::string why;
  if (!impl->backend->FinishSession(session_.value, elements_, &why) ||
      !impl->backend->Commit(&why)) {
    Rollback();
    return SetError(error, why);
  }
  state_->active = false;
  state_.reset();
  if (geo_changed_ && !impl->LoadInfo(&why)) return SetError(error, why);
  return true;
}

}  // namespace mozard::mapdb
