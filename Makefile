# Two entry points for a fresh machine with only Python 3 and make:
#   make demo   set up .venv and run the main job
#   make test   set up .venv and run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= runs

.PHONY: demo real-demo real-frames bench-real test bench alignment clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/dualgrasp demo --task open_bottle --seed 0 --out $(OUT)/demo

real-demo: $(STAMP)
	$(BIN)/dualgrasp import arc2017 data/real/arc2017_tote_2cam $(OUT)/arc2017_scene --force
	$(BIN)/dualgrasp fuse $(OUT)/arc2017_scene --out $(OUT)/arc2017_fused --refine --reference camera-1 --force

# Plans on the four real captures with their frames made right (docs/robot.md); benchmarks/results/real_frames.md.
real-frames: $(STAMP)
	$(BIN)/python benchmarks/real_frames.py --write

# The real-data benchmarks: proposals against ground-truth masks, tasks scored on them, frames.
bench-real: $(STAMP)
	$(BIN)/python benchmarks/segmentation.py --write
	$(BIN)/python benchmarks/real_tasks.py --write
	$(BIN)/python benchmarks/real_frames.py --write

# One worker per core; a test file stays on one worker, so its module fixtures are built once.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist loadfile

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	$(BIN)/python benchmarks/fusion.py
	$(BIN)/python benchmarks/grasps.py
	$(BIN)/python benchmarks/simulate.py

# The strategy-alignment benchmark (docs/benchmark.md): 9 tasks x 10 seeds x 5 methods, depth through the
# default sensor model, 2 distractors per scene (benchmarks/results/alignment_default.md has seeds 100-109).
alignment: $(STAMP)
	$(BIN)/dualgrasp bench --trials 10 --workers 2 --out $(OUT)/bench

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
