# The two commands of the README:
#   make demo   installs what is missing, builds, and runs MOZARD's main job
#               (DEMO_FLAGS="--lidar-mix all": Table I with a row per mix of LiDAR modalities)
#   make test   installs what is missing, builds, and runs the tests through ctest
# Other targets: build, bench, asan-test, fuzz, clean.
#   make fuzz FUZZ_SECONDS=N   builds the libFuzzer targets (clang-15, ASan + UBSan, build-fuzz/)
#                              and runs each for N seconds (docs/reliability.md)

BUILD_DIR ?= build
JOBS ?= $(shell nproc)
CMAKE_FLAGS ?=
DEMO_OUT ?= demo-out
DEMO_FLAGS ?=
FUZZ_SECONDS ?= 10

.PHONY: setup configure build demo test bench asan-test fuzz clean

setup:
	./scripts/setup.sh

# Ninja when installed (setup installs it): it starts compiling a target's sources before the
# libraries it links are finished, which keeps both cores busy (docs/benchmarks.md "Clean build").
# A build folder keeps the generator it was configured with.
GENERATOR ?= $(if $(shell command -v ninja),Ninja,Unix Makefiles)

configure: setup
	@if [ -f $(BUILD_DIR)/CMakeCache.txt ]; then \
	  cmake -S . -B $(BUILD_DIR) -DCMAKE_BUILD_TYPE=Release $(CMAKE_FLAGS); \
	else \
	  cmake -S . -B $(BUILD_DIR) -G "$(GENERATOR)" -DCMAKE_BUILD_TYPE=Release $(CMAKE_FLAGS); \
	fi

build: configure
	cmake --build $(BUILD_DIR) -j $(JOBS)

demo: build
	./scripts/demo.sh $(BUILD_DIR) $(DEMO_OUT) $(DEMO_FLAGS)

test: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS)

bench: configure
	cmake --build $(BUILD_DIR) -j $(JOBS) --target benchmarks
	./scripts/bench.sh $(BUILD_DIR)

asan-test:
	$(MAKE) test BUILD_DIR=build-asan CMAKE_FLAGS="-DCMAKE_BUILD_TYPE=RelWithDebInfo -DMOZARD_SANITIZE=ON -DMOZARD_BUILD_BENCHMARKS=OFF"

fuzz: setup
	FUZZ_SECONDS=$(FUZZ_SECONDS) ./scripts/fuzz.sh build-fuzz

clean:
	rm -rf $(BUILD_DIR) build-asan build-fuzz
