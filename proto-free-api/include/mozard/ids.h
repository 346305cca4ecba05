#pragma once
/// \file Typed integer ids: a session id cannot be passed where a vertex id is expected.

#include <cstdint>
#include <functional>

namespace mozard {

template <typename Tag>
struct Id {
  std::int64_t value = -1;  ///< -1 means "no id"

  constexpr Id() = default;
  constexpr explicit Id(std::int64_t v) : value(v) {}
  constexpr bool valid() const { return value >= 0; }

  friend constexpr bool operator==(Id a, Id b) { return a.value == b.value; }
  friend constexpr bool operator!=(Id a, Id b) { return a.value != b.value; }
  friend constexpr bool operator<(Id a, Id b) { return a.value < b.value; }
};

struct SessionTag {};
struct VertexTag {};
struct TileTag {};
struct LandmarkTag {};
struct ElementTag {};

using SessionId = Id<SessionTag>;    ///< one recorded drive in the map
using VertexId = Id<VertexTag>;      ///< one pose of a session's trajectory in the map
using TileId = Id<TileTag>;          ///< one square tile of the map
using LandmarkId = Id<LandmarkTag>;  ///< one visual landmark
using ElementId = Id<ElementTag>;    ///< any map element (spline, raw points, landmark, plugin blob)

}  // namespace mozard

namespace std {
template <typename Tag>
struct hash<mozard::Id<Tag>> {
  size_t operator()(mozard::Id<Tag> id) const noexcept { return std::hash<std::int64_t>()(id.value); }
};
}  // namespace std
