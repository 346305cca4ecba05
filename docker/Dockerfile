# MOZARD on Debian 12 (bookworm): the same setup script as on a bare machine, then build and test.
#   docker build -f docker/Dockerfile -t mozard .
#   docker run --rm mozard                      # runs the tests
FROM debian:bookworm
WORKDIR /src/mozard
COPY scripts/setup.sh scripts/setup.sh
RUN ./scripts/setup.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake -S . -B /build -DCMAKE_BUILD_TYPE=Release -DMOZARD_WERROR=ON \
 && cmake --build /build -j"$(nproc)"
ENV PATH=/build/tools:/build/mapdb:/build/server:$PATH
CMD ["sh", "-c", "cd /build && ctest --output-on-failure"]
