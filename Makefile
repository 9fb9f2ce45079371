# smfbench: `make run` and `make test` do all the set-up on a fresh machine.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed-stamp
JOBS   ?=

# The maps (issue 9): navigation on random scenes, x = measurement-noise family, y = bound scale
# 1, 2, 3; filter study, x = noise family, y = process bound (ratio 0.1, 0.3, 1 to the
# measurement bound). tests/test_makefile.py checks them against the stored map.json axes.
MAP_FAMILIES        ?= gaussian,uniform,mixed,bias,drift,adversarial
MAP_BOUNDS          ?= [0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2],[0.3,0.3,0.15,0.3]
MAP_FILTER_FAMILIES ?= [gaussian],[uniform],[mixed],[bias],[drift]
MAP_PROCESS         ?= [0.01,0.01,0.005,0.02],[0.03,0.03,0.015,0.06],[0.1,0.1,0.05,0.2]
# The QP backend of the random-scene maps (map_random, map_safety, frontier_random): DAQP solves OSQP's problem exactly and is 2x faster per
# study; on all 18 cells its success rates do not differ significantly from OSQP's (exact McNemar, Holm p = 1; docs/condensed_qp.md)
MAP_RANDOM_QP       ?= daqp
# The frontier (issue 20): every controller at every margin scale, per measurement-noise family.
FRONTIER_SCALES     ?= 0.5,0.75,1,1.5,2,3
TUBE_SCALES         ?= 1,1.5,2,3

SAFETY_FAMILIES     ?= uniform,bias,drift,adversarial,mixed

.PHONY: run test check bench results results-families results-zonotope maps map-random frontier-random frontier-random-tube frontier-random-certified map-safety map-safety-motion filter-motion falsify-random falsify-random-tube frontier-random-tube-certified readme lint clean

$(STAMP): pyproject.toml examples/smfbench-ekf/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,dask]"
	$(BIN)/python -m pip install --quiet -e examples/smfbench-ekf  # the example plugin (docs/plugins.md)
	$(BIN)/python -m smfbench.compiled  # the numba kernels, compiled once into their cache
	touch $(STAMP)

run: $(STAMP)          ## the main study on the default config (into out/, results/ stays as stored)
	$(BIN)/smfbench run configs/mixed.yaml --out out/mixed $(if $(JOBS),--jobs $(JOBS))

test: $(STAMP)         ## the test suite (pytest-xdist, one worker a core), then the regression check on results/
	$(BIN)/python -m pytest -q -n auto
	$(MAKE) --no-print-directory check CHECK_ARGS="--trials 5 --cell-trials 1"

check: $(STAMP)        ## re-run the first trials of every stored study and compare (CHECK_ARGS to choose)
	$(BIN)/smfbench check $(CHECK_ARGS)

bench: $(STAMP)        ## timings and the issue-10 targets (BENCH_ARGS="--section steps,filter" to choose)
	$(BIN)/python benchmarks/bench.py $(BENCH_ARGS)

results: $(STAMP)      ## regenerate the stored 100-trial results on purpose
	$(BIN)/smfbench filter configs/filter.yaml --out results/filter --save-steps 3
	$(BIN)/smfbench run configs/gaussian.yaml --out results/gaussian --save-steps 3
	$(BIN)/smfbench run configs/uniform.yaml --out results/uniform --save-steps 3
	$(BIN)/smfbench run configs/mixed.yaml --out results/mixed --save-steps 3
	$(BIN)/smfbench run configs/ablation_mixed.yaml --out results/ablation_mixed
	$(BIN)/smfbench sweep configs/mixed.yaml --out results/sweep_outlier_prob \
	    --set noise.measurement.outlier_prob=0,0.02,0.05,0.1,0.2
	$(BIN)/smfbench sweep configs/mixed.yaml --out results/sweep_noise_level \
	    --set "noise.measurement.bound=[0.2,0.2,0.1,0.2],[0.3,0.3,0.15,0.3]"
	$(MAKE) --no-print-directory results-families
	$(MAKE) --no-print-directory results-zonotope
	$(BIN)/smfbench plot results/mixed
	$(BIN)/smfbench plot results/filter
	$(MAKE) --no-print-directory maps
	$(MAKE) --no-print-directory readme

