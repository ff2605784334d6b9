# Where things go. root_dir is $SCENEGRASP_ROOT; the scenegrasp command sets it to the folder it
# runs from when it is unset (no ${hydra:...} here: Hydra resolves the sweep folder without it).
root_dir: ${oc.env:SCENEGRASP_ROOT,.}
# inputs and generated data sets (data/generated/ is git-ignored)
data_dir: ${paths.root_dir}/data
# Hydra run folders (git-ignored), see conf/hydra/default.yaml
log_dir: ${paths.root_dir}/outputs
# this run's folder: Hydra's .hydra/, the log, config.yaml (resolved) and the run's results
output_dir: ${hydra:runtime.output_dir}
