#pragma once
/// \file Internal: element payload encoding (little endian; docs/mapdb.md, "Element payloads").
/// Decoders read every format version this build has written.

#include <cstdint>
#include <vector>

#include "mozard/map_elements.h"

namespace mozard::mapdb::internal {

/// Payload format bytes. Splines and raw points: 1 = f32 offsets (schema <= 2), 2 = 1 mm
/// quantized varint deltas (schema 3). Landmarks and generic elements: 1.
inline constexpr std::uint8_t kFormatFloat = 1;
inline constexpr std::uint8_t kFormatQuantized = 2;

std::vector<std::uint8_t> EncodeSpline(const CurbSpline& spline);
std::vector<std::uint8_t> EncodePoints(const CurbPoints& points);
std::vector<std::uint8_t> EncodeLandmark(const VisualLandmark& landmark);
std::vector<std::uint8_t> EncodeGeneric(const GenericElement& element);
bool DecodeSpline(const std::uint8_t* data, std::size_t size, CurbSpline* spline);
bool DecodePoints(const std::uint8_t* data, std::size_t size, CurbPoints* points);
bool DecodeLandmark(const std::uint8_t* data, std::size_t size, VisualLandmark* landmark);
bool DecodeGeneric(const std::uint8_t* data, std::size_t size, GenericElement* element);

/// The old (format 1) encoders, kept to test that old payloads still decode.
std::vector<std::uint8_t> EncodeSplineV1(const CurbSpline& spline);
std::vector<std::uint8_t> EncodePointsV1(const CurbPoints& points);

/// Whether the store can encode the geometry (finite, within the quantized range; a spline's
/// degree, counts and non-decreasing knots as its decoder requires them).
bool Encodable(const CurbSpline& spline);
bool Encodable(const CurbPoints& points);

/// Rounds a double box outward to floats (what the R*Tree stores, never smaller).
float FloatDown(double v);
float FloatUp(double v);

}  // namespace mozard::mapdb::internal
