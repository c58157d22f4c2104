# ferncap: the README's commands. `make demo` and `make test` work on a fresh Debian 12.

CARGO      ?= cargo
JOBS       ?= 2
RELEASE    := target/release
PLUGIN_DIR ?= $(HOME)/.local/share/gstreamer-1.0/plugins
BIN_DIR    ?= $(HOME)/.local/bin

# Debian packages the build, the tests and the demo need. libclang-dev: the v4l crate
# (`ferncap cameras`) generates its V4L2 bindings with bindgen at build time.
# gstreamer1.0-plugins-ugly: x264enc, for the H.264 rows of `ferncap experiment robustness`
# (left out, with a message, where it is missing).
DEB_PACKAGES := pkg-config libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev \
	gstreamer1.0-tools gstreamer1.0-plugins-base gstreamer1.0-plugins-good \
	gstreamer1.0-plugins-ugly gstreamer1.0-libav fonts-dejavu-core python3 python3-venv \
	libclang-dev

.PHONY: all deps build test demo install lint bench clean

all: build

# Installs whichever of DEB_PACKAGES are missing (with sudo when not root).
deps:
	@missing=$$(for p in $(DEB_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
		echo "installing:$$missing"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	@command -v $(CARGO) >/dev/null || { echo "cargo not found: install Rust (https://rustup.rs)"; exit 1; }

build: deps
	$(CARGO) build --release -j$(JOBS) --workspace

# The test suite: unit, integration and end-to-end tests (the built plugin under
# gst-launch-1.0, a real OSC client). Tests that need ../shared/assets skip without it, and
# fail when FERNCAP_REQUIRE_ASSETS=1.
test: build
	$(CARGO) test --release -j$(JOBS) --workspace

demo: build
	$(RELEASE)/ferncap demo

install: build
	mkdir -p $(PLUGIN_DIR) $(BIN_DIR)
	cp $(RELEASE)/libgstferncap.so $(PLUGIN_DIR)/
	cp $(RELEASE)/ferncap $(BIN_DIR)/
	@echo "installed libgstferncap.so to $(PLUGIN_DIR) and ferncap to $(BIN_DIR)"

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy -j$(JOBS) --all-targets -- -D warnings

bench: build
	$(CARGO) bench -j$(JOBS) -p ferncap-core -p ferncap-retarget

clean:
	$(CARGO) clean