results-families: $(STAMP)  ## the bounded non-white families (issue 8): filter and navigation studies
	$(BIN)/smfbench filter configs/filter_families.yaml --out results/filter_families --save-steps 3
	$(BIN)/smfbench filter configs/filter_outliers.yaml --out results/filter_outliers
	$(BIN)/smfbench sweep configs/adversarial.yaml --out results/sweep_adversarial_bound \
	    --set "noise.measurement.bound=[0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2]"
	$(BIN)/smfbench sweep configs/bias.yaml --out results/sweep_bias_bound \
	    --set "noise.measurement.bound=[0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2]"
	$(BIN)/smfbench run configs/drift.yaml --out results/drift
	$(BIN)/smfbench run configs/drift.yaml --out results/drift_x2 \
	    --set "noise.measurement.bound=[0.2,0.2,0.1,0.2]"

results-zonotope: $(STAMP)  ## SMF-MPC on zonotopes beside ellipsoids, UKF-MPC, R-MPC (issue 13)
	$(BIN)/smfbench run configs/zonotope_mixed.yaml --out results/zonotope_mixed --save-steps 3
	$(BIN)/smfbench run configs/zonotope_random.yaml --out results/zonotope_random --save-steps 3
	$(BIN)/smfbench sweep configs/zonotope_uniform.yaml --out results/zonotope_uniform_bound \
	    --set "noise.measurement.bound=[0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2],[0.3,0.3,0.15,0.3]"

maps: $(STAMP)         ## the stored maps: the filter-study map, then the navigation map (resumable)
	$(BIN)/smfbench map configs/map_filter.yaml --out results/map_filter --resume \
	    --x "noise_types=$(MAP_FILTER_FAMILIES)" --y "noise.process.bound=$(MAP_PROCESS)" \
	    $(if $(JOBS),--jobs $(JOBS))
	$(BIN)/smfbench plot results/map_filter
	$(MAKE) --no-print-directory map-random

map-random: $(STAMP)   ## the navigation map on random scenes (10,800 episodes; QP by DAQP, docs/condensed_qp.md)
	$(BIN)/smfbench map configs/map_random.yaml --out results/map_random --resume \
	    --x "noise.measurement.type=$(MAP_FAMILIES)" --y "noise.measurement.bound=$(MAP_BOUNDS)" \
	    --set mpc.qp_solver=$(MAP_RANDOM_QP) \
	    $(if $(JOBS),--jobs $(JOBS))
	$(BIN)/smfbench causes results/map_random $(if $(JOBS),--jobs $(JOBS))  # why each trial failed
	$(BIN)/smfbench plot results/map_random

map-safety: $(STAMP)   ## the safety-filter map (issue 19; 12,000 episodes, paired with map_random)
	$(BIN)/smfbench map configs/map_safety.yaml --out results/map_safety --resume \
	    --x "noise.measurement.type=$(SAFETY_FAMILIES)" --y "noise.measurement.bound=$(MAP_BOUNDS)" \
	    --set mpc.qp_solver=$(MAP_RANDOM_QP) $(if $(JOBS),--jobs $(JOBS))
	$(BIN)/smfbench plot results/map_safety

map-safety-motion: $(STAMP)  ## the safety-filter map under process noise that scales with motion (issue 32; same trials)
	$(BIN)/smfbench map configs/map_safety.yaml --out results/map_safety_motion --resume \
	    --x "noise.measurement.type=$(SAFETY_FAMILIES)" --y "noise.measurement.bound=$(MAP_BOUNDS)" \
	    --set mpc.qp_solver=$(MAP_RANDOM_QP) --set noise.process.model=motion $(if $(JOBS),--jobs $(JOBS))
	$(BIN)/smfbench plot results/map_safety_motion

