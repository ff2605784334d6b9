# @package _global_
# Debugging: one CPU process, data in the main process, anomaly detection, DEBUG logs; no
# figure. The other debug presets build on this one: debug=fast_dev_run / overfit / limit.
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 1
  detect_anomaly: true
data:
  num_workers: 0
  pin_memory: false
scale_figure:
  enabled: false
hydra:
  job_logging:
    root:
      level: DEBUG
