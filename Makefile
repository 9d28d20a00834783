# fivebar-cell: `make run` (the paper scenario) and `make test` work on a fresh clone.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

# DDS stays on this machine, on a private domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 61
# Fast DDS transports on loopback and shared memory only (fivebar_msgs_py/fivebar_msgs_py/dds/loopback.xml)
export FASTRTPS_DEFAULT_PROFILES_FILE ?= $(CURDIR)/fivebar_msgs_py/fivebar_msgs_py/dds/loopback.xml
export FASTDDS_DEFAULT_PROFILES_FILE ?= $(FASTRTPS_DEFAULT_PROFILES_FILE)

PACKAGES := fivebar_msgs_py fivebar_sim fivebar_control

.PHONY: run test bench venv browser clean

venv: $(STAMP)

$(STAMP): requirements.txt $(foreach p,$(PACKAGES),$(p)/setup.py)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --config-settings editable_mode=compat $(foreach p,$(PACKAGES),-e ./$(p))
	touch $@

run: $(STAMP)
	$(BIN)/fivebar cell --scenario paper --mode lockstep

test: $(STAMP) browser
	$(BIN)/python -m pytest -q -rs tests $(foreach p,$(PACKAGES),$(p)/test)

# Debian's chromium for the replay page's browser test (tests/test_view_replay_page.py, which skips
# and says so without it); installed only when missing and apt-get can run (as root).
browser:
	@if [ -x /usr/bin/chromium ]; then :; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } \
		|| echo "make browser: apt-get could not install chromium: the browser test will skip"; \
	else echo "make browser: no /usr/bin/chromium and no apt-get as root: the browser test will skip"; fi

bench: $(STAMP)
	for b in bench/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) ros2_ws/build ros2_ws/install ros2_ws/log
