# Jobs as local processes managed by submitit: Hydra's `submitit_local` launcher (pip install
# hydra-submitit-launcher, or scenegrasp[sweep]) with our defaults. The SLURM launcher's code
# path on one machine, to try a SLURM sweep before submitting it; all jobs start at once.
#   scenegrasp train shapegrasp -m hydra/launcher=local experiment=stage1_tiny seed=0,1
# Run folders: <sweep dir>/<job number>/; submitit's logs and pickles: <sweep dir>/.submitit/<id>/.
# A job run again in the same sweep folder (hydra.sweep.dir=<that folder>, the same overrides)
# resumes from its checkpoints/last.ckpt (ckpt_path=last); see slurm.yaml for requeued jobs.
# (Why `local` and not `submitit_local`: see parallel.yaml. Keys: the plugin's fields,
# https://hydra.cc/docs/plugins/submitit_launcher/.)
defaults:
  - submitit_local
  - _self_

submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 60              # minutes before a job is killed
cpus_per_task: null
gpus_per_node: null
tasks_per_node: 1
nodes: 1
mem_gb: null
