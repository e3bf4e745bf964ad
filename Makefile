# One command sets up and runs the main job, one sets up and runs the tests.
#   make reproduce   -> .venv with the package, then the paper's section 3 into results/paper
#   make test        -> .venv with every extra, then ruff and the whole test suite, then the
#                       RLlib tests in .venv-rllib (ray pins gymnasium: a venv of its own, which
#                       holds SB3 and TorchRL too: one comparison of all three backends), then
#                       the BenchMARL tests in .venv-benchmarl (BenchMARL pins torchrl<0.12)
#   make test-fast   -> the tests not marked slow (each under 5 s), for the edit-test loop
# torch is installed first from TORCH_SPEC (on the project's machines a CPU build of
# torch 2.13.0 lies on disk and pip takes it); elsewhere pass the build you want, e.g.
#   make test TORCH_SPEC="torch --index-url https://download.pytorch.org/whl/cpu"
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH_SPEC ?= torch==2.13.0

.PHONY: setup setup-train reproduce figures train train-models compare compare-velocity train-scenarios \
	compare-scenarios tune tune-leader-fast train-velocity-models benchmark-velocity benchmark benchmark-analytic \
	regimes train-regime test test-fast test-rllib test-benchmarl lint bench \
	bench-docs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.core: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[plot]'
	touch $@

$(VENV)/.train: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q $(TORCH_SPEC)
	$(BIN)/pip install -q -e '.[plot,dev,train,tune]'
	touch $(VENV)/.core $@

setup: $(VENV)/.core
setup-train: $(VENV)/.train

reproduce: setup
	$(BIN)/python -m baselines.reproduce --out results/paper

# the README's animations and figures: the paper's scenarios, then "leader" and "obstacles"
figures: setup
	$(BIN)/python -m baselines.figures --out docs/figures

train: setup-train
	$(BIN)/python train.py --out results/train

