# The localization daemon with its map on a volume.
#   docker compose -f docker/compose.yaml up
# Put the map at ./maps/city.mzmap (next to this file) or change the volume.
services:
  mozardd:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    # mozardd is built to /build/server/daemon/; --bind 0.0.0.0 inside the container only (the
    # port is published on the host's loopback below).
    command: ["/build/server/daemon/mozardd", "--config", "/src/mozard/config/mozardd.yaml",
              "--map", "/maps/city.mzmap", "--bind", "0.0.0.0", "--port", "8750"]
    environment:
      MOZARD_TOKEN: ${MOZARD_TOKEN:?set MOZARD_TOKEN for write access}
    ports:
      - "127.0.0.1:8750:8750"
    volumes:
      - ./maps:/maps
    restart: unless-stopped
    stop_signal: SIGTERM
    stop_grace_period: 10s
