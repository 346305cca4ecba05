# The localization daemon with its map on a volume.
#   docker compose -f docker/compose.yaml up
# Put the map at ./maps/city.db (next to this file) or change the volume.
services:
  mozardd:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    command: ["mozardd", "--config", "/src/mozard/config/mozardd.yaml", "--map", "/maps/city.db",
              "--bind", "0.0.0.0"]
    environment:
      MOZARD_TOKEN: ${MOZARD_TOKEN:?set MOZARD_TOKEN for write access}
    ports:
      - "127.0.0.1:8750:8750"
    volumes:
      - ./maps:/maps
    restart: unless-stopped
    stop_signal: SIGTERM
    stop_grace_period: 10s
