# StimLoop: `make run` starts the app, `make test` runs every test. Both set up libtorch first.
#
# libtorch comes from the torch wheel on PyPI, installed once into a virtual environment in a
# per-user cache directory shared by every clone; `.libtorch` in the repository points at it and
# .cargo/config.toml points LIBTORCH at `.libtorch`; build.rs sets the rpath.

TORCH_VERSION := 2.13.0
PYTHON        ?= python3
CACHE_DIR     ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/stimloop
TORCH_VENV    := $(CACHE_DIR)/torch-$(TORCH_VERSION)
TORCH_STAMP   := $(TORCH_VENV)/.installed
# The reference MCAP reader tests/recording.rs runs (tests/reference/read_mcap.py), pinned with
# its two dependencies; installed into the same venv.
MCAP_PY_PINS  := mcap==1.6.0 lz4==4.4.5 zstandard==0.26.0
MCAP_STAMP    := $(TORCH_VENV)/.mcap-1.6.0
TOOLS_VENV    := $(CACHE_DIR)/tools-venv

.PHONY: all setup run test lint bench pretrained-demo pretrained-continuous reference-tools opensim-data clean-setup

all: test

setup: $(TORCH_STAMP) $(MCAP_STAMP)
	@ln -sfn "$$("$(TORCH_VENV)/bin/python" -c 'import importlib.util as u; print(u.find_spec("torch").submodule_search_locations[0])')" .libtorch

# flock: two clones setting up at once share one install.
$(TORCH_STAMP):
	@mkdir -p "$(CACHE_DIR)"
	@flock "$(CACHE_DIR)/torch.lock" sh -c '\
	  if [ ! -f "$(TORCH_STAMP)" ]; then \
	    echo "Setting up libtorch $(TORCH_VERSION) in $(TORCH_VENV) (once, about 1.5 min)"; \
	    rm -rf "$(TORCH_VENV)" && \
	    $(PYTHON) -m venv "$(TORCH_VENV)" && \
	    "$(TORCH_VENV)/bin/pip" install --quiet --disable-pip-version-check "torch==$(TORCH_VERSION)" && \
	    touch "$(TORCH_STAMP)"; \
	  fi'

# Once per venv (a stamp file; reinstalled only when the venv is newer).
$(MCAP_STAMP): $(TORCH_STAMP)
	@flock "$(CACHE_DIR)/torch.lock" sh -c '\
	  if [ ! -f "$(MCAP_STAMP)" ] || [ "$(TORCH_STAMP)" -nt "$(MCAP_STAMP)" ]; then \
	    echo "Installing the reference MCAP reader ($(MCAP_PY_PINS)) into $(TORCH_VENV)"; \
	    "$(TORCH_VENV)/bin/pip" install --quiet --disable-pip-version-check $(MCAP_PY_PINS) && \
	    touch "$(MCAP_STAMP)"; \
	  fi'

# The clinician's desktop app (profiles/, recordings/ and the shipped policy in this checkout).
run: setup
	cargo run --release -- gui --profiles profiles

test: setup
	cargo test --all-targets

lint: setup
	cargo fmt --check
	cargo clippy --all-targets -- -D warnings

bench: setup
	cargo run --release -- bench sim --compare-mujoco

# The demo profile's policy, trained through its levels (docs/RL.md; about 10 minutes).
DEMO_POLICY := assets/pretrained/vertical-arm-demo
pretrained-demo: setup
	cargo run --release -- train --plant vertical-arm --episodes 90 --seed 0 --residual \
	  --profile profiles/demo.toml --out $(DEMO_POLICY)
	cargo run --release -- fatigue-probe --policy $(DEMO_POLICY) --profile profiles/demo.toml

# The continuous-stimulation policy (the paper's setting): residual learning on the plant's PID
# with its tuned lead, the quadratic and overshoot costs, twice the gradient steps and hidden
# layers of 128 (docs/RL.md "The fair PID on continuous stimulation"; about 10 minutes).
CONTINUOUS_POLICY := assets/pretrained/vertical-arm
pretrained-continuous: setup
	cargo run --release -- train --plant vertical-arm --episodes 30 --seed 0 --residual \
	  --quadratic-beyond 5 --overshoot-penalty 3 --gradient-steps 2400 --layer-width 128 \
	  --out $(CONTINUOUS_POLICY)
	cargo run --release -- fatigue-probe --policy $(CONTINUOUS_POLICY) \
	  --plot docs/figures/fatigue-calibration-continuous.png

# Optional Python tools for developers: OpenSim (reference data), MuJoCo (speed peer).
reference-tools: $(TOOLS_VENV)/.installed
$(TOOLS_VENV)/.installed: tests/reference/requirements.txt
	$(PYTHON) -m venv "$(TOOLS_VENV)"
	"$(TOOLS_VENV)/bin/pip" install --quiet --disable-pip-version-check -r tests/reference/requirements.txt
	touch "$@"

opensim-data: reference-tools
	"$(TOOLS_VENV)/bin/python" tests/reference/opensim_runs.py
	"$(TOOLS_VENV)/bin/python" tests/reference/opensim_cycling.py

clean-setup:
	rm -f .libtorch
