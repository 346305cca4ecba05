# The localizer of the daemon integration tests: curbstones on the map's raw curb points.
plugins:
  curbstones: {}
