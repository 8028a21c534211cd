# Entry points for people and CI. Every target sets up .venv/ first.
.PHONY: setup demo test experiment-case1 experiment-case2 bench clean

setup:
	scripts/setup.sh

# The main job: four ROS 2 nodes in separate processes, lockstep, recorded to MCAP, then a report.
demo: setup
	.venv/bin/mwmr sim --scenario rectangle --controller avpsmo --record runs/demo/rectangle.mcap --out runs/demo --overwrite

test: setup
	.venv/bin/python -m pytest -q test

experiment-case1: setup
	.venv/bin/mwmr experiment rectangle --controllers mpc,avpsmo --out runs/case1

experiment-case2: setup
	.venv/bin/mwmr experiment s_shape --controllers all --runs 30 --out runs/case2

bench:
	scripts/setup.sh bench
	.venv/bin/python benchmarks/bench_control_step.py
	.venv/bin/python benchmarks/bench_step_speed.py
	.venv/bin/python benchmarks/bench_peers.py
	.venv/bin/python benchmarks/bench_latency.py --lockstep
	.venv/bin/python benchmarks/bench_latency.py --stages --blocks 2
	.venv/bin/python benchmarks/bench_latency.py --rt-priority 20 --blocks 3
	.venv/bin/python benchmarks/bench_lockstep_floor.py --recorder --clock
	.venv/bin/python benchmarks/bench_recorder.py

clean:
	rm -rf runs build install log .pytest_cache
