# SLURM jobs through submitit: Hydra's `submitit_slurm` launcher (pip install
# hydra-submitit-launcher, or scenegrasp[sweep]) with our defaults. One array job per sweep,
# one array task per job. (Why `slurm` and not `submitit_slurm`: see parallel.yaml.)
#   scenegrasp train shapegrasp -m hydra/launcher=slurm \
#       hydra.launcher.partition=gpu hydra.launcher.gpus_per_node=1 hydra.launcher.timeout_min=240 \
#       trainer=gpu experiment=stage1_cpu experiment/ablation=baseline,no_gate,no_scale_input
# Several GPUs per job (DDP): one task per GPU; Lightning reads the ranks from SLURM (plain ddp:
# SLURM starts the processes, so the note in trainer/ddp.yaml about re-run command lines does not
# apply):
#   ... hydra.launcher.gpus_per_node=4 hydra.launcher.tasks_per_node=4 hydra.launcher.nodes=2 \
#       trainer=ddp trainer.strategy=ddp trainer.devices=4 trainer.num_nodes=2
#
# Run folders never collide: <sweep dir>/<job number>/, the sweep dir stamped to the
# microsecond when the sweep is launched (conf/hydra/default.yaml). The SLURM job id is in the
# job's .hydra/hydra.yaml (hydra.job.id) and names its submitit log folder .submitit/<job id>/.
# It is deliberately NOT in the run folder's name, so that the folder stays the same for every
# (re)start of a job; hydra.sweep.subdir='${hydra.job.num}_${hydra.job.id}' adds it (then a
# requeued job still resumes, since requeueing keeps the id, but a resubmitted sweep does not).
#
# Preemption and time limits (requeue and resume):
# 1. SLURM sends USR2 signal_delay_s seconds before it stops a job (sbatch --signal, set by
#    submitit). submitit's handler calls the launcher's checkpoint(), which resubmits the same
#    job (same job number, same pickled sweep config, timestamps included), and requeues it
#    (scontrol requeue: same job id). Preemptions are requeued without limit, time-outs at most
#    max_num_timeout times.
#    Before that, the CheckpointOnSignal callback (callbacks/default.yaml, signals [SIGUSR2])
#    writes checkpoints/last.ckpt at the end of the current training batch and only then hands
#    the signal to submitit's handler: a job loses at most the batch in flight. (Without the
#    callback, callbacks.checkpoint_on_signal=null, it loses the steps since its last
#    validation.)
# 2. The requeued job composes the same run folder, and the task starts with ckpt_path=last
#    (the default): it finds <run folder>/checkpoints/last.ckpt and resumes from it (optimiser,
#    LR schedule, step count; CSV rows logged after the checkpoint are dropped, TensorBoard
#    purged after it, the W&B run continued). A mid-epoch checkpoint draws the rest of its
#    epoch afresh (a plain DataLoader cannot restore its position; Lightning warns).
# 3. Lightning's own SLURM auto-requeue (SLURMEnvironment, on SIGUSR1) stays inert: submitit
#    owns the requeue signal (USR2), and only one of the two should requeue a job.
# Resubmitting a whole sweep (hydra.sweep.dir=<its folder>, the same overrides) resumes every
# job the same way.
defaults:
  - submitit_slurm
  - _self_

submitit_folder: ${hydra.sweep.dir}/.submitit/%j
partition: null              # --partition; null: the cluster's default
timeout_min: 240             # --time, minutes
nodes: 1                     # --nodes
tasks_per_node: 1            # --ntasks-per-node: one per GPU for DDP
gpus_per_node: null          # --gpus-per-node
cpus_per_task: 8             # --cpus-per-task (data workers + the main process)
mem_gb: null                 # --mem, GB per node
array_parallelism: 16        # at most this many array tasks at once
max_num_timeout: 3           # requeues after hitting timeout_min (preemptions: unlimited)
signal_delay_s: 120          # USR2 this long before the kill
additional_parameters: {}    # other sbatch options, e.g. {mail-type: END}
setup: null                  # shell lines before srun, e.g. ["source .venv/bin/activate"]
