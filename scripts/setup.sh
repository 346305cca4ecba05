#!/usr/bin/env bash
# Installs MOZARD's build and run dependencies from Debian 12 (bookworm) packages.
# Run as root (or with sudo available). Does nothing when everything is already installed.
set -euo pipefail

PACKAGES=(
  build-essential cmake make ninja-build pkg-config ccache git mold   # Ninja: the generator (Makefile); mold: the linker (CMakeLists.txt)
  libeigen3-dev libpcl-dev libceres-dev libopencv-dev liboctomap-dev libsqlite3-dev sqlite3
  libpq-dev postgresql-15 postgresql-15-postgis-3   # the PostgreSQL/PostGIS map backend (docs/mapdb.md) and its tests' own server
  libyaml-cpp-dev nlohmann-json3-dev libcpp-httplib-dev libcli11-dev libspdlog-dev libfmt-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang-15 libfuzzer-15-dev
  curl python3
  chromium fonts-dejavu-core   # headless browser tests of the HTML report and the web view (and fonts to draw it)
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#PACKAGES[@]} packages are installed"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then
    SUDO="sudo"
  else
    echo "setup: missing packages (${missing[*]}) and not root; run: sudo $0" >&2
    exit 1
  fi
fi

echo "setup: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update
$SUDO apt-get install -y --no-install-recommends "${missing[@]}"
