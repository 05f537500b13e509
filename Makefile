# Two commands for a newcomer: `make demo` and `make test`. Each bootstraps what it needs
# (a venv in .venv/ with the pinned wheels, then `colcon build` into install/) and is quick
# when run again.
SHELL := /bin/bash
PYTHON ?= python3
VENV := $(CURDIR)/.venv
BIN := $(VENV)/bin
SOURCES := $(shell find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc')

# The ROS wheels keep their ament index in the venv; colcon's setup.bash does not chain it.
export AMENT_PREFIX_PATH := $(CURDIR)/install/lfo_cloner:$(CURDIR)/install/lfo_recognizer:$(CURDIR)/install/roomba_sim:$(VENV)
export PATH := $(BIN):$(PATH)
ENV := source install/setup.bash &&

.PHONY: all demo test bench experiment lint clean
all: install/.built

$(VENV)/.installed: requirements.txt
	@$(PYTHON) -c 'import sys; assert (3, 10) <= sys.version_info[:2] <= (3, 13), "Python 3.10-3.13 needed"'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

# colcon itself needs no AMENT_PREFIX_PATH, and warns about every entry not yet built
install/.built: $(VENV)/.installed $(SOURCES)
	env -u AMENT_PREFIX_PATH $(BIN)/colcon --log-base log build --symlink-install --base-paths src \
	    --event-handlers console_cohesion- summary- status-
	touch $@

demo: install/.built
	$(ENV) $(BIN)/python -m lfo_recognizer.demo

# The two experiments run side by side, one per core: recognition in the foreground (its
# progress bar and tables), cloning behind it (its tables printed when both are done; its
# progress and errors in out/cloning.log). Either failing fails the target.
experiment: install/.built
	mkdir -p out
	@$(ENV) { install/lfo_cloner/lib/lfo_cloner/experiment --json out/cloning.json --plots out \
	    > out/cloning.txt 2> out/cloning.log & cloning=$$!; \
	    install/lfo_recognizer/lib/lfo_recognizer/experiment --json out/recognition.json \
	    --plots out | tee out/recognition.txt; recognition=$${PIPESTATUS[0]}; \
	    wait $$cloning; code=$$?; cat out/cloning.txt; \
	    if [ $$code -ne 0 ]; then tail -5 out/cloning.log; fi; \
	    [ $$recognition -eq 0 ] && [ $$code -eq 0 ]; }

test: install/.built
	$(ENV) $(BIN)/python -m pytest

# Every bench at its default size (each finishes in well under a minute; their --full or size
# options give the big runs): progress and the time of each; all run, then exit 1 if any
# missed its bar (listed at the end).
bench: install/.built
	@$(ENV) scripts=(bench/*.py); total=$$SECONDS; i=0; missed=(); \
	for script in "$${scripts[@]}"; do i=$$((i + 1)); start=$$SECONDS; \
	    echo "== [$$i/$${#scripts[@]}] $$script"; \
	    $(BIN)/python $$script; code=$$?; \
	    if [ $$code -ne 0 ]; then missed+=("$$script (exit $$code)"); fi; \
	    echo "== $$script: $$((SECONDS - start)) s$$([ $$code -ne 0 ] && echo ', MISSED its bar')"; \
	done; echo "== $${#scripts[@]} benchmarks in $$((SECONDS - total)) s"; \
	if [ $${#missed[@]} -gt 0 ]; then printf '== missed: %s\n' "$${missed[@]}"; exit 1; fi

lint: $(VENV)/.installed
	$(BIN)/ruff check src test bench tools

clean:
	rm -rf build install log
