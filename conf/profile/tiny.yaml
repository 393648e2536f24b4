# @package _global_
# tiny (the default): small models trained from scratch on the CPU in minutes, on the embedded dataset.
profile: tiny
simulate:
  train_tasks: 12
  eval_tasks: 3
  demos_per_task: 25
prepare:
  height: 64
  width: 64
