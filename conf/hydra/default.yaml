# Hydra's own settings, shared by every command (https://hydra.cc/docs/configure_hydra/intro/).
#
# Run folders never collide: the time stamp has microseconds, and sweep jobs (-m) get one
# sub-folder per job number:
#   outputs/<task_name>/runs/<YYYY-mm-dd_HH-MM-SS_ffffff>/
#   outputs/<task_name>/multiruns/<YYYY-mm-dd_HH-MM-SS_ffffff>/<job num>/
# Each holds .hydra/ (config.yaml as composed, hydra.yaml, overrides.yaml), <task_name>.log and
# config.yaml (resolved).
run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S_%f}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S_%f}
  subdir: ${hydra.job.num}

job:
  name: ${task_name}
  # stay in the folder the command was started from: relative paths mean what the user typed
  chdir: false

help:
  app_name: scenegrasp
  header: |
    usage: scenegrasp <group> <name> [--json PATH] [key=value ...] [group=option ...]
                      [-m/--multirun] [--cfg job|hydra|all] [--resolve]
  footer: |-
    Hydra's own options (sweeps, launchers, tab completion): add --hydra-help.

# Logs go to stderr (stdout stays clean for tables and --cfg) and to <run dir>/<task_name>.log.
job_logging:
  formatters:
    simple:
      format: "[%(asctime)s][%(levelname)s][%(name)s] %(message)s"
      datefmt: "%H:%M:%S"
    full:
      format: "[%(asctime)s][%(process)d][%(levelname)s][%(name)s] %(message)s"
  handlers:
    console:
      class: logging.StreamHandler
      formatter: simple
      stream: ext://sys.stderr
    file:
      class: logging.FileHandler
      formatter: full
      filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
  root:
    level: INFO
    handlers: [console, file]
  loggers:
    trimesh:
      level: WARNING
    matplotlib:
      level: WARNING
    PIL:
      level: WARNING
  disable_existing_loggers: false

hydra_logging:
  formatters:
    simple:
      format: "[%(asctime)s][HYDRA] %(message)s"
      datefmt: "%H:%M:%S"
  handlers:
    console:
      stream: ext://sys.stderr
