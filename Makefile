# Two commands: `make install` (everything a developer needs) and `make test` (the whole suite).
PYTHON ?= python
PIP = $(PYTHON) -m pip

.PHONY: install test test-fast docs bench-deps

install:
	$(PIP) install torch==2.13.0
	$(PIP) install -e ".[dev,docs,ray,tensorboard,wandb,mlflow,onnx,video,baseline]"
	# the versions the DMC plugin was tested with (the plugin itself allows newer)
	$(PIP) install dm-control==1.0.52 mujoco==4.0.1
	$(PIP) install -e domains/aac-orgym -e domains/aac-industrial-benchmark -e domains/aac-dmc
	# upstream reference packages, used only by the conformance tests
	$(PIP) install scipy pandas networkx matplotlib
	$(PIP) install --no-deps or-gym==0.5.0 industrial-benchmark-python==2.0 gym==0.26.2 cloudpickle gym-notices
	# Debian's Chromium (the HTML report's browser test) and Mesa's EGL (offscreen MuJoCo for
	# `aac eval --video`); their tests are skipped where these cannot be installed
	-{ command -v chromium && ldconfig -p | grep -q libEGL_mesa; } >/dev/null || \
		{ [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null && apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium libegl1 libegl-mesa0 >/dev/null; }

test:  # one worker per core (tests/conftest.py groups them); the 25 slowest tests are listed at the end
	$(PYTHON) -m pytest -q -n auto --dist loadgroup --durations=25

test-fast:
	$(PYTHON) -m pytest -q -n auto --dist loadgroup -m "not slow"

docs:  # the documentation site, served at http://127.0.0.1:8000 (built by a test of the suite too)
	$(PYTHON) -m mkdocs serve

bench-deps:  # what benchmarks/sb3_compare.py needs beyond `make install`: Stable-Baselines3 (not a test dependency)
	$(PIP) install -e ".[sb3]"