# the shipped formation models and their learning curves (docs/training.md, "The recorded
# runs"; about 45 min on 2 cores): seed 0, the shipped configs
train-models: setup-train
	$(BIN)/python train.py --out models/ppo_torque
	$(BIN)/python train.py --out models/ppo_torque_randomized --randomize-mass 0.3 \
		--randomize-friction 0.5 2.0 --randomize-motor 0.2 --range-noise 0.01 --bearing-noise 0.01
	$(BIN)/python train.py --action-level velocity --out models/ppo_velocity
	$(BIN)/python train.py --action-level velocity --config baselines/configs/ppo_velocity_direct.yaml \
		--out models/ppo_velocity_direct
	rm -rf models/*/checkpoints

# torch inference of small batches: one thread (compare's default); numba: its default of 2
COMPARE_POLICIES := reference pd_ff computed_torque zero models/ppo_torque/model.zip \
	models/ppo_torque_randomized/model.zip
compare: setup-train
	$(BIN)/python -m baselines.compare --policies $(COMPARE_POLICIES) --seeds 8 --episode-seconds 30 \
		--nominal --out docs/results/compare_nominal
	$(BIN)/python -m baselines.compare --policies $(COMPARE_POLICIES) --seeds 8 --episode-seconds 30 \
		--randomized --out docs/results/compare_randomized
	$(BIN)/python -m baselines.claim --inputs docs/results/compare_nominal docs/results/compare_randomized \
		--out docs/figures/claim.png

# the learned DPD stage (a 10 Hz policy) beside the paper's DPD at its own 100 Hz (a run of
# its own: one table holds one set of env options) and at 10 Hz, at N = 21 and N = 40
compare-velocity: setup-train
	for n in 21 40; do \
		$(BIN)/python -m baselines.compare --policies models/ppo_velocity reference zero --seeds 8 \
			--episode-seconds 30 --n-robots $$n --out docs/results/compare_velocity_n$$n && \
		$(BIN)/python -m baselines.compare --policies models/ppo_velocity_direct reference --seeds 8 \
			--episode-seconds 30 --n-robots $$n --out docs/results/compare_velocity_direct_n$$n && \
		$(BIN)/python -m baselines.compare --policies reference --action-level velocity --seeds 8 \
			--episode-seconds 30 --n-robots $$n --out docs/results/compare_velocity_dpd100_n$$n || exit 1; \
	done

# the new scenarios (docs/training.md, "The new scenarios"): velocity-level PPO on "obstacles"
# and "leader", each with its shipped config (baselines/configs/ppo_<scenario>.yaml, which
# train.py --scenario picks), torch on one thread (faster on the shared 2-core machine)
SCENARIOS_TRAINED := obstacles leader
train-scenarios: setup-train
	for s in $(SCENARIOS_TRAINED); do \
		$(BIN)/python train.py --scenario $$s --action-level velocity --torch-threads 1 \
			--out models/ppo_$$s || exit 1; \
	done

# each model against the reference (the DPD with the scenario's terms, at the model's 10 Hz) and
# the do-nothing floor on 8 held-out seeds (1000-1007) of its own env (60 s episodes), then
# the reference at its own 100 Hz (a table of its own: one table holds one set of env options)
compare-scenarios: setup-train
	for s in $(SCENARIOS_TRAINED); do \
		$(BIN)/python -m baselines.compare --policies reference models/ppo_$$s zero --seeds 8 \
			--out docs/results/compare_$$s && \
		$(BIN)/python -m baselines.compare --policies reference --scenario $$s --action-level velocity \
			--seeds 8 --out docs/results/compare_$${s}_dpd100 || exit 1; \
	done

# a fresh study each time (the SQLite storage under OUT is not kept in git): 8 validation seeds per
# trial, the report on 16 test seeds; best_gains.json there is what the dpd_tuned policy reads
tune: setup-train
	rm -rf docs/results/tune_formation
	$(BIN)/python -m baselines.tune --scenario formation --trials 40 --out docs/results/tune_formation

# the fast-leader variant (0.2 m/s): the DPD gains tuned for it, the strongest analytic baseline there
tune-leader-fast: setup-train
	rm -rf docs/results/tune_leader_fast
	$(BIN)/python -m baselines.tune --scenario leader --leader-speed 0.2 --episode-seconds 60 --trials 40 \
		--out docs/results/tune_leader_fast

# the benchmark protocol (docs/benchmark.md): every analytic baseline and the shipped models (trained
# on an older physics, one seed each: the table shows what they do today) on the test split, every
# axis, one leaderboard, the full preset (16 test seeds, 30 s / 60 s, N = 10/21/40/80)
BENCHMARK_POLICIES := reference pd_ff computed_torque sliding_mode zero dpd_100hz dpd_tuned models/ppo_torque \
	models/ppo_torque_randomized models/ppo_velocity models/ppo_velocity_direct models/ppo_leader \
	models/ppo_obstacles
benchmark: setup-train
	$(BIN)/python -m baselines.benchmark --policies $(BENCHMARK_POLICIES) --out results/benchmark

# the learned DPD stage against the tuned DPD (docs/training.md, "A learned DPD stage against the
# tuned DPD"), three training seeds each, torch on one thread (about 2 min a seed on 2 cores, the
# _long recipe 7 min, MAPPO and IPPO 1.5-4 min): PPO's residual over the paper's DPD and direct recipes
# retrained, three recipes of residual PPO over the tuned gains, and MAPPO on the direct recipe;
# then their leaderboard on the test split (formation at the velocity level, N = 10/21/40/80,
# randomised)
VELOCITY_TUNED := ppo_velocity_residual_tuned ppo_velocity_residual_tuned_edges ppo_velocity_residual_tuned_long
VELOCITY_MODELS := ppo_velocity_seeds ppo_velocity_direct_seeds $(VELOCITY_TUNED) mappo_velocity_direct \
	mappo_velocity_direct_norm ippo_velocity_direct_norm mappo_velocity_residual_tuned
train-velocity-models: setup-train
	$(BIN)/python train.py --action-level velocity --torch-threads 1 --seeds 0 1 2 --out models/ppo_velocity_seeds
	$(BIN)/python train.py --action-level velocity --torch-threads 1 --seeds 0 1 2 \
		--config baselines/configs/ppo_velocity_direct.yaml --out models/ppo_velocity_direct_seeds
	for m in $(VELOCITY_TUNED); do e=""; case $$m in *_long) e="--eval-every 1000000";; esac; \
		$(BIN)/python train.py --action-level velocity --torch-threads 1 --config baselines/configs/$$m.yaml \
		--seeds 0 1 2 $$e --out models/$$m || exit 1; done
	for m in mappo_velocity_direct mappo_velocity_direct_norm mappo_velocity_residual_tuned; do for s in 0 1 2; do \
		$(BIN)/python train.py --backend torchrl --algo mappo --action-level velocity --seed $$s \
		--config baselines/configs/torchrl_$$m.yaml --torch-threads 1 --out models/$$m/seed_$$s || exit 1; \
		done; done
	for s in 0 1 2; do $(BIN)/python train.py --backend torchrl --algo ippo --action-level velocity --seed $$s \
		--config baselines/configs/torchrl_mappo_velocity_direct_norm.yaml --torch-threads 1 \
		--out models/ippo_velocity_direct_norm/seed_$$s || exit 1; done
	rm -rf $(foreach m,$(VELOCITY_MODELS),models/$(m)/seed_*/checkpoints models/$(m)/seed_*/best)
benchmark-velocity: setup-train
	$(BIN)/python -m baselines.benchmark --levels velocity --scenarios formation --policies reference \
		dpd_100hz dpd_tuned zero models/ppo_velocity models/ppo_velocity_direct \
		$(addprefix models/,$(VELOCITY_MODELS)) --out docs/results/benchmark_velocity
	$(BIN)/python -m baselines.compare --policies dpd_tuned models/mappo_velocity_direct_norm/seed_0 \
		models/ppo_velocity_direct_seeds/seed_0 models/ippo_velocity_direct_norm/seed_0 --action-level velocity \
		--seeds 4 --first-seed 30000 --episode-seconds 30 --nominal --out docs/results/compare_velocity_learned

