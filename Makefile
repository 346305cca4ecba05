# The two commands of the README:
#   make demo   installs what is missing, builds, and runs MOZARD's main job
#   make test   installs what is missing, builds, and runs the tests through ctest
# Other targets: build, bench, asan-test, clean.

BUILD_DIR ?= build
JOBS ?= $(shell nproc)
CMAKE_FLAGS ?=
DEMO_OUT ?= demo-out

.PHONY: setup configure build demo test bench asan-test clean

setup:
	./scripts/setup.sh

configure: setup
	cmake -S . -B $(BUILD_DIR) -DCMAKE_BUILD_TYPE=Release $(CMAKE_FLAGS)

build: configure
	cmake --build $(BUILD_DIR) -j $(JOBS)

demo: build
	./scripts/demo.sh $(BUILD_DIR) $(DEMO_OUT)

test: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS)

bench: build
	./scripts/bench.sh $(BUILD_DIR)

asan-test:
	$(MAKE) test BUILD_DIR=build-asan CMAKE_FLAGS="-DCMAKE_BUILD_TYPE=RelWithDebInfo -DMOZARD_SANITIZE=ON -DMOZARD_BUILD_BENCHMARKS=OFF"

clean:
	rm -rf $(BUILD_DIR) build-asan
