# telestudy: the two commands of the README, and a few for developers.
# Both main targets install what they need (scripts/setup.sh) before building.

CARGO ?= cargo

.PHONY: demo test setup bench lint clean-venv

## Run the main job: the whole simulated study (`telestudy demo`) into study.db.
demo:
	@scripts/setup.sh demo
	$(CARGO) build --release -p orchestrator --bin telestudy
	target/release/telestudy demo

## Run the whole test suite (unit, property, end-to-end, reference-implementation checks).
test:
	@scripts/setup.sh test
	# Binaries and the stand-in Kinova SDK (cdylibs) the end-to-end tests run.
	$(CARGO) build --workspace
	$(CARGO) test --workspace

## Benchmarks (numbers for the notes; none of them is asserted).
bench:
	@scripts/setup.sh test
	$(CARGO) bench -p telestudy-tests --bench codec
	scripts/multicast.sh $(CARGO) bench -p telestudy-tests --bench transport
	$(CARGO) bench -p planner --bench solve
	$(CARGO) bench -p telestudy-tests --bench frames
	$(CARGO) build --release -p kinova-standin -p kinova-standin-comm
	$(CARGO) bench -p telestudy-tests --bench arm_feed
	$(CARGO) build --release -p orchestrator --bin telestudy
	$(CARGO) bench -p telestudy-tests --bench demo_frames
	scripts/multicast.sh $(CARGO) bench -p telestudy-tests --bench rig_latency
	scripts/multicast.sh target/release/telestudy log bench

## Formatting and lints, as reviewers run them.
lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings

clean-venv:
	rm -rf .venv