# the analytic policies alone at the small preset: the leaderboard in docs/results/benchmark_analytic
BENCHMARK_ANALYTIC := reference pd_ff computed_torque sliding_mode zero dpd_100hz dpd_tuned
benchmark-analytic: setup-train
	$(BIN)/python -m baselines.benchmark --preset small --policies $(BENCHMARK_ANALYTIC) \
		--out docs/results/benchmark_analytic
# a regime where tracking matters (docs/training.md): the trackers' gains tuned on 8
# validation seeds (about 10 min), then every tracker on 16 test seeds in three regimes
REGIME_GAINS := docs/results/regimes/tracker_gains.json
regimes: setup-train
	$(BIN)/python -m baselines.regimes tune --regime slippery --seeds 8 --trials 30 --out docs/results/regimes
	$(BIN)/python -m baselines.regimes study --regimes nominal slippery slippery_payload --split test \
		--seeds 16 --trackers reference pd_ff computed_torque sliding_mode pd_ff@$(REGIME_GAINS) \
		computed_torque@$(REGIME_GAINS) sliding_mode@$(REGIME_GAINS) --out docs/results/regimes

# the learned tracker there: residual PPO over the tuned computed torque, three seeds
# (10 M robot-steps each, about 10 min each on 2 cores), torch on one thread
train-regime: setup-train
	for s in 0 1 2; do $(BIN)/python train.py --config baselines/configs/ppo_torque_residual_slippery.yaml \
		--timesteps 10000000 --seed $$s --torch-threads 1 --out models/ppo_torque_residual_slippery/seed_$$s \
		|| exit 1; done

test: setup-train
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q
	$(MAKE) test-rllib
	$(MAKE) test-benchmarl

test-fast: setup-train
	$(BIN)/python -m pytest -q -m "not slow"

# Ray RLlib in a venv of its own (ray pins gymnasium exactly): a tiny training, resume and
# compare. The train extra (SB3) and the dev extra (TorchRL) install beside it, so this is the
# venv where SB3, RLlib and TorchRL policies are compared in one table (docs/training.md)
RLLIB_VENV := .venv-rllib

$(RLLIB_VENV)/.rllib: pyproject.toml
	$(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_VENV)/bin/python -m pip install -q --upgrade pip
	$(RLLIB_VENV)/bin/pip install -q $(TORCH_SPEC)
	$(RLLIB_VENV)/bin/pip install -q -e '.[rllib,train,plot,dev]'
	touch $@

test-rllib: $(RLLIB_VENV)/.rllib
	$(RLLIB_VENV)/bin/python -m pytest -q tests_rllib

# BenchMARL in a venv of its own (benchmarl 1.5 pins torchrl<0.12, older than the main venv's):
# the scenarios as a BenchMARL task and one tiny MAPPO run. BenchMARL asks for torchvision (any
# release); TORCHVISION_SPEC is the release of TORCH_SPEC's torch, else pip takes the newest and
# the newer torch it pins (docs/ecosystem.md). Pass the pair you want elsewhere.
BENCHMARL_VENV := .venv-benchmarl
TORCHVISION_SPEC ?= torchvision==0.28.*

$(BENCHMARL_VENV)/.benchmarl: pyproject.toml
	$(PYTHON) -m venv $(BENCHMARL_VENV)
	$(BENCHMARL_VENV)/bin/python -m pip install -q --upgrade pip
	$(BENCHMARL_VENV)/bin/pip install -q $(TORCH_SPEC)
	$(BENCHMARL_VENV)/bin/pip install -q -e '.[benchmarl]' '$(TORCHVISION_SPEC)' 'pytest>=7'
	touch $@

test-benchmarl: $(BENCHMARL_VENV)/.benchmarl
	$(BENCHMARL_VENV)/bin/python -m pytest -q tests_benchmarl

lint: setup-train
	$(BIN)/ruff check .

# the bench into results/ (untracked); a missing peer (mpe2, VMAS) fails it with a non-zero
# status (benchmarks/bench_step.py --allow-missing-peers measures without). The table is shown
# once the run ends (a pipe into tee would hide the bench's exit status); progress is on stderr.
bench: setup-train
	$(BIN)/pip install -q -e '.[bench]'
	mkdir -p results
	$(BIN)/python benchmarks/bench_step.py --seconds 4 --json results/bench_step.json \
		> results/bench_step.txt; status=$$?; cat results/bench_step.txt; exit $$status

# make bench, then its output becomes the docs' copy (docs/results/bench_step.*, tracked)
bench-docs: bench
	cp results/bench_step.txt results/bench_step.json docs/results/

clean:
	rm -rf $(VENV) $(RLLIB_VENV) $(BENCHMARL_VENV) results .pytest_cache .ruff_cache
