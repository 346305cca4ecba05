#pragma once
/// \file The web view's files (HTML, JS, CSS, the vendored Leaflet), embedded at build time by
/// mapdb/web/embed_assets.cmake.

#include <cstddef>
#include <string>
#include <vector>

namespace mozard::mapdb::web {

struct Asset {
  const char* path;           ///< URL path, e.g. "/web/view.js"
  const unsigned char* data;  ///< the file's bytes
  std::size_t size;
};

/// Every embedded file.
const std::vector<Asset>& Assets();

}  // namespace mozard::mapdb::web
