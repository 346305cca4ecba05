# Occupancy layer (plugins/occupancy, docs/occupancy.md): each session's LiDAR scans integrated into
# OctoMap trees, one binary blob per session and tile in the map layer `occupancy`.
# Every key with its default; all in metres or seconds. As a block of the localizer config:
# `plugins: occupancy: {...}`; `mozard-map add-session MAP DIR --plugins occupancy` builds it.

# Map building.
map:
  resolution_m: 0.3         # voxel edge [m]
  tile_m: 100.0             # occupancy tile edge, grid anchored at M's origin [m]
  max_range_m: 40.0         # returns farther are cut there: free up to it, no hit [m]
  min_range_m: 2.5          # closer returns are the vehicle [m]
  min_height_m: -1.4        # cells kept from this far below the sensor (not the road: it would hide curbs) [m]
  max_height_m: 8.0         # ... to this far above it [m]
  min_scan_spacing_m: 2.0   # a scan is integrated when the sensor moved this far [m]
  max_time_offset_s: 0.2    # scans farther in time from every vertex are not used [s]
