#pragma once
/// \file The map store's element codec, public so that map builders (e.g. the curbstones plugin)
/// count bytes with the real encoding instead of a copy of its formula. Library
/// `mozard::mapdb_codec` (no SQLite; `mozard::mapdb` links it). Formats: docs/mapdb.md,
/// "Element payloads".
///
///   const std::int64_t bytes = mapdb::EncodedSize(spline);      // payload bytes in the map
///   const CurbSpline stored = mapdb::StoredForm(spline);        // what a query gives back
///
/// Curb splines and raw curb points are stored with coordinates quantized to kCoordinateQuantumM
/// (1 mm) on a grid fixed in M, so every coordinate comes back within half a quantum (0.5 mm per
/// axis, at most 0.87 mm in 3-D) of what was written, wherever in M the element is.

#include <cstdint>

#include "mozard/map_elements.h"

namespace mozard::mapdb {

/// The grid step of stored curb spline control points and raw curb points [m].
inline constexpr double kCoordinateQuantumM = 0.001;

/// Bytes of the element's payload (`elements.data`) as this build writes it. The store adds a row
/// (ids, indexes, the R*Tree entry) per element; `MapStore::Stats` measures that part.
std::int64_t EncodedSize(const CurbSpline& spline);
std::int64_t EncodedSize(const CurbPoints& points);
std::int64_t EncodedSize(const VisualLandmark& landmark);
std::int64_t EncodedSize(const GenericElement& element);

/// The element as the store gives it back: coordinates quantized to kCoordinateQuantumM, knots
/// as 32-bit floats (ids are kept). Returns the input unchanged for an element the store would
/// refuse (non-finite coordinates, wrong knot count).
CurbSpline StoredForm(const CurbSpline& spline);
CurbPoints StoredForm(const CurbPoints& points);

}  // namespace mozard::mapdb
