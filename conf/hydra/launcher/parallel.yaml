# Parallel local jobs with joblib: Hydra's `joblib` launcher (pip install hydra-joblib-launcher,
# or scenegrasp[sweep]) with our defaults.
#   scenegrasp train shapegrasp -m hydra/launcher=parallel experiment=stage1_tiny seed=0,1
#   scenegrasp train shapegrasp -m hydra/launcher=parallel hydra.launcher.n_jobs=4 ...
# Each job runs in a worker process (loky) with its own run folder <sweep dir>/<job number>/
# (conf/hydra/default.yaml), so jobs never share checkpoints or logs. Keep n_jobs x (torch
# threads per job) <= cores. Workers do not report bench records back to the parent (each job's
# bench.json is in its run folder).
#
# The launchers here extend the plugins' configs (hydra/launcher=joblib / submitit_local /
# submitit_slurm, which stay available with the plugins' own defaults) instead of shadowing
# them under the same name: Hydra validates a same-named file against the plugin's schema by a
# deprecated mechanism and warns on every run. The keys are the plugins' fields
# (https://hydra.cc/docs/plugins/joblib_launcher/).
defaults:
  - joblib
  - _self_

# concurrently running jobs; -1: one per CPU core
n_jobs: 2
# processes (loky); threads would share one torch in one process: not for training
prefer: processes
# per-job timeout in seconds (loky); null: none
timeout: null
