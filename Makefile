# The two entry points of the README. Both install what is missing (Debian 12,
# as root or with sudo), configure a Release build and build everything.
BUILD ?= build
JOBS  ?= 2
# Warnings are errors in CI (CI=true is set there) and optional elsewhere.
WERROR ?= $(if $(CI),ON,OFF)
# Seconds each fuzz target runs (make fuzz; docs/fuzzing.md).
FUZZ_SECONDS ?= 60

.PHONY: deps configure build demo test bench docs clean fuzz sanitize

deps:
	@bash scripts/install-deps.sh

configure: deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release -DFPSP_WERROR=$(WERROR)

build: configure
	cmake --build $(BUILD) -j $(JOBS)

demo: build
	./$(BUILD)/tools/fpsp demo
	./$(BUILD)/tools/bitvio run --out $(BUILD)/demo-run

test: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS)

bench: build
	./$(BUILD)/bench/fpsp_bench
	./$(BUILD)/bench/bitvio_bench

docs: build
	./$(BUILD)/tools/fpsp isa --markdown > docs/isa.md

# Reliability (docs/fuzzing.md): the libFuzzer targets with clang in build-fuzz,
# and the whole test suite under ASan + UBSan with GCC in build-asan.
fuzz: deps
	JOBS=$(JOBS) bash scripts/fuzz.sh $(FUZZ_SECONDS)

sanitize: deps
	JOBS=$(JOBS) bash scripts/sanitize.sh

clean:
	rm -rf $(BUILD)