filter-motion: $(STAMP)  ## the filter study's bounded families under motion noise (issue 32)
	$(BIN)/smfbench filter configs/filter_families.yaml --out results/filter_families_motion \
	    --set noise.process.model=motion --set process_type=null --save-steps 3

frontier-random: $(STAMP)  ## the frontier on random scenes (6 families x 6 scales x 8 controllers x 100 trials)
	$(BIN)/smfbench frontier configs/frontier_random.yaml --out results/frontier_random --resume \
	    --scale $(FRONTIER_SCALES) --x "noise.measurement.type=$(MAP_FAMILIES)" \
	    --set mpc.qp_solver=$(MAP_RANDOM_QP) $(if $(JOBS),--jobs $(JOBS))
	$(BIN)/smfbench plot results/frontier_random

frontier-random-tube: $(STAMP)  ## the tube presets on frontier_random's trials, at the scales that keep the guarantee (issue 33)
	$(BIN)/smfbench frontier configs/frontier_random.yaml --out results/frontier_random_tube --resume \
	    --scale $(TUBE_SCALES) --x "noise.measurement.type=$(MAP_FAMILIES)" \
	    --set mpc.qp_solver=$(MAP_RANDOM_QP) --set "controllers=[smf_tube_mpc,smf_tube_mpc_safe]" \
	    $(if $(JOBS),--jobs $(JOBS))

FALSIFY_BOUNDS      ?= [0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2]

falsify-random: $(STAMP)  ## the falsification on random scenes (issue 28; the 8 presets of frontier_random x 2 bounds x 10 scenes, CMA-ES and random search, 300 episodes each)
	$(BIN)/smfbench falsify configs/falsify_random.yaml --out results/falsify_random --resume \
	    --scenes 10 --budget 300 --x "noise.measurement.bound=$(FALSIFY_BOUNDS)" $(if $(JOBS),--jobs $(JOBS))

falsify-random-tube: $(STAMP)  ## the same falsification for the tube presets on its first 5 scenes (issue 33: 2 presets x 2 bounds x 5 scenes)
	$(BIN)/smfbench falsify configs/falsify_random.yaml --out results/falsify_random_tube --resume \
	    --scenes 5 --budget 300 --x "noise.measurement.bound=$(FALSIFY_BOUNDS)" \
	    --set "controllers=[smf_tube_mpc,smf_tube_mpc_safe]" $(if $(JOBS),--jobs $(JOBS))

frontier-random-certified: $(STAMP)  ## the frontier certified at 1% (issue 29; tens of thousands of episodes, docs/statistics.md)
	$(BIN)/smfbench frontier configs/frontier_random.yaml --out results/frontier_random_certified \
	    --resume --scale $(FRONTIER_SCALES) --x "noise.measurement.type=$(MAP_FAMILIES)" \
	    --set mpc.qp_solver=$(MAP_RANDOM_QP) --budget 0.01 --certify --cap 600 \
	    $(if $(JOBS),--jobs $(JOBS))

frontier-random-tube-certified: $(STAMP)  ## the tube presets' 1% budget certified at scale 1, the set's own (issue 33; as frontier-random-certified)
	$(BIN)/smfbench frontier configs/frontier_random.yaml --out results/frontier_random_tube_certified \
	    --resume --scale 1 --x "noise.measurement.type=$(MAP_FAMILIES)" \
	    --set mpc.qp_solver=$(MAP_RANDOM_QP) --set "controllers=[smf_tube_mpc,smf_tube_mpc_safe]" \
	    --budget 0.01 --certify --cap 600 $(if $(JOBS),--jobs $(JOBS))

readme: $(STAMP)       ## results/REPORT.md (every table, the narrative) and the README's answer
	$(BIN)/python scripts/update_readme.py

lint: $(STAMP)
	$(BIN)/ruff check smfbench tests benchmarks scripts examples

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
