# The one config tree behind every entry point (run, plan, evaluate).
defaults:
  # the typed schemas of the settings below (hopper_rl/schema.py): a key they lack, or a value of
  # the wrong type, fails while composing. The top level's first (RunConfig: seed, threads, ...);
  # each entry point's own file overrides it with its schema (conf/evaluate.yaml: evaluate).
  - hopper_schema/top@_here_: run
  - hopper_schema@env: env
  - hopper_schema@collector: collector
  - hopper_schema@eval: eval
  - hopper_schema@record: record
  - hopper_schema@checkpoint: checkpoint
  - _self_                    # first: these are defaults that groups (e.g. agent=tabular) may override
  - terrain: discrete
  - replay: prioritized
  - agent: double_dueling     # after replay: an agent (e.g. agent=tabular) may choose its replay
  - override hydra/help: hopper   # --help: the groups, the most used keys (conf/hydra/help/hopper.yaml)

seed: 0
threads: 1          # torch threads; 1 is ~18x faster than 2 for these tiny networks on 2 cores

env:
  num_envs: 1               # rovers stepped together (the paper: 1)
  max_steps: 1000           # episode step cap (truncation, not termination)
  off_map: blocked          # blocked (stay, costs a walk) | hazard (terminal, hazard reward)
  observation: vertices     # vertices (the paper) | rectangle | relative | onehot | patch | index | map
  patch_radius: 2
  start_mode: fixed         # fixed (terrain.start) | random (any cell but the goal)
  slip: 0.0                 # Eq. 3: probability that a move lands as one of the 3 other actions (uniformly)
  reward:
    walk: 0.0
    roll: -0.05
    hop: -0.1
    goal: 10.0
    hazard: -5.0

collector:
  total_frames: 30000       # env frames (all rovers together) for the whole run
  steps_per_batch: 1        # env steps per collected batch; a batch is num_envs * steps_per_batch frames

eval:
  every_frames: 1000        # greedy-path evaluation period (frames)
  stop_when_stable: 0       # stop once the greedy path reached the goal and stayed the same for this many evaluations (0: never)
  value_tol: null           # ... and, if set, the start cell's value (max_a Q) moved no more than this between them
  stop_rule: stable         # stable (the rule above) | fixed_point (Q a Bellman fixed point, within value_tol, over every move that could beat the start: hopper_rl/train/stopping.py)
  max_steps: null           # greedy-path cap: null = env.max_steps (the episode cap); 0 = until it ends or revisits a cell

record:
  mode: save                # off | save | spawn | connect | serve
  path: recording.rrd       # in the run directory
  trajectory_every: 10      # record every k-th training episode's trajectory
  flush_every: 500          # episode rows per send_columns batch
  connect_url: rerun+http://127.0.0.1:9876/proxy
  serve_port: 9090

checkpoint:
  every_frames: 0           # also save a resumable checkpoint.pt every this many frames (0: only at the end or on SIGINT/SIGTERM)

resume: false               # true: continue the interrupted run in hydra.run.dir from its checkpoint.pt (same overrides)

progress: true              # a progress bar on stderr

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    config:
      override_dirname:
        kv_sep: "="
        item_sep: ","
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, progress, resume]   # a resumed run keeps its name
  callbacks:
    deprecated_names:         # one warning line per deprecated option chosen (agent=fast: agent=tabular)
      _target_: hopper_rl.config.DeprecatedNames
    sweep_report:             # a sweep reports its jobs that failed on bad input, and exits 2 if any did
      _target_: hopper_rl.run.SweepReport
    # Hydra calls on_multirun_end in reverse order: the bar stops, the end screen is printed, then
    # sweep_report's errors and exit status come last.
    sweep_summary:            # one end screen for the sweep's jobs (every launcher)
      _target_: hopper_rl.sweep_progress.SweepSummary
      planner: pretrained     # beside the jobs, this planner scored on their maps (null: none)
    sweep_progress:           # one bar for all jobs' frames, with ETA (basic and joblib launchers)
      _target_: hopper_rl.sweep_progress.SweepProgress
