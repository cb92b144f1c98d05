# Two commands on a fresh machine:  `make demo`  and  `make test`  (both set up .venv first).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# Every ROS process started from here talks over shared memory only: no UDP, no multicast.
# Opt into the network by running with FASTDDS_BUILTIN_TRANSPORTS=DEFAULT (or UDPv4).
export FASTDDS_BUILTIN_TRANSPORTS ?= SHM
# One BLAS thread: batched 3x3 matrix exponentials are 30x slower with thread oversubscription.
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: setup vulkan demo test bench soak clean

$(VENV)/.installed: requirements.txt setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r requirements.txt
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

setup: $(VENV)/.installed

# rerun's headless viewer (screenshot tests and `maglev view --screenshot`) renders with Vulkan;
# Debian's software driver (llvmpipe) is enough. Installed where we are root with apt, best effort:
# without it the screenshot tests skip and say why.
vulkan:
	@if ! ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 && [ "$$(id -u)" = 0 ] \
	    && command -v apt-get >/dev/null 2>&1; then \
	  (apt-get install -y -q mesa-vulkan-drivers >/dev/null 2>&1 \
	   || (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q mesa-vulkan-drivers >/dev/null 2>&1)) \
	  || echo "mesa-vulkan-drivers not installed: the rerun screenshot tests will skip"; \
	fi

# The main job: the study reproduced, then the ROS graph driven through the 1 kHz loop's critical
# speed A (every node its own process), recorded to MCAP, viewed in rerun, and re-analysed offline.
demo: setup
	$(BIN)/maglev analyze tables
	$(BIN)/maglev analyze figures --out out/figures
	mkdir -p out/demo
	$(BIN)/maglev run --scenario scenario_ramp_A.yaml --set gusts=true \
	    --record out/demo/ramp_A.mcap --view out/demo/ramp_A.rrd --summary-json out/demo/ramp_A.json
	$(BIN)/maglev analyze log out/demo/ramp_A.mcap --out out/demo
	@echo "demo outputs: out/figures/*.png, out/demo/ (MCAP log, rerun .rrd, summary, eigenvalues-vs-speed PNG)"

test: setup vulkan
	$(BIN)/python -m pytest -q tests

bench: setup
	$(BIN)/python benchmarks/run_all.py

# long runs watched for memory/latency growth and drops (~45 min; not part of bench)
soak: setup
	$(BIN)/python benchmarks/soak.py

clean:
	rm -rf out runs build install log .pytest_cache
