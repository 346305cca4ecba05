# A simulated LiDAR for `mozard sim --lidar FILE` (docs/simulation.md, "LiDAR scans"). The same
# keys go into a `lidar:` block of a --sensors file. Keys not given keep the preset's values.
# These are the values of the hdl64 preset (Velodyne HDL-64E at 10 Hz), written out.
preset: hdl64                  # hdl64 or vlp32 (VLP-32C): the values start from it
beams: 64                      # rings, 1..256, spaced evenly over the vertical field
elevation_max_deg: 2.0         # highest beam [deg], up positive
elevation_min_deg: -24.8       # lowest beam [deg]
azimuth_resolution_deg: 0.1728 # between two firings of a beam [deg] (2083 per turn)
max_range_m: 120               # no return beyond [m]
min_range_m: 0.9               # no return closer [m]
range_sigma_m: 0.02            # range noise along the ray, 1 sigma [m]
intensity_sigma: 0.03          # noise on the intensity (0..1)
dropout_probability: 0.0       # a return is lost with this probability
scan_rate_hz: 2                # scans written per second: 10 / n (10, 5, 2, 1, 0.5, ...)
