# mozardd: the localization daemon (docs/api.md). Paths are relative to this file.
#   mozardd --config config/mozardd.yaml [--map FILE] [--bind ADDR] [--port N]
daemon:
  bind: 127.0.0.1          # loopback only; set 0.0.0.0 (or an interface address) deliberately
  port: 8750               # 0: any free port (printed on the first stdout line)
  map: ../maps/city.mzmap  # opened read-only through the tile cache (--map overrides)
  localizer: localizer.yaml  # the localizer and plugin options; re-read on SIGHUP
  plugins: []              # plugin selection and order; empty: every plugin in the localizer file
  rig: ""                  # a session.yaml whose `rig:` block describes the vehicle ("" = none)
  token: ""                # bearer token of the write endpoints; env MOZARD_TOKEN wins.
                           # Empty everywhere: write endpoints answer 403.
  max_body_bytes: 67108864   # binary bodies (clouds, images), 64 MiB
  max_json_bytes: 65536      # JSON bodies, 64 KiB
  ingest_queue: 1024         # measurements waiting for the localizer
  ingest_wait_ms: 10000      # a full queue holds the request this long, then 503
  http_threads: 16           # request threads; each SSE stream and keep-alive connection holds one
  max_streams: 4             # concurrent /v1/pose/stream clients
  max_connections: 64        # open connections (served + waiting for a thread); more: 503
  max_connections_per_client: 12  # open connections per peer address; more: 429
  max_header_bytes: 16384    # request line + headers; more: 431
  request_timeout_ms: 10000  # a whole request (line, headers, body) must arrive in this; else 408
  idle_timeout_ms: 10000     # keep-alive connections without a request are closed after this
  trajectory_capacity: 200000  # poses kept for /v1/trajectory (~11 MB at most)
  tile_cache_mib: 256        # tile cache budget
  prefetch_radius_m: 150     # tiles loaded ahead around the vehicle
  visibility: true           # map with an occupancy layer: offer the plugins its visibility service
  stale_tiles: true          # ... and compare localized scans with it (GET /v1/map/stale_tiles)
  stale_scan_spacing_m: 5.0  # one scan compared per this much travel [m]
