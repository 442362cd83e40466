# hoigpt top-level commands. `make test` and `make demo` do all set-up on a fresh machine.
BUILD ?= build
JOBS ?= $(shell nproc)
GENERATOR := $(shell command -v ninja >/dev/null 2>&1 && echo "-G Ninja")

.PHONY: setup build test demo clean sanitize-setup sanitize-build fuzz test-sanitize tsan-build test-tsan

# The sanitizer build (clang, ASan + UBSan, libFuzzer instrumentation): `make fuzz` builds only the
# fuzz programs there, `make test-sanitize` the whole suite (docs/reliability.md).
SAN_BUILD ?= build-asan
FUZZ_SECONDS ?= 20
FUZZ_SEED ?= 0
# The ThreadSanitizer build (clang): `make test-tsan` runs the CLI's parallel commands and the
# serve and worker-pool tests from it (scripts/tsan.sh).
TSAN_BUILD ?= build-tsan

setup:
	bash scripts/setup.sh

build:
	@if [ ! -f $(BUILD)/CMakeCache.txt ]; then cmake -S . -B $(BUILD) $(GENERATOR) -DCMAKE_BUILD_TYPE=Release; fi
	cmake --build $(BUILD) -j $(JOBS)

test: setup
	$(MAKE) build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS)

demo: setup
	$(MAKE) build
	bash scripts/demo.sh $(BUILD)

sanitize-build:
	@if [ ! -f $(SAN_BUILD)/CMakeCache.txt ]; then CC=clang CXX=clang++ cmake -S . -B $(SAN_BUILD) $(GENERATOR) \
	  -DCMAKE_BUILD_TYPE=Release -DHOIGPT_FUZZ=ON -DHOIGPT_SANITIZE=ON -DHOIGPT_BUILD_BENCH=OFF; fi

sanitize-setup:
	bash scripts/setup.sh --sanitize

fuzz: sanitize-setup sanitize-build
	cmake --build $(SAN_BUILD) -j $(JOBS) --target fuzz_all
	FUZZ_SEED=$(FUZZ_SEED) bash scripts/fuzz.sh $(SAN_BUILD) $(FUZZ_SECONDS)

test-sanitize: sanitize-setup sanitize-build
	cmake --build $(SAN_BUILD) -j $(JOBS)
	cd $(SAN_BUILD) && ASAN_OPTIONS=detect_leaks=0 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  ctest --output-on-failure -j $(JOBS)

tsan-build:
	@if [ ! -f $(TSAN_BUILD)/CMakeCache.txt ]; then CC=clang CXX=clang++ cmake -S . -B $(TSAN_BUILD) $(GENERATOR) \
	  -DCMAKE_BUILD_TYPE=Release -DHOIGPT_TSAN=ON -DHOIGPT_BUILD_BENCH=OFF; fi

test-tsan: sanitize-setup tsan-build
	cmake --build $(TSAN_BUILD) -j $(JOBS) --target hoigpt test_serve test_io
	bash scripts/tsan.sh $(TSAN_BUILD)

clean:
	rm -rf $(BUILD) $(SAN_BUILD) $(TSAN_BUILD)
