# The two entry points of the README. Both install what is missing (Debian 12,
# as root or with sudo), configure a Release build and build everything.
BUILD ?= build
JOBS  ?= 2
# Warnings are errors in CI (CI=true is set there) and optional elsewhere.
WERROR ?= $(if $(CI),ON,OFF)

.PHONY: deps configure build demo test bench docs clean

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

clean:
	rm -rf $(BUILD)
